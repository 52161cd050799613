"""Norm clipping of vectors (the commands and the actions), and the finiteness test of the
state: compiled, serially or across cores."""

from __future__ import annotations

import math

import numba
import numpy as np

from flockenv.jit import across_cores, jit

__all__ = ["clip_norm", "within_unit", "command", "all_finite"]


@across_cores
def _scale_rows(v, limit, divide, out):
    D = v.shape[1]
    for r in numba.prange(v.shape[0]):
        s = v[r, 0] * v[r, 0]
        for k in range(1, D):
            s += v[r, k] * v[r, k]
        n = math.sqrt(s)
        if divide:  # v / max(|v|, limit)
            d = max(n, limit)
            for k in range(D):
                out[r, k] = v[r, k] / d
        else:  # v * min(1, limit / |v|)
            f = min(1.0, limit / max(n, 1e-300))
            for k in range(D):
                out[r, k] = v[r, k] * f


def clip_norm(v: np.ndarray, limit: float, par: int = 0) -> np.ndarray:
    """``v`` (..., D) with each vector's norm clipped to ``limit`` (``v * min(1, limit/|v|)``);
    ``par`` 1: across cores."""
    v = np.ascontiguousarray(v, dtype=np.float64)
    out = np.empty_like(v)
    _scale_rows[par](v.reshape(-1, v.shape[-1]), limit, False, out.reshape(-1, v.shape[-1]))
    return out


def within_unit(a: np.ndarray, par: int = 0) -> np.ndarray:
    """``a`` (..., D) with each vector longer than 1 scaled to norm 1 (``a / max(|a|, 1)``);
    ``par`` 1: across cores."""
    a = np.ascontiguousarray(a, dtype=np.float64)
    out = np.empty_like(a)
    _scale_rows[par](a.reshape(-1, a.shape[-1]), 1.0, True, out.reshape(-1, a.shape[-1]))
    return out


@across_cores
def _command_rows(a, v_max, out):
    D = a.shape[1]
    for r in numba.prange(a.shape[0]):
        s = a[r, 0] * a[r, 0]
        for k in range(1, D):
            s += a[r, k] * a[r, k]
        d = max(math.sqrt(s), 1.0)
        s = 0.0
        for k in range(D):  # within the unit ball, times v_max
            out[r, k] = a[r, k] / d * v_max
            s += out[r, k] * out[r, k]
        f = min(1.0, v_max / max(math.sqrt(s), 1e-300))
        for k in range(D):
            out[r, k] *= f


def command(a: np.ndarray, v_max: float, par: int = 0) -> np.ndarray:
    """``clip_norm(within_unit(a) * v_max, v_max)`` in one pass, to the same bits: each
    action longer than 1 scaled to norm 1, times ``v_max``, and clipped to ``v_max`` again
    (so the product's rounding is not left on a command: its norm is ``v_max`` to within
    the rounding of the clip itself, an ulp)."""
    a = np.ascontiguousarray(a, dtype=np.float64)
    out = np.empty_like(a)
    _command_rows[par](a.reshape(-1, a.shape[-1]), v_max, out.reshape(-1, a.shape[-1]))
    return out


@jit
def _finite(x, y):
    for e in x.ravel():
        if not math.isfinite(e):
            return False
    for e in y.ravel():
        if not math.isfinite(e):
            return False
    return True


def all_finite(x: np.ndarray, y: np.ndarray) -> bool:
    """Whether every element of the contiguous arrays ``x`` and ``y`` is finite."""
    return bool(_finite(x, y))
