"""How every compiled loop of the package is built: one place, imported by every layer.

``jit`` compiles with numba, cached on disk, and with numpy's error model (no test for a
zero divisor at each division: the loops never divide by zero, and the tests cost the
radio's merge a fifth of its time).  ``across_cores`` compiles one source twice, serially
and across cores; the simulator picks which a batch runs.
"""

from __future__ import annotations

import functools
import types

import numba

__all__ = ["jit", "across_cores"]

jit = functools.partial(numba.njit, cache=True, error_model="numpy")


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
