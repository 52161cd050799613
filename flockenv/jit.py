"""How every compiled loop of the package is built: one place, imported by every layer.

``jit`` compiles with numba, cached on disk, and with numpy's error model (no test for a
zero divisor at each division: the loops never divide by zero, and the tests cost the
radio's merge a fifth of its time).  ``across_cores`` compiles one source twice, serially
and across cores; the simulator picks which a batch runs.

The disk cache never stops the package from working:

- Where numba finds no writable place for it (a read-only install, run by a user
  without a writable home), it goes to a per-user folder under the system's temporary
  directory, and one line on stderr says where (``NUMBA_CACHE_DIR`` chooses it instead).
- A cache file that cannot be read (truncated by a full disk or a killed process) is
  discarded, with a warning, and the function compiled again.
- With ``NUMBA_BOUNDSCHECK=1`` (every index checked) the loops are cached apart: numba's
  cache does not tell checked code from unchecked, so a warm cache would otherwise serve
  unchecked loops.
"""

from __future__ import annotations

import os
import sys
import tempfile
import types
import warnings

from flockenv import threads

threads.apply()  # before numba starts its threads (done already by import flockenv)

import numba  # noqa: E402
from numba.core import config as numba_config  # noqa: E402
from numba.core.caching import FunctionCache  # noqa: E402

__all__ = ["jit", "across_cores", "fallback_cache_dir"]


def fallback_cache_dir() -> str:
    """Where the compiled loops are cached when numba has no writable place of its own."""
    uid = os.getuid() if hasattr(os, "getuid") else "user"
    return os.path.join(tempfile.gettempdir(), f"flockenv-numba-cache-{uid}")


class _Cache(FunctionCache):
    """numba's function cache, but an unreadable cache file is discarded, not fatal."""

    def load_overload(self, sig, target_context):
        try:
            return super().load_overload(sig, target_context)
        except Exception as e:  # a truncated or garbled index or data file
            path = self._cache_file._index_path
            warnings.warn(f"numba cache of {self._name} was unreadable ({type(e).__name__}); "
                          f"it is discarded and compiled again ({path})", RuntimeWarning,
                          stacklevel=2)
            try:
                os.remove(path)
            except OSError:
                pass
            return None


def _use_fallback_cache() -> None:
    if numba_config.CACHE_DIR:
        return
    path = fallback_cache_dir()
    os.makedirs(path, mode=0o700, exist_ok=True)
    numba_config.CACHE_DIR = path
    print(f"flockenv: the package folder and the home folder are not writable; compiled loops "
          f"are cached in {path}", file=sys.stderr)


def _boundscheck_cache() -> None:
    """Checked loops in a cache of their own (see the module docstring)."""
    if numba_config.BOUNDSCHECK:
        base = numba_config.CACHE_DIR or fallback_cache_dir()
        numba_config.CACHE_DIR = os.path.join(base, "boundscheck")
        os.makedirs(numba_config.CACHE_DIR, mode=0o700, exist_ok=True)


_boundscheck_cache()


def _cached(dispatcher):
    try:
        dispatcher._cache = _Cache(dispatcher.py_func)
    except RuntimeError as e:
        if "no locator available" not in str(e):
            raise
        _use_fallback_cache()
        dispatcher._cache = _Cache(dispatcher.py_func)
    return dispatcher


def jit(f=None, **options):
    """``numba.njit`` with the package's options (``@jit`` or ``@jit(inline="always")``)."""
    def build(fn):
        return _cached(numba.njit(cache=False, error_model="numpy", **options)(fn))

    return build if f is None else build(f)


def _parallel(f):
    """``f`` compiled across cores, under its own name (so its disk cache is its own)."""
    g = types.FunctionType(f.__code__, f.__globals__, f.__name__ + "_parallel", f.__defaults__,
                           f.__closure__)
    g.__qualname__ = g.__name__
    return jit(g, parallel=True)


def across_cores(f):
    """``f`` (its outer loop a ``numba.prange``) compiled twice: ``[0]`` serially, ``[1]``
    across cores (``Simulator.par`` says which a batch runs)."""
    return jit(f), _parallel(f)

