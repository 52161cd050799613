"""Numba's disk cache of the kernels, stamped with the source of the whole package.

Numba stamps a cached function with the source of its own file only, while a loop here
compiles in functions of the package's other modules (``dynamics.substeps`` draws from
``streams.py``, ``pairs.pair_pass`` searches with ``cells.py``, ...): an edit to one
module would leave the loops cached from the others running the old code (an upgrade of
the package too, for the cache files stay).  Imported before any kernel is compiled,
this stamps every function of the package with the hash of all its modules, so an edit
to any recompiles them all (as one file did).
"""

from __future__ import annotations

import functools
import hashlib
import os

from numba.core import caching

__all__ = ["package_stamp"]

_HERE = os.path.dirname(os.path.abspath(__file__))


def _sources() -> list[str]:
    return sorted(os.path.join(_HERE, f) for f in os.listdir(_HERE) if f.endswith(".py"))


@functools.lru_cache(maxsize=None)
def _hash(stats: tuple) -> bytes:
    digest = hashlib.sha256()
    for path, *_ in stats:
        with open(path, "rb") as f:
            digest.update(os.path.basename(path).encode() + b"\0" + f.read())
    return digest.digest()


def package_stamp() -> bytes:
    """The hash of the package's modules (re-read when one changes on disk)."""
    return _hash(tuple((p, os.stat(p).st_mtime_ns, os.stat(p).st_size) for p in _sources()))


def _stamped(locator):
    """``locator`` for the functions of this package, stamped with :func:`package_stamp`."""

    class Stamped(locator):
        @classmethod
        def from_function(cls, py_func, py_file):
            if os.path.dirname(os.path.abspath(py_file)) != _HERE:
                return None
            return super().from_function(py_func, py_file)

        def get_source_stamp(self):
            return package_stamp()

    Stamped.__name__ = Stamped.__qualname__ = "PackageStamped" + locator.__name__
    return Stamped


# numba tries its locators in order (a user's NUMBA_CACHE_DIR, the source tree, the
# user-wide directory): the same order, stamped, goes first for the package's functions
_IMPL = getattr(caching, "CacheImpl", None) or caching._CacheImpl  # (its name in older numba)
_IMPL._locator_classes[:0] = [
    _stamped(c) for c in (caching.UserProvidedCacheLocator, caching.InTreeCacheLocator,
                          caching.UserWideCacheLocator)]
