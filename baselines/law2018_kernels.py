"""The 2018 law in one compiled pass over the agents.

:meth:`flockenv.baselines.Vasarhelyi2018Policy.desired_velocity` is the readable source of
the law, in numpy; :meth:`~flockenv.baselines.Vasarhelyi2018Policy.act_batch` takes this
path instead: the same arithmetic in the same order, an agent row at a time, straight
from the observation's columns (the tests hold the two to the same bits, for finite
observations: where an entry is NaN or infinite, which the simulator never writes, numpy's
``maximum`` and ``where`` and the loop's ``max`` and ``if`` may part ways).  The constants
of the braking curves that the numpy source computes from 0-d arrays (``a / p``, ``(a /
p) ** 2``, ``2 a``) are computed there once, the same way, by :func:`braking_record`.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np

from flockenv.baselines.law_kernels import _norm, _unit
from flockenv.jit import jit

__all__ = ["Columns2018", "Braking", "Constants2018", "braking_record", "law2018"]


class Columns2018(NamedTuple):
    """First columns of the observation's fields (-1: not in the observation)."""

    vel: int
    rel: int
    rel_vel: int
    mask: int
    v_flock: int
    wall: int
    wall_distance: int
    wall_mask: int
    obstacle: int
    obstacle_distance: int
    obstacle_mask: int


class Braking(NamedTuple):
    """One braking curve D(r, a, p) of :func:`~flockenv.baselines.vasarhelyi2018.braking_curve`,
    resolved: its gain and the three constants it computes from ``a`` and ``p``."""

    gain: float          # p, 1/s
    two_a: float         # 2 a, m/s^2
    knee: float          # a / p, m/s: where the linear piece ends
    knee_sq: float       # (a / p) ** 2


class Constants2018(NamedTuple):
    """The law's constants (:class:`~flockenv.baselines.vasarhelyi2018.Vasarhelyi2018Params`,
    resolved against the config)."""

    neighbors: int       # K, neighbour slots
    dim: int             # D
    pos_scale: float     # m per unit of the observation's positions
    vel_scale: float     # m/s per unit of its velocities (v_max); also the cap of the sum
    v_flock: float       # when the observation has no v_flock field
    r0_rep: float
    p_rep: float
    r0_frict: float
    C_frict: float
    v_frict: float
    frict: tuple         # Braking of the alignment (a_frict, p_frict)
    r0_shill: float
    v_shill: float
    shill: tuple         # Braking of the walls and obstacles (a_shill, p_shill)


def braking_record(a: float, p: float) -> Braking:
    """The :class:`Braking` of acceleration ``a`` (m/s²) and gain ``p`` (1/s), each
    constant computed as ``braking_curve`` computes it (from 0-d float arrays)."""
    a, p = np.asarray(a, dtype=float), np.asarray(p, dtype=float)
    return Braking(gain=float(p), two_a=float(2.0 * a), knee=float(a / p),
                   knee_sq=float((a / p) ** 2))


@jit(inline="always")
def _braking(r, curve):
    """D(r, a, p) of one distance ``r`` (m) on ``curve`` (a :class:`Braking`), m/s."""
    if r <= 0.0:
        return 0.0
    linear = r * curve.gain
    if linear < curve.knee:
        return linear
    return math.sqrt(max(curve.two_a * r - curve.knee_sq, 0.0))


@jit(inline="always")
def _neighbor(obs, m, j, cols, k, x, dv, out):
    """Repulsion and alignment of agent ``m``'s neighbour slot ``j``, added into ``out``;
    ``x``, ``dv``: scratch of length D."""
    D = k.dim
    for c in range(D):
        x[c] = np.float64(obs[m, cols.rel + j * D + c]) * k.pos_scale
        dv[c] = np.float64(obs[m, cols.rel_vel + j * D + c]) * k.vel_scale
    r = _norm(x)
    rep = k.p_rep * (k.r0_rep - r) if r < k.r0_rep else 0.0
    speed = _norm(dv)
    allowed = max(k.v_frict, _braking(r - k.r0_frict, Braking(*k.frict)))
    align = k.C_frict * max(speed - allowed, 0.0)
    for c in range(D):  # the unit vectors of x and dv, as _unit divides
        ux = x[c] / max(r, 1e-9) if r > 1e-9 else 0.0
        udv = dv[c] / max(speed, 1e-9) if speed > 1e-9 else 0.0
        out[c] += rep * -ux + align * udv


@jit(inline="always")
def _shill(obs, m, field, v, k, diff, out):
    """The shill agent of the nearest wall (or obstacle) point of agent ``m``, added into
    ``out``: ``field`` holds the first columns of the vector, the signed distance and the
    mask (-1: none); ``diff``: scratch of length D."""
    col, dist_col, mask_col = field
    D = k.dim
    sd = np.float64(obs[m, dist_col]) * k.pos_scale
    for c in range(D):
        diff[c] = np.float64(obs[m, col + c])
    _unit(diff, diff)
    away = 1.0 if sd < 0.0 else -1.0
    for c in range(D):
        diff[c] = k.v_shill * (away * diff[c]) - v[c]
    v_is = _norm(diff)
    allowed = _braking(sd - k.r0_shill, Braking(*k.shill))
    excess = max(v_is - allowed, 0.0)
    heard = 1.0
    if mask_col >= 0:
        heard = 1.0 if obs[m, mask_col] > 0.5 else 0.0
    _unit(diff, diff)
    for c in range(D):
        out[c] += excess * diff[c] * heard


@jit
def law2018(obs, cols, k):
    """(M, D) desired velocities (m/s) of observations ``obs`` (M, obs_dim) under the 2018
    law: ``cols`` (:class:`Columns2018`), ``k`` (:class:`Constants2018`)."""
    cols, k = Columns2018(*cols), Constants2018(*k)
    M, D = obs.shape[0], k.dim
    out = np.empty((M, D))
    v, vu, pairs, x, dv = np.empty(D), np.empty(D), np.empty(D), np.empty(D), np.empty(D)
    for m in range(M):
        for c in range(D):
            v[c] = np.float64(obs[m, cols.vel + c]) * k.vel_scale
            pairs[c] = 0.0
        v_flock = (np.float64(obs[m, cols.v_flock]) * k.vel_scale if cols.v_flock >= 0
                   else k.v_flock)
        _unit(v, vu)
        for j in range(k.neighbors):
            if obs[m, cols.mask + j] > 0.5:
                _neighbor(obs, m, j, cols, k, x, dv, pairs)
        for c in range(D):
            out[m, c] = v_flock * vu[c] + pairs[c]
        if cols.wall >= 0:
            _shill(obs, m, (cols.wall, cols.wall_distance, cols.wall_mask), v, k, x, out[m])
        if cols.obstacle >= 0:
            _shill(obs, m, (cols.obstacle, cols.obstacle_distance, cols.obstacle_mask), v, k,
                   x, out[m])
        n = _norm(out[m])
        scale = min(1.0, k.vel_scale / max(n, 1e-12))
        for c in range(D):
            out[m, c] = out[m, c] * scale
    return out
