"""Everything pairwise of one decision, per flock, in one pass over the pairs.

Collisions over all ``M`` copters (a pair moving linearly over the step, as
:func:`flockenv.metrics.segment_collisions` has it), and the flock metrics of the agents:
Φ, Φ_local, nearest-neighbour statistics, clusters and the mean speed (the definitions of
:mod:`flockenv.metrics`), in the columns :data:`PAIR_METRICS`.  Its work items
(:mod:`~flockenv.sim.kernels.parts`) are ranges of flocks, or the parts of a large
flock's copters, each part adding into arrays of its own, summed after in part order.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numba
import numpy as np

from flockenv.jit import jit
from flockenv.sim.kernels.cells import (CELLS, RUNS, Grid, cell_list, cell_runs, closer, no_cells,
                                        squared_margins)
from flockenv.sim.kernels.parts import flock_items, part_rows
from flockenv.sim.kernels.records import PairResults, Pairs

__all__ = ["PAIR_METRICS", "pair_pass", "pair_pass_parts", "nearest_sq"]

#: The columns of ``PairResults.flock``, the flock metrics (definitions in :mod:`flockenv.metrics`).
PAIR_METRICS = ("phi", "phi_local", "nn_mean", "nn_std", "n_clusters", "largest_cluster",
                "mean_speed")
_COLUMN = {name: i for i, name in enumerate(PAIR_METRICS)}
PHI, PHI_LOCAL, NN_MEAN, NN_STD = (_COLUMN["phi"], _COLUMN["phi_local"], _COLUMN["nn_mean"],
                                   _COLUMN["nn_std"])
N_CLUSTERS, LARGEST_CLUSTER, MEAN_SPEED = (_COLUMN["n_clusters"], _COLUMN["largest_cluster"],
                                           _COLUMN["mean_speed"])
#: The sums a part adds up besides its per-copter arrays.
EVENTS, FRACTION, LOCAL_SUM, LOCAL_COUNT = range(4)


@jit(inline="always")
def _segment(x0, x1, b, i, j, r2):
    """Pair (i, j) moving linearly from ``x0`` to ``x1``: (share of the interval closer
    than r, inside at the start, inside at the end); see metrics.segment_collisions.  The
    squared distance at s in [0, 1] is ``quad s**2 + lin s + const + r2``."""
    D = x0.shape[2]
    quad = 0.0
    lin = 0.0
    const = 0.0
    end2 = 0.0  # the squared distance at the end
    for k in range(D):
        p0 = x0[b, j, k] - x0[b, i, k]
        p1 = x1[b, j, k] - x1[b, i, k]
        dp = p1 - p0
        quad += dp * dp
        lin += p0 * dp
        const += p0 * p0
        end2 += p1 * p1
    lin *= 2.0
    const -= r2
    inside0 = const < 0.0
    inside1 = end2 < r2
    if quad > 0.0:
        frac = 0.0
        disc = lin * lin - 4.0 * quad * const
        if disc > 0.0:
            sq = math.sqrt(disc)
            q = -0.5 * (lin + (sq if lin >= 0.0 else -sq))
            root_a = q / quad
            root_b = const / q
            lo = max(min(root_a, root_b), 0.0)
            hi = min(max(root_a, root_b), 1.0)
            frac = min(max(hi - lo, 0.0), 1.0)
    else:
        frac = 1.0 if inside0 else 0.0
    return frac, inside0, inside1


@jit(inline="always")
def _root(parent, i):
    while parent[i] != i:
        parent[i] = parent[parent[i]]
        i = parent[i]
    return i


class _Inputs(NamedTuple):
    x0: np.ndarray             # (B, M, D) positions at the start of the step
    x: np.ndarray              # (B, M, D) at its end
    v: np.ndarray              # (B, M, D) velocities at its end
    counted_fly: np.ndarray    # (B, M) bool: counted for collisions during the step
    counted_alive: np.ndarray  # (B, M) bool: counted for collisions at its end
    agents: np.ndarray         # (B, N) bool: counted in the flock metrics


class _PerFlock(NamedTuple):
    unit: np.ndarray    # (B, N, D) unit velocities
    nn: np.ndarray      # (B, N) nearest-neighbour distances (squared, until finished)
    count: np.ndarray   # (B, N) int64: alignment neighbours
    parent: np.ndarray  # (B, N) int64: cluster links (union-find)
    size: np.ndarray    # (B, N) int64: cluster sizes


class _Tally(NamedTuple):
    """What a part adds into: per-copter arrays of one flock, and its sums."""

    touched: np.ndarray    # (M,) int64
    colliding: np.ndarray  # (M,) int64
    nn2: np.ndarray        # (N,) squared nearest distances
    phi: np.ndarray        # (N,) summed alignment
    count: np.ndarray      # (N,) int64
    parent: np.ndarray     # (N,) int64
    sums: np.ndarray       # (4,) EVENTS, FRACTION, LOCAL_SUM, LOCAL_COUNT


class _Parts(NamedTuple):
    """The tallies of the parts of a flock shared out (their sums: in the pass's sums)."""

    touched: np.ndarray    # (parts, M) int64
    colliding: np.ndarray  # (parts, M) int64
    nn2: np.ndarray        # (parts, N)
    phi: np.ndarray        # (parts, N)
    count: np.ndarray      # (parts, N) int64
    parent: np.ndarray     # (parts, N) int64


class _Flock(NamedTuple):
    """The per-flock part of the pass before the pairs."""

    cells: bool        # pairs found with a cell list
    reach: float       # pairs farther apart at the end of the step count for nothing
    seg_reach: float   # ... for no collision during it
    n_alive: int
    speed_sum: float
    pair_sum: float    # Φ's sum over the pairs of agents
    unit: np.ndarray   # (N, D) the agents' unit velocities


@jit(inline="always")
def _pair_setup(b, inputs, pairs, per_flock, no_grid):
    """Flock ``b``'s unit velocities, the radius pairs must be within to count (``reach``)
    and the grid over it (``no_grid``: all pairs), and the sums over its agents:
    (:class:`_Flock`, grid)."""
    inputs, pairs, per_flock = _Inputs(*inputs), Pairs(*pairs), _PerFlock(*per_flock)
    u = per_flock.unit[b]
    x0, x, v, agents = inputs.x0, inputs.x, inputs.v, inputs.agents
    M, D = x.shape[1], x.shape[2]
    n_alive = 0
    speed_sum = 0.0
    sum_uu = 0.0
    sum_ux = sum_uy = sum_uz = 0.0  # the sum of the unit velocities (D <= 3)
    for i in range(pairs.n_agents):
        s2 = 0.0
        for k in range(D):
            s2 += v[b, i, k] * v[b, i, k]
        s = math.sqrt(s2)
        for k in range(D):
            u[i, k] = v[b, i, k] / s if s >= 1e-9 else 0.0
        if agents[b, i]:
            n_alive += 1
            speed_sum += s
            sum_ux += u[i, 0]
            sum_uy += u[i, 1] if D > 1 else 0.0
            sum_uz += u[i, 2] if D > 2 else 0.0
            for k in range(D):
                sum_uu += u[i, k] * u[i, k]
    pair_sum = -sum_uu + sum_ux * sum_ux
    if D > 1:
        pair_sum += sum_uy * sum_uy
    if D > 2:
        pair_sum += sum_uz * sum_uz
    # pairs farther apart than `reach` at the end of the step contribute nothing
    # (no collision during it, no alignment, no link), so a grid can skip them
    disp = 0.0
    for m in range(M):
        d2 = 0.0
        for k in range(D):
            diff = x[b, m, k] - x0[b, m, k]
            d2 += diff * diff
        disp = max(disp, math.sqrt(d2))
    reach = max(max(pairs.phi_radius, pairs.link_radius), pairs.r_collision + 2.0 * disp)
    cells = M >= pairs.grid_from and reach < np.inf
    grid = cell_list(x[b], reach / CELLS, np.ones(M, np.bool_)) if cells else Grid(*no_grid)
    flock = _Flock(cells=cells, reach=reach, seg_reach=pairs.r_collision + 2.0 * disp,
                   n_alive=n_alive, speed_sum=speed_sum, pair_sum=pair_sum, unit=u)
    return flock, grid


@jit(inline="always")
def _tally_init(tally):
    for m in range(len(tally.touched)):
        tally.touched[m] = 0
        tally.colliding[m] = 0
    for i in range(len(tally.nn2)):
        tally.nn2[i] = np.inf
        tally.phi[i] = 0.0
        tally.count[i] = 0
        tally.parent[i] = i


@jit(inline="always")
def _flock_tally(b, results, per_flock, sums):
    """Flock ``b``'s own arrays, as a tally."""
    return _Tally(touched=results.touched[b], colliding=results.colliding[b], nn2=per_flock.nn[b],
                  phi=results.phi_agent[b], count=per_flock.count[b], parent=per_flock.parent[b],
                  sums=sums)


@jit(inline="always")
def _part_tally(parts, part, sums):
    """Part ``part``'s arrays, as a tally."""
    return _Tally(touched=parts.touched[part], colliding=parts.colliding[part],
                  nn2=parts.nn2[part], phi=parts.phi[part], count=parts.count[part],
                  parent=parts.parent[part], sums=sums)


@jit(inline="always")
def _pair_rows(b, i0, i1, inputs, pairs, flock, grid, tally, run_lo, run_hi):
    """The pairs (i, j > i) of flock ``b`` with i in ``i0 .. i1 - 1``, added into
    ``tally`` (initialised here): partners touched and colliding, squared nearest
    distances, alignment, cluster links, and the sums.  A pair farther apart at the end
    of the step than ``flock.seg_reach`` (r_collision plus the longest way any copter
    flew, twice) cannot have come within r_collision during it.  ``run_lo``, ``run_hi``:
    scratch of the cell list's runs."""
    inputs, pairs, flock, grid, tally = (_Inputs(*inputs), Pairs(*pairs), _Flock(*flock),
                                         Grid(*grid), _Tally(*tally))
    x0, x, counted_fly, counted_alive, agents = (inputs.x0, inputs.x, inputs.counted_fly,
                                                 inputs.counted_alive, inputs.agents)
    N, r_collision = pairs.n_agents, pairs.r_collision
    _tally_init(tally)
    touched, colliding, nn2, phi, count, parent = (tally.touched, tally.colliding, tally.nn2,
                                                   tally.phi, tally.count, tally.parent)
    u, order, grid_pos = flock.unit, grid.order, grid.pos
    M, D = x.shape[1], x.shape[2]
    r2 = r_collision * r_collision
    seg2, col2 = squared_margins(flock.seg_reach), squared_margins(r_collision)
    phi2, link2 = squared_margins(pairs.phi_radius), squared_margins(pairs.link_radius)
    events, fraction, local_sum, local_n = 0, 0.0, 0.0, 0
    for i in range(i0, i1):
        if flock.cells:
            n_runs = cell_runs(i, grid, run_lo, run_hi)
        else:
            run_lo[0], run_hi[0], n_runs = i + 1, M, 1
        for r in range(n_runs):
            for e in range(run_lo[r], run_hi[r]):
                j = order[e] if flock.cells else e
                if j <= i:
                    continue
                d2 = 0.0
                for k in range(D):
                    diff = (grid_pos[e, k] if flock.cells else x[b, j, k]) - x[b, i, k]
                    d2 += diff * diff
                if counted_fly[b, i] and counted_fly[b, j] and d2 <= seg2[1]:
                    frac, inside0, inside1 = _segment(x0, x, b, i, j, r2)
                    if frac > 0.0 or inside0 or inside1:
                        touched[i] += 1
                        touched[j] += 1
                        if not inside0:
                            events += 1
                    fraction += frac
                if counted_alive[b, i] and counted_alive[b, j] and closer(d2, r_collision, col2):
                    colliding[i] += 1
                    colliding[j] += 1
                if j >= N or not (agents[b, i] and agents[b, j]):
                    continue
                nn2[i] = min(nn2[i], d2)
                nn2[j] = min(nn2[j], d2)
                if closer(d2, pairs.phi_radius, phi2):
                    dot = 0.0
                    for k in range(D):
                        dot += u[i, k] * u[j, k]
                    phi[i] += dot
                    phi[j] += dot
                    count[i] += 1
                    count[j] += 1
                    local_sum += dot
                    local_n += 1
                if closer(d2, pairs.link_radius, link2):
                    ri, rj = _root(parent, i), _root(parent, j)
                    if ri != rj:
                        parent[max(ri, rj)] = min(ri, rj)
    tally.sums[EVENTS] += events
    tally.sums[FRACTION] += fraction
    tally.sums[LOCAL_SUM] += local_sum
    tally.sums[LOCAL_COUNT] += local_n


@jit
def _combine(b, n_parts, results, per_flock, parts, sums):
    """Flock ``b``'s tally: its parts' sums, minima and links, taken in part order
    (``sums``: the flock's (parts, 4))."""
    results, per_flock, parts = PairResults(*results), _PerFlock(*per_flock), _Parts(*parts)
    M, N = results.touched.shape[1], per_flock.nn.shape[1]
    _tally_init(_flock_tally(b, results, per_flock, sums[0]))
    parent = per_flock.parent[b]
    for part in range(n_parts):
        for m in range(M):
            results.touched[b, m] += parts.touched[part, m]
            results.colliding[b, m] += parts.colliding[part, m]
        for i in range(N):
            per_flock.nn[b, i] = min(per_flock.nn[b, i], parts.nn2[part, i])
            results.phi_agent[b, i] += parts.phi[part, i]
            per_flock.count[b, i] += parts.count[part, i]
            r = _root(parts.parent[part], i)
            if r != i:
                ri, rr = _root(parent, i), _root(parent, r)
                if ri != rr:
                    parent[max(ri, rr)] = min(ri, rr)
        if part:
            for k in range(4):
                sums[0, k] += sums[part, k]


@jit(inline="always")
def nearest_sq(x, b, i, mask, n):
    """The least squared distance (m²) from copter ``i`` of flock ``b`` to another of its
    first ``n`` with ``mask[b, j]``, by trying every one (inf: there is none)."""
    best = math.inf
    for j in range(n):
        if j != i and mask[b, j]:
            d2 = 0.0
            for k in range(x.shape[2]):
                diff = x[b, j, k] - x[b, i, k]
                d2 += diff * diff
            best = min(best, d2)
    return best


@jit(inline="always")
def _pair_finish(b, inputs, pairs, flock, results, per_flock, sums):
    """The per-flock part of the pass after the pairs: the events, Φ per agent and the
    flock metrics into ``results`` (``sums``: the flock's total)."""
    inputs, pairs, flock = _Inputs(*inputs), Pairs(*pairs), _Flock(*flock)
    results, per_flock = PairResults(*results), _PerFlock(*per_flock)
    x, agents = inputs.x, inputs.agents
    N = pairs.n_agents
    nn, count = per_flock.nn[b], per_flock.count[b]
    parent, size = per_flock.parent[b], per_flock.size[b]
    phi_agent, out = results.phi_agent, results.flock
    n_alive = flock.n_alive
    results.events[b] = int(sums[EVENTS])
    results.fraction[b] = sums[FRACTION]
    for i in range(N):
        nn[i] = math.sqrt(nn[i])  # the root of the least square is the least root
    if flock.cells:  # a nearest neighbour beyond `reach` may lie outside the searched cells
        for i in range(N):
            if agents[b, i] and nn[i] > flock.reach:
                nn[i] = min(nn[i], math.sqrt(nearest_sq(x, b, i, agents, N)))
    nn_sum = 0.0
    n_clusters = 0
    size[:N] = 0
    for i in range(N):
        if count[i] > 0:
            phi_agent[b, i] /= count[i]
        if agents[b, i]:
            if nn[i] < np.inf:
                nn_sum += nn[i]
            r = _root(parent, i)
            size[r] += 1
            if r == i:
                n_clusters += 1
    nn_mean = nn_sum / max(n_alive, 1)
    var = 0.0
    for i in range(N):
        if agents[b, i] and nn[i] < np.inf:
            var += (nn[i] - nn_mean) ** 2
    var /= max(n_alive, 1)
    out[b, PHI] = flock.pair_sum / max(n_alive * (n_alive - 1), 1) if n_alive >= 2 else 0.0
    out[b, PHI_LOCAL] = sums[LOCAL_SUM] / sums[LOCAL_COUNT] if sums[LOCAL_COUNT] > 0 else 0.0
    out[b, NN_MEAN] = nn_mean if n_alive >= 2 else 0.0
    out[b, NN_STD] = math.sqrt(var) if n_alive >= 2 else 0.0
    out[b, N_CLUSTERS] = n_clusters
    out[b, LARGEST_CLUSTER] = size[:N].max() if N > 0 else 0
    out[b, MEAN_SPEED] = flock.speed_sum / max(n_alive, 1)


@jit
def _pair_flocks(b0, b1, inputs, pairs, results, per_flock, sums, no_grid):
    """:func:`pair_pass` of flocks ``b0 .. b1 - 1``, each whole."""
    inputs, pairs, results = _Inputs(*inputs), Pairs(*pairs), PairResults(*results)
    per_flock = _PerFlock(*per_flock)
    M = inputs.x.shape[1]
    run_lo, run_hi = np.empty(RUNS, np.int64), np.empty(RUNS, np.int64)  # cell-list runs
    for b in range(b0, b1):
        flock, grid = _pair_setup(b, inputs, pairs, per_flock, no_grid)
        tally = _flock_tally(b, results, per_flock, sums[b, 0])
        _pair_rows(b, 0, M, inputs, pairs, flock, grid, tally, run_lo, run_hi)
        _pair_finish(b, inputs, pairs, flock, results, per_flock, sums[b, 0])


@jit
def _flock_setup(b, inputs, pairs, per_flock, no_grid):
    """:func:`_pair_setup` of flock ``b`` shared out in parts."""
    return _pair_setup(b, inputs, pairs, per_flock, no_grid)


@jit
def _pair_part(b, part, split, inputs, pairs, flock, grid, parts, sums):
    """:func:`pair_pass` of part ``part`` of ``split`` of flock ``b``'s copters, into the
    part's tally."""
    parts = _Parts(*parts)
    i0, i1 = part_rows(part, split, _Inputs(*inputs).x.shape[1])
    run_lo, run_hi = np.empty(RUNS, np.int64), np.empty(RUNS, np.int64)  # cell-list runs
    _pair_rows(b, i0, i1, inputs, pairs, flock, grid, _part_tally(parts, part, sums[b, part]),
               run_lo, run_hi)


@jit
def _flock_finish(b, split, inputs, pairs, flock, results, per_flock, parts, sums):
    """Flock ``b``'s parts taken together (:func:`_combine`), then :func:`_pair_finish`."""
    _combine(b, split, results, per_flock, parts, sums[b])
    _pair_finish(b, inputs, pairs, flock, results, per_flock, sums[b, 0])


@jit
def _per_flock(x, pairs):
    """The per-flock scratch of a pass over flocks ``x`` (B, M, D), as a plain tuple (it
    crosses into a loop across cores: :mod:`~flockenv.sim.kernels.parts`)."""
    B, _, D = x.shape
    N = Pairs(*pairs).n_agents
    return _PerFlock(unit=np.empty((B, N, D)), nn=np.empty((B, N)),
                     count=np.empty((B, N), np.int64), parent=np.empty((B, N), np.int64),
                     size=np.empty((B, N), np.int64))[:]


def pair_pass(x0, x, v, counted_fly, counted_alive, agents, pairs, results):
    """Everything pairwise of one decision, per flock, in one pass over the pairs, into
    ``results`` (:class:`~flockenv.sim.kernels.records.PairResults`).

    Collisions over all ``M`` copters, between pairs whose both copters are
    ``counted_fly`` (during the step, from ``x0`` to ``x``) or ``counted_alive`` (at its
    end): ``touched`` partners each touched, ``events`` collision events, ``fraction``
    summed share of the step pairs spent in collision, ``colliding`` partners closer than
    ``r_collision`` now.  Flock metrics of the ``agents`` (B, N) mask of the first
    ``pairs.n_agents``, from the velocities ``v``: ``phi_agent`` and, in ``flock``, the
    columns :data:`PAIR_METRICS`.  The flocks run across cores, each whole
    (:func:`pair_pass_parts`: large flocks in parts).
    """
    B = x.shape[0]
    inputs = _Inputs(x0=x0, x=x, v=v, counted_fly=counted_fly, counted_alive=counted_alive,
                     agents=agents)
    per_flock = _per_flock(x, pairs)
    sums = np.zeros((B, 1, 4))
    no_grid = no_cells(x.shape[2])[:]
    n_items = flock_items(B, x.shape[1])
    for item in numba.prange(n_items):
        b0, b1 = part_rows(item, n_items, B)
        _pair_flocks(b0, b1, inputs, pairs, results, per_flock, sums, no_grid)


def pair_pass_parts(x0, x, v, counted_fly, counted_alive, agents, pairs, results, split):
    """:func:`pair_pass` of flocks one at a time, each flock's pairs shared out in ``split``
    parts across cores, each part adding into arrays of its own, summed after in part order."""
    B, M, D = x.shape
    N = Pairs(*pairs).n_agents
    inputs = _Inputs(x0=x0, x=x, v=v, counted_fly=counted_fly, counted_alive=counted_alive,
                     agents=agents)
    per_flock = _per_flock(x, pairs)
    sums = np.zeros((B, split, 4))
    no_grid = no_cells(D)[:]
    parts = _Parts(touched=np.empty((split, M), np.int64),
                   colliding=np.empty((split, M), np.int64), nn2=np.empty((split, N)),
                   phi=np.empty((split, N)), count=np.empty((split, N), np.int64),
                   parent=np.empty((split, N), np.int64))
    for one in range(B):
        flock, grid = _flock_setup(one, inputs, pairs, per_flock, no_grid)
        shared, cells = flock[:], grid[:]
        for part in numba.prange(split):
            _pair_part(one, part, split, inputs, pairs, shared, cells, parts, sums)
        _flock_finish(one, split, inputs, pairs, flock, results, per_flock, parts, sums)
