"""Norm clipping of vectors (the commands and the actions): compiled, serially or across cores."""

from __future__ import annotations

import math

import numba
import numpy as np

from flockenv.jit import across_cores

__all__ = ["clip_norm", "within_unit"]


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
