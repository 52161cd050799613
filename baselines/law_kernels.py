"""The law's flocking terms (eqs. 1-5 and 9) in one compiled pass over the agents.

:meth:`flockenv.baselines.VasarhelyiPolicy.desired_velocity` is the readable source of
the law, in numpy.  Without tracking (eqs. 6-8) it takes this path instead: the same
arithmetic in the same order, an agent at a time, straight from the observation's
columns (the tests hold the two to the same bits).  At ten agents the numpy glue around
the pair sums costs more than the sums themselves: about thirty array operations of a
few elements each.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np

from flockenv.jit import jit

__all__ = ["ObsColumns", "Constants", "pair_row", "flocking_law"]


class ObsColumns(NamedTuple):
    """First columns of the observation's fields (-1: not in the observation)."""

    vel: int
    rel: int
    rel_vel: int
    mask: int
    r0: int
    v_flock: int
    wall: int
    wall_distance: int
    wall_mask: int
    obstacle: int
    obstacle_distance: int
    obstacle_mask: int


class Constants(NamedTuple):
    """The law's constants (:class:`~flockenv.baselines.vasarhelyi.VasarhelyiParams`, resolved)."""

    neighbors: int       # K, neighbour slots
    dim: int             # D
    pos_scale: float     # m per unit of the observation's positions
    vel_scale: float     # m/s per unit of its velocities (v_max)
    r0: float            # when the observation has no r0 field
    r1_frac: float       # nan: the stability rule
    r2_frac: float       # nan: r2 = r1
    r1_min_frac: float
    r1_stable: float
    spring: float        # D of eq. 1
    friction: float      # C_frict
    v_flock: float       # when the observation has no v_flock field
    v_shill: float       # nan: the row's v_flock
    wall_margin: float
    obstacle_margin: float
    d_wall: float
    C_shill: float
    dt_pred: float
    relax: float         # dt_pred / tau
    v_limit: float


@jit(inline="always")
def pair_row(x, rel, rel_vel, pos_scale, vel_scale, r0, r1, r2, push, slip):
    """Eqs. 1-2 of one neighbour: ``rel`` and ``rel_vel`` its scaled observation (read as
    doubles), added into ``push`` and ``slip``; ``x``: scratch of length D."""
    D = x.shape[0]
    d2 = 0.0
    for c in range(D):
        x[c] = np.float64(rel[c]) * pos_scale
        d2 += x[c] * x[c]
    d = math.sqrt(d2)
    spring = min(r1, r0 - d) / max(d, 1e-9) if d < r0 else 0.0
    gain = 1.0 / max(d - (r0 - r2), r1) ** 2
    for c in range(D):
        push[c] += spring * x[c]
        slip[c] += gain * (np.float64(rel_vel[c]) * vel_scale)


@jit(inline="always")
def _norm(x):
    """``np.linalg.norm`` of a short vector, in its order of additions."""
    s = x[0] * x[0]
    for c in range(1, x.shape[0]):
        s += x[c] * x[c]
    return math.sqrt(s)


@jit(inline="always")
def _unit(x, out):
    """``_unit`` of the law: x / |x|, 0 below 1e-9."""
    n = _norm(x)
    for c in range(x.shape[0]):
        out[c] = x[c] / max(n, 1e-9) if n > 1e-9 else 0.0


@jit(inline="always")
def _transfer(x, d):
    """Eq. 5 with R = 0: ``(sin(pi s - pi/2) + 1) / 2``, ``s = clip(x / d, 0, 1)``."""
    s = min(max(x / d, 0.0), 1.0)  # (x - R with R = 0 is x, bit for bit)
    return (math.sin(np.pi * s - np.pi / 2) + 1.0) / 2.0


@jit(inline="always")
def _shill(obs, m, field, margin, v_shill, v, k, unit, a_wall):
    """Eqs. 4-5 of the walls (or the obstacles) for agent ``m``, added into ``a_wall``:
    ``field`` holds the first columns of the vector, the distance and the mask (-1: none);
    ``unit``: scratch of length D."""
    col, dist_col, mask_col = field
    D = v.shape[0]
    sd = np.float64(obs[m, dist_col]) * k.pos_scale
    for c in range(D):
        unit[c] = np.float64(obs[m, col + c]) * k.pos_scale
    _unit(unit, unit)
    sign = 1.0 if sd > 0 else (-1.0 if sd < 0 else (0.0 if sd == 0 else sd))  # np.sign
    f = _transfer(margin - sd, k.d_wall)
    if mask_col >= 0:
        f = f * np.float64(obs[m, mask_col])
    for c in range(D):
        a_wall[c] += k.C_shill * f * (v_shill * (-sign * unit[c]) - v[c])


@jit
def flocking_law(obs, cols, k):
    """(M, D) desired velocities (m/s) of observations ``obs`` (M, obs_dim) under the law
    without tracking: ``cols`` (:class:`ObsColumns`), ``k`` (:class:`Constants`)."""
    cols, k = ObsColumns(*cols), Constants(*k)
    M, D = obs.shape[0], k.dim
    out = np.empty((M, D))
    v, vu, push, slip = np.empty(D), np.empty(D), np.empty(D), np.empty(D)
    a_wall, x, unit = np.empty(D), np.empty(D), np.empty(D)
    for m in range(M):
        for c in range(D):
            v[c] = np.float64(obs[m, cols.vel + c]) * k.vel_scale
            push[c] = 0.0
            slip[c] = 0.0
            a_wall[c] = 0.0
        r0 = np.float64(obs[m, cols.r0]) * k.pos_scale if cols.r0 >= 0 else k.r0
        r1 = k.r1_frac * r0 if not math.isnan(k.r1_frac) else max(k.r1_min_frac * r0, k.r1_stable)
        r2 = k.r2_frac * r0 if not math.isnan(k.r2_frac) else r1
        for j in range(k.neighbors):
            if obs[m, cols.mask + j] > 0.5:
                at = cols.rel + j * D
                pair_row(x, obs[m, at:at + D], obs[m, cols.rel_vel + j * D:cols.rel_vel + (j + 1) * D],
                         k.pos_scale, k.vel_scale, r0, r1, r2, push, slip)
        v_flock = (np.float64(obs[m, cols.v_flock]) * k.vel_scale if cols.v_flock >= 0
                   else k.v_flock)
        v_shill = v_flock if math.isnan(k.v_shill) else k.v_shill
        if cols.wall >= 0:
            _shill(obs, m, (cols.wall, cols.wall_distance, cols.wall_mask), k.wall_margin,
                   v_shill, v, k, unit, a_wall)
        if cols.obstacle >= 0:
            _shill(obs, m, (cols.obstacle, cols.obstacle_distance, cols.obstacle_mask),
                   k.obstacle_margin, v_shill, v, k, unit, a_wall)
        _unit(v, vu)
        for c in range(D):
            a_pot = -k.spring * push[c]
            a_slip = k.friction * slip[c]
            v_spp = v_flock * vu[c]
            out[m, c] = (v[c] + (v_spp + 0.0 - v[c]) * k.relax
                         + (a_pot + a_slip + a_wall[c]) * k.dt_pred)
        n = _norm(out[m])
        scale = min(1.0, k.v_limit / max(n, 1e-12))
        for c in range(D):
            out[m, c] = out[m, c] * scale
    return out
