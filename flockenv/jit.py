"""How every compiled loop of the package is built: one place, imported by every layer.

``jit`` compiles with numba, cached on disk, and with numpy's error model (no test for a
zero divisor at each division: the loops never divide by zero, and the tests cost the
radio's merge a fifth of its time).  ``across_cores`` compiles one source twice, serially
and across cores; the simulator picks which a batch runs.

The disk cache never stops the package from working:

- Where numba finds no writable place for it (a read-only install, run by a user
  without a writable home), it goes to a per-user folder under the system's temporary
  directory, and one line on stderr says where (``NUMBA_CACHE_DIR`` chooses it instead).
  numba's cache index is a pickle, so that folder must be the user's alone: it is made
  readable by its owner only, and an existing one is used only if it is a folder (not a
  link) of this user's that no one else can write to, in a temporary directory others
  cannot rename it in.  Otherwise nothing is cached on disk (the loops compile in every
  process), and one line on stderr says why.
- A cache file that cannot be read (truncated by a full disk or a killed process) is
  discarded, with a warning, and the function compiled again.
- With ``NUMBA_BOUNDSCHECK=1`` (every index checked) the loops are cached apart: numba's
  cache does not tell checked code from unchecked, so a warm cache would otherwise serve
  unchecked loops.
"""

from __future__ import annotations

import functools
import os
import stat
import sys
import tempfile
import types
import warnings

from flockenv import threads

threads.apply()  # before numba starts its threads (done already by import flockenv)

import numba  # noqa: E402
from numba.core import config as numba_config  # noqa: E402
from numba.core.caching import FunctionCache  # noqa: E402

__all__ = ["jit", "across_cores", "record", "fallback_cache_dir", "unsafe_reason"]


def fallback_cache_dir() -> str:
    """Where the compiled loops are cached when numba has no writable place of its own."""
    uid = os.getuid() if hasattr(os, "getuid") else "user"
    return os.path.join(tempfile.gettempdir(), f"flockenv-numba-cache-{uid}")


def unsafe_reason(path: str) -> str | None:
    """Why ``path`` cannot hold this user's cache, or ``None`` when it can: it is then a
    folder of this user's, readable by them only (made so here if it was not there; one
    of theirs that others could read but not write to is closed to them)."""
    try:
        os.mkdir(path, 0o700)
    except FileExistsError:
        pass
    except OSError as e:
        return f"cannot be made ({e.strerror})"
    if not hasattr(os, "geteuid"):  # no owners to check (Windows' temp folder is per user)
        return None
    parent = os.stat(os.path.dirname(os.path.abspath(path)))
    if parent.st_mode & 0o002 and not parent.st_mode & stat.S_ISVTX:
        return "is in a folder where anyone can rename it (world-writable, not sticky)"
    try:  # the checks and the mode are of the folder itself, never of what a link points to
        fd = os.open(path, os.O_RDONLY | os.O_DIRECTORY | os.O_NOFOLLOW)
    except OSError as e:
        return "is a symbolic link" if os.path.islink(path) else f"is not a folder ({e.strerror})"
    try:
        st = os.fstat(fd)
        if st.st_uid != os.geteuid():
            return f"belongs to another user (uid {st.st_uid})"
        if st.st_mode & 0o022:
            return f"can be written by other users (mode {stat.S_IMODE(st.st_mode):o})"
        if stat.S_IMODE(st.st_mode) != 0o700:
            os.fchmod(fd, 0o700)
    finally:
        os.close(fd)
    return None


@functools.lru_cache(maxsize=None)
def _private_fallback() -> str | None:
    """:func:`fallback_cache_dir` if it is safe to use (made if missing), else ``None``
    after one line on stderr that says why."""
    path = fallback_cache_dir()
    reason = unsafe_reason(path)
    if reason is None:
        return path
    print(f"flockenv: compiled loops are not cached on disk: {path} {reason} (NUMBA_CACHE_DIR "
          f"can name a folder of your own)", file=sys.stderr)
    return None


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


#: False when the compiled loops are cached nowhere (no safe place for checked loops)
_DISK_CACHE = True


def _use_fallback_cache() -> bool:
    """Point numba at the fallback folder; False where it is not safe."""
    if numba_config.CACHE_DIR:
        return True
    path = _private_fallback()
    if path is None:
        return False
    numba_config.CACHE_DIR = path
    print(f"flockenv: the package folder and the home folder are not writable; compiled loops "
          f"are cached in {path}", file=sys.stderr)
    return True


def _boundscheck_cache() -> None:
    """Checked loops in a cache of their own (see the module docstring), or in none."""
    global _DISK_CACHE
    if numba_config.BOUNDSCHECK:
        base = numba_config.CACHE_DIR or _private_fallback()
        if base is None:
            _DISK_CACHE = False
            return
        numba_config.CACHE_DIR = os.path.join(base, "boundscheck")
        os.makedirs(numba_config.CACHE_DIR, mode=0o700, exist_ok=True)


_boundscheck_cache()


def _cached(dispatcher):
    if not _DISK_CACHE:
        return dispatcher
    try:
        dispatcher._cache = _Cache(dispatcher.py_func)
    except RuntimeError as e:
        if "no locator available" not in str(e):
            raise
        if _use_fallback_cache():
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


def record(cls):
    """``cls`` (a ``NamedTuple``) made a record the compiled loops take: ``cls.pack(field=...,
    ...)`` builds, by field name, the plain tuple in field order that a loop is called with,
    and the loop names it again (``agents = Agents(*agents)``, free in compiled code).  A
    namedtuple itself is typed afresh by numba's dispatcher at every call, from its class and
    field names (:mod:`flockenv.sim.kernels.records` has the figures), a plain tuple is not."""
    fields = ", ".join(cls._fields)
    namespace: dict = {}
    exec(f"def pack(*, {fields}):\n    return ({fields},)\n", namespace)
    pack = namespace["pack"]
    pack.__qualname__ = f"{cls.__name__}.pack"
    pack.__doc__ = f"A {cls.__name__} by keyword, as the plain tuple compiled code takes."
    cls.pack = staticmethod(pack)
    return cls
