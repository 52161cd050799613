"""Order and safety metrics for a flock, computed from the true simulator states.

All functions are pure numpy, vectorised over agents and pairs, and batched over
any leading dimensions: positions ``x`` and velocities ``v`` are shaped
``(..., N, dim)`` and results keep the leading ``...`` shape (0-d arrays when
there are none). They include the velocity correlation of eq. 10 and the inner
(per-time-step) average of the local correlation of eq. 11 of Vásárhelyi et al.
(2014), "Outdoor flocking and formation flight with autonomous aerial robots",
plus nearest-neighbour, collision and cluster statistics. Conventions used
throughout: a mean over an empty set (of pairs, neighbours or agents) is 0.0,
agents slower than ``eps`` have a zero unit velocity, and no function returns
NaN or inf except :func:`nearest_neighbor_distances` for ``N < 2``.  Functions
that need pair distances accept ``dist=``, a precomputed :func:`pair_distances`
of ``x``, so several metrics of one state share one computation.

The whole-task scores (speed, arena, cohesion, target and formation errors) are per
time step too; :func:`fitness_2018` combines their time averages into the fitness of
Vásárhelyi et al. (2018), "Optimized flocking of autonomous drones in confined
environments", Science Robotics 3, eaat3536.
"""

import dataclasses
import functools
import math
import numbers
import typing

import numpy as np

__all__ = [
    "unit_vectors",
    "velocity_correlation",
    "pair_distances",
    "agent_velocity_correlation",
    "local_velocity_correlation",
    "nearest_neighbor_distances",
    "nearest_neighbor_stats",
    "collision_matrix",
    "count_collisions",
    "segment_collisions",
    "clusters",
    "mean_speed",
    "arena_exits",
    "cluster_velocity_correlation",
    "speed_ratio",
    "speed_within_tolerance",
    "arena_scores",
    "cohesion_scores",
    "flock_center",
    "target_distance",
    "neighbor_distance_error",
    "ring_formation_radius",
    "ring_offsets",
    "ring_radius_error",
    "line_offsets",
    "line_straightness",
    "collision_ratio",
    "smooth_step",
    "gaussian_decay",
    "rational_decay",
    "FitnessTolerances",
    "Fitness2018",
    "fitness_2018",
]


def _as_states(a, name):
    """Convert to a float64 array shaped ``(..., N, dim)``."""
    a = np.asarray(a, dtype=np.float64)
    if a.ndim < 2:
        raise ValueError(f"{name} must be shaped (..., N, dim), got shape {a.shape}")
    return a


@functools.lru_cache(maxsize=32)
def _offdiag(n):
    """Bool ``(n, n)``: True off the diagonal (cached, read-only)."""
    m = ~np.eye(n, dtype=bool)
    m.flags.writeable = False
    return m


@functools.lru_cache(maxsize=32)
def _upper(n):
    """Bool ``(n, n)``: True strictly above the diagonal (pairs i < j; cached, read-only)."""
    m = np.triu(np.ones((n, n), dtype=bool), k=1)
    m.flags.writeable = False
    return m


def _distances(x, dist):
    """``dist`` if given (a precomputed :func:`pair_distances` of ``x``), else computed."""
    return pair_distances(x) if dist is None else dist


def _pair_dots(u):
    """``(..., N, N)`` dot products ``u_i . u_j``."""
    return np.einsum("...id,...jd->...ij", u, u)


def _mask_pairs(adj, mask):
    """Remove pairs involving agents with ``mask`` False (``mask`` is ``(..., N)``)."""
    if mask is None:
        return adj
    mask = np.asarray(mask, dtype=bool)
    return adj & mask[..., :, None] & mask[..., None, :]


def unit_vectors(v, eps=1e-9):
    """Unit vectors along each agent's velocity.

    Parameters
    ----------
    v : array_like, shape (..., N, dim)
        Velocities [m/s].
    eps : float
        Speeds below ``eps`` [m/s] are treated as zero.

    Returns
    -------
    ndarray, shape (..., N, dim)
        ``v / |v|``, and exactly 0 where ``|v| < eps``.
    """
    v = _as_states(v, "v")
    speed = np.linalg.norm(v, axis=-1, keepdims=True)
    moving = speed >= eps
    return np.where(moving, v / np.where(moving, speed, 1.0), 0.0)


def _alive(u, mask):
    """``mask`` as a float (..., N, 1) weight, or ones; and the number of agents (...)."""
    if mask is None:
        return 1.0, np.full(u.shape[:-2], u.shape[-2], dtype=float)
    m = np.asarray(mask, dtype=float)[..., None]
    return m, m[..., 0].sum(axis=-1)


def velocity_correlation(v, mask=None):
    """Velocity correlation (order parameter), eq. 10.

    ``Phi = 2 / (N (N - 1)) * sum_{i<j} vhat_i . vhat_j``, computed in O(N) as
    ``(|sum_i vhat_i|^2 - sum_i |vhat_i|^2) / (N (N - 1))``.

    Parameters
    ----------
    v : array_like, shape (..., N, dim)
        Velocities [m/s].

    Returns
    -------
    ndarray, shape (...)
        Dimensionless, in [-1, 1]. Zero-speed agents contribute 0 to their pairs
        but still count in the denominator. ``N < 2`` gives 0.0 (mean over an
        empty set of pairs).  With ``mask`` (bool (..., N)) only those agents count.
    """
    w, n = _alive(unit_vectors(v), mask)
    u = unit_vectors(v) * w
    total = u.sum(axis=-2)
    pair_sum2 = np.sum(total * total, axis=-1) - np.sum(u * u, axis=(-2, -1))
    return np.asarray(np.where(n >= 2, pair_sum2 / np.maximum(n * (n - 1), 1), 0.0))


def pair_distances(x):
    """Euclidean distances between all pairs of agents.

    Parameters
    ----------
    x : array_like, shape (..., N, dim)
        Positions [m].

    Returns
    -------
    ndarray, shape (..., N, N)
        ``d[..., i, j] = |x_j - x_i|`` [m]; symmetric with an exactly 0 diagonal.
    """
    x = _as_states(x, "x")
    diff = x[..., None, :, :] - x[..., :, None, :]
    return np.sqrt(np.sum(diff * diff, axis=-1))


def agent_velocity_correlation(x, v, radius, *, mask=None, dist=None):
    """Per-agent mean velocity alignment with its neighbours within ``radius``.

    Parameters
    ----------
    x, v : array_like, shape (..., N, dim)
        Positions [m] and velocities [m/s].
    radius : float
        Neighbourhood radius [m]; ``j`` is a neighbour of ``i`` if
        ``|x_j - x_i| < radius`` and ``j != i``. May be ``np.inf``.
    mask : array_like of bool, shape (..., N), optional
        Agents that exist. Masked-out agents are never neighbours and get 0.

    Returns
    -------
    ndarray, shape (..., N)
        Mean of ``vhat_i . vhat_j`` over the neighbours of ``i``; 0.0 where
        ``i`` has no neighbour (mean over an empty set).
    """
    u = unit_vectors(v)
    n = u.shape[-2]
    adj = (_distances(x, dist) < radius) & _offdiag(n)
    adj = _mask_pairs(adj, mask)
    total = np.sum(np.where(adj, _pair_dots(u), 0.0), axis=-1)
    count = adj.sum(axis=-1)
    return np.where(count > 0, total / np.maximum(count, 1), 0.0)


def local_velocity_correlation(x, v, radius, return_count=False, mask=None, dist=None):
    """Local velocity correlation: the inner (one time step) average of eq. 11.

    Mean of ``vhat_i . vhat_j`` over unordered pairs ``i < j`` with
    ``|x_j - x_i| < radius``.

    Parameters
    ----------
    x, v : array_like, shape (..., N, dim)
        Positions [m] and velocities [m/s].
    radius : float
        Pair distance threshold [m]; may be ``np.inf``.
    return_count : bool
        Also return the number of pairs averaged over.

    Returns
    -------
    value : ndarray, shape (...)
        Dimensionless, in [-1, 1]; 0.0 where there is no such pair.
    n_pairs : ndarray of int, shape (...)
        Only if ``return_count``: number of pairs closer than ``radius``.

    With ``mask`` (bool (..., N)) only pairs of those agents count.
    """
    u = unit_vectors(v)
    n = u.shape[-2]
    adj = _mask_pairs((_distances(x, dist) < radius) & _upper(n), mask)
    total = np.sum(np.where(adj, _pair_dots(u), 0.0), axis=(-2, -1))
    count = adj.sum(axis=(-2, -1))
    value = np.asarray(np.where(count > 0, total / np.maximum(count, 1), 0.0))
    if return_count:
        return value, np.asarray(count, dtype=np.int64)
    return value


def nearest_neighbor_distances(x, mask=None, dist=None):
    """Distance from each agent to its nearest other agent.

    Parameters
    ----------
    x : array_like, shape (..., N, dim)
        Positions [m].

    Returns
    -------
    ndarray, shape (..., N)
        Nearest-neighbour distance [m]. Exception to the no-inf rule: ``np.inf``
        for every agent when ``N < 2`` (there is no other agent), and, with ``mask``
        (bool (..., N)), for agents left without another masked-in agent.
    """
    x = _as_states(x, "x")
    n = x.shape[-2]
    if n < 2:
        return np.full(x.shape[:-1], np.inf)
    d = np.where(_mask_pairs(np.broadcast_to(_offdiag(n), x.shape[:-2] + (n, n)), mask),
                 _distances(x, dist), np.inf)
    return d.min(axis=-1)


def nearest_neighbor_stats(x, mask=None, dist=None):
    """Mean and population std over agents of the nearest-neighbour distance.

    This is the inter-agent distance quantity of the paper's Fig. 6.

    Parameters
    ----------
    x : array_like, shape (..., N, dim)
        Positions [m].

    Returns
    -------
    mean, std : ndarray, shape (...)
        [m]; std uses ``ddof=0``. Both 0.0 when ``N < 2``.  With ``mask`` (bool
        (..., N)) over those agents only (0.0 when fewer than 2).
    """
    x = _as_states(x, "x")
    if x.shape[-2] < 2:
        zero = np.zeros(x.shape[:-2])
        return zero, zero.copy()
    nn = nearest_neighbor_distances(x, mask, dist)
    if mask is None:
        return np.asarray(nn.mean(axis=-1)), np.asarray(nn.std(axis=-1))
    m = np.asarray(mask, bool)
    n = m.sum(axis=-1)
    ok = m & np.isfinite(nn)
    nn = np.where(ok, nn, 0.0)
    mean = nn.sum(axis=-1) / np.maximum(n, 1)
    var = (np.where(ok, (nn - mean[..., None]) ** 2, 0.0)).sum(axis=-1) / np.maximum(n, 1)
    enough = n >= 2
    return np.asarray(np.where(enough, mean, 0.0)), np.asarray(np.where(enough, np.sqrt(var), 0.0))


def collision_matrix(x, r, dist=None):
    """Pairs of agents closer than ``r``.

    Parameters
    ----------
    x : array_like, shape (..., N, dim)
        Positions [m].
    r : float
        Collision distance [m] (strict: distance exactly ``r`` is no collision).

    Returns
    -------
    ndarray of bool, shape (..., N, N)
        Symmetric, False on the diagonal.
    """
    x = _as_states(x, "x")
    return (_distances(x, dist) < r) & _offdiag(x.shape[-2])


def count_collisions(x, r):
    """Number of unordered pairs closer than ``r``.

    Parameters
    ----------
    x : array_like, shape (..., N, dim)
        Positions [m].
    r : float
        Collision distance [m].

    Returns
    -------
    ndarray of int, shape (...)
    """
    x = _as_states(x, "x")
    hits = (pair_distances(x) < r) & _upper(x.shape[-2])
    return np.asarray(hits.sum(axis=(-2, -1)), dtype=np.int64)


def segment_collisions(x0, x1, r):
    """Continuous-time pair collisions over one time interval.

    Each pair's relative position is assumed to move linearly,
    ``p(s) = p0 + s (p1 - p0)`` for ``s`` in [0, 1], between its values at the
    start (``x0``) and end (``x1``) of the interval. The set where
    ``|p(s)| < r`` is one (possibly empty) interval of ``s``, found from the
    quadratic ``a s^2 + b s + c < 0`` with a cancellation-free root formula.

    Parameters
    ----------
    x0, x1 : array_like, shape (..., N, dim)
        Positions [m] at the start and end of the interval.
    r : float
        Collision distance [m] (strict inequality).

    Returns
    -------
    touched : ndarray of bool, shape (..., N, N)
        ``fraction > 0``, or the pair is within ``r`` at ``s = 0`` or ``s = 1``.
    fraction : ndarray of float, shape (..., N, N)
        Measure in [0, 1] of the ``s`` where the pair is closer than ``r``.
        Zero relative motion gives exactly 1 (inside) or 0 (outside); a tangent
        pass (closest approach exactly ``r``) gives 0.
    entered : ndarray of bool, shape (..., N, N)
        ``touched`` and not inside at ``s = 0``: a collision event, including a
        pair that enters and leaves within the interval. A pair cannot enter
        twice in one interval.

    All three are symmetric with a False / 0 diagonal.
    """
    x0 = _as_states(x0, "x0")
    x1 = _as_states(x1, "x1")
    n = x0.shape[-2]
    p0 = x0[..., None, :, :] - x0[..., :, None, :]
    p1 = x1[..., None, :, :] - x1[..., :, None, :]
    dp = p1 - p0
    r2 = np.asarray(r, dtype=np.float64) ** 2
    a = np.sum(dp * dp, axis=-1)
    b = 2.0 * np.sum(p0 * dp, axis=-1)
    c = np.sum(p0 * p0, axis=-1) - r2
    inside0 = c < 0.0
    inside1 = np.sum(p1 * p1, axis=-1) < r2

    with np.errstate(all="ignore"):
        disc = b * b - 4.0 * a * c
        crossing = (a > 0.0) & (disc > 0.0)
        # Stable roots: q = -(b + sign(b) sqrt(disc)) / 2, roots q/a and c/q.
        # On `crossing`, |q| >= sqrt(disc)/2 > 0 and a > 0; elsewhere use dummies.
        sq = np.sqrt(np.where(crossing, disc, 1.0))
        q = -0.5 * (b + np.where(b >= 0.0, sq, -sq))
        q = np.where(crossing, q, 1.0)
        s_a = np.where(crossing, q / np.where(crossing, a, 1.0), 0.0)
        s_b = np.where(crossing, c / q, 0.0)
        lo = np.maximum(np.minimum(s_a, s_b), 0.0)
        hi = np.minimum(np.maximum(s_a, s_b), 1.0)
        moving_frac = np.clip(hi - lo, 0.0, 1.0)
    static_frac = np.where(inside0, 1.0, 0.0)
    fraction = np.where(a > 0.0, np.where(crossing, moving_frac, 0.0), static_frac)

    off = _offdiag(n)
    fraction = np.where(off, fraction, 0.0)
    touched = ((fraction > 0.0) | inside0 | inside1) & off
    entered = touched & ~inside0
    return touched, fraction, entered


def clusters(x, radius, mask=None, dist=None):
    """Connected components of the graph linking agents closer than ``radius``.

    Computed by vectorised min-label propagation: ``labels = min(labels, min
    over neighbours of labels)`` repeated until nothing changes (the loop runs
    over iterations, at most N, not over agents).

    Parameters
    ----------
    x : array_like, shape (..., N, dim)
        Positions [m].
    radius : float
        Link distance [m] (strict); components are transitive closures.
    mask : array_like of bool, shape (..., N), optional
        Agents that exist; masked-out agents belong to no component.

    Returns
    -------
    labels : ndarray of int, shape (..., N)
        Smallest agent index in each agent's component; -1 for masked-out agents.
    n_clusters : ndarray of int, shape (...)
        Number of components (an isolated agent is its own component).
    largest : ndarray of int, shape (...)
        Size of the largest component; 0 if every agent is masked out or N = 0.
    """
    x = _as_states(x, "x")
    n = x.shape[-2]
    lead = x.shape[:-2]
    if mask is not None:
        mask = np.asarray(mask, dtype=bool)
        lead = np.broadcast_shapes(lead, mask.shape[:-1])
        alive = np.broadcast_to(mask, lead + (n,))
    else:
        alive = np.ones(lead + (n,), dtype=bool)
    if n == 0:
        zero = np.zeros(lead, dtype=np.int64)
        return np.zeros(lead + (0,), dtype=np.int64), zero, zero.copy()

    adj = (_distances(x, dist) < radius) & _offdiag(n)
    adj = np.broadcast_to(_mask_pairs(adj, alive), lead + (n, n))
    idx = np.arange(n, dtype=np.int64)
    sentinel = n  # larger than any real label; masked agents keep it
    labels = np.where(alive, idx, sentinel)
    while True:
        neigh = np.where(adj, labels[..., None, :], sentinel).min(axis=-1)
        new = np.minimum(labels, neigh)
        if np.array_equal(new, labels):
            break
        labels = new
    labels = np.where(alive, labels, -1)

    n_clusters = np.sum(labels == idx, axis=-1).astype(np.int64)
    sizes = np.sum(labels[..., :, None] == idx, axis=-2)  # (..., N) per root
    largest = sizes.max(axis=-1).astype(np.int64)
    return labels, np.asarray(n_clusters), np.asarray(largest)


def mean_speed(v, mask=None):
    """Mean over agents of the speed ``|v|``.

    Parameters
    ----------
    v : array_like, shape (..., N, dim)
        Velocities [m/s].

    Returns
    -------
    ndarray, shape (...)
        [m/s]; 0.0 when ``N = 0`` (mean over an empty set).
    """
    v = _as_states(v, "v")
    if v.shape[-2] == 0:
        return np.zeros(v.shape[:-2])
    if mask is None:
        return np.asarray(np.linalg.norm(v, axis=-1).mean(axis=-1))
    m = np.asarray(mask, float)
    return np.asarray((np.linalg.norm(v, axis=-1) * m).sum(-1) / np.maximum(m.sum(-1), 1))


def arena_exits(x, arena, mask=None):
    """Agents outside the flight area (outside the arena or inside an obstacle).

    Parameters
    ----------
    x : array_like, shape (..., N, dim)
        Positions [m].
    arena : flockenv.geometry.Arena
        The flight area.

    Returns
    -------
    n_outside : ndarray of int, shape (...)
        Number of agents outside.
    max_distance : ndarray, shape (...)
        Largest distance outside [m]; 0.0 when every agent is inside (or ``N = 0``).
    distance : ndarray, shape (..., N)
        Each agent's distance outside [m], 0 inside.
    """
    x = _as_states(x, "x")
    outside, distance = arena.outside(x)
    if mask is not None:  # masked-out agents are nowhere
        m = np.asarray(mask, bool)
        outside, distance = outside & m, np.where(m, distance, 0.0)
    max_distance = distance.max(axis=-1) if x.shape[-2] else np.zeros(x.shape[:-2])
    return np.asarray(outside.sum(axis=-1)), np.asarray(max_distance), distance


# --- whole-task scores (per time step; a caller averages them over time) ------


def _existing(shape, mask):
    """Bool ``(..., N)`` of the agents that exist: ``mask`` broadcast, or all of them."""
    if mask is None:
        return np.ones(shape, dtype=bool)
    mask = np.asarray(mask, dtype=bool)
    return np.broadcast_to(mask, np.broadcast_shapes(shape, mask.shape))


def _share(count, n):
    """``count / n`` as floats, 0.0 where ``n = 0`` (a share of an empty set)."""
    count, n = np.asarray(count, dtype=float), np.asarray(n, dtype=float)
    return np.asarray(np.where(n > 0, count / np.maximum(n, 1.0), 0.0))


def _check(value, name, allowed, ok):
    """``value`` as a float array; ValueError naming ``name`` and ``allowed`` unless ``ok``."""
    try:
        a = np.asarray(value, dtype=np.float64)
    except (TypeError, ValueError):
        a = np.array(np.nan)
    if not (np.all(np.isfinite(a)) and np.all(ok(a))):
        raise ValueError(f"{name} must be {allowed} (got {value!r})")
    return a


def _positive(value, name, unit=""):
    return _check(value, name, f"a finite number > 0{unit}", lambda a: a > 0.0)


def _per_flock(value, lead, name):
    """``value`` (an array) if it broadcasts to the flocks' shape ``lead`` without widening it."""
    try:
        fits = np.broadcast_shapes(value.shape, lead) == tuple(lead)
    except ValueError:
        fits = False
    if not fits:
        raise ValueError(f"{name} must be one per flock, shaped like (a tail of) {tuple(lead)} "
                         f"or a single value (got shape {value.shape})")
    return value


def _nonnegative(value, name, unit=""):
    return _check(value, name, f"a finite number >= 0{unit}", lambda a: a >= 0.0)


def cluster_velocity_correlation(x, v, radius, *, mask=None, dist=None, components=None):
    """Velocity correlation within clusters, weighted by agents.

    Clusters are the components of :func:`clusters` for link distance ``radius``.  Each
    agent in a cluster of two or more gets the mean of ``vhat_i . vhat_j`` over the other
    members ``j`` of its cluster; the score is the mean of that over those agents.  This
    is the 2018 study's correlation "within clusters"; it equals the mean over clusters of
    size >= 2 of each cluster's eq. 10 correlation weighted by the cluster's size (its
    agents, not its pairs).  Isolated agents take no part.

    Parameters
    ----------
    x, v : array_like, shape (..., N, dim)
        Positions [m] and velocities [m/s].
    radius : float
        Link distance of the clusters [m] (strict, transitive).
    mask : array_like of bool, shape (..., N), optional
        Agents that exist.
    components : tuple, optional
        What :func:`clusters` returns for these ``x``, ``radius`` and ``mask`` (so that
        several scores of one state share one computation, as ``dist=`` does).

    Returns
    -------
    ndarray, shape (...)
        Dimensionless, in [-1, 1]; 0.0 where no cluster has two agents.
    """
    u = unit_vectors(v)
    labels = (components or clusters(x, radius, mask=mask, dist=dist))[0]
    n = labels.shape[-1]
    member = labels[..., :, None]
    same = (member == labels[..., None, :]) & (member >= 0) & _offdiag(n)
    count = same.sum(axis=-1)
    per_agent = np.sum(np.where(same, _pair_dots(u), 0.0), axis=-1) / np.maximum(count, 1)
    in_cluster = count > 0
    total = np.sum(np.where(in_cluster, per_agent, 0.0), axis=-1)
    return _share(total, in_cluster.sum(axis=-1))


def speed_ratio(v, v_flock, mask=None):
    """Mean speed over the commanded flocking speed.

    Parameters
    ----------
    v : array_like, shape (..., N, dim)
        Velocities [m/s].
    v_flock : float or array_like, shape (...)
        Commanded speed [m/s], > 0 (a ratio to a zero speed is undefined: ValueError);
        one per flock, or one for all.

    Returns
    -------
    ndarray, shape (...)
        ``mean_i |v_i| / v_flock`` (dimensionless; 1 at the commanded speed); 0.0 when
        no agent exists.
    """
    v = _as_states(v, "v")
    v_flock = _per_flock(_positive(v_flock, "v_flock", " [m/s]"), v.shape[:-2], "v_flock")
    return np.asarray(mean_speed(v, mask) / v_flock)


def speed_within_tolerance(v, v_flock, rel_tol=0.1, mask=None):
    """Share of the agents flying at the commanded speed, within a relative tolerance.

    Parameters
    ----------
    v : array_like, shape (..., N, dim)
        Velocities [m/s].
    v_flock : float or array_like, shape (...)
        Commanded speed [m/s], > 0 (ValueError otherwise).
    rel_tol : float
        Relative tolerance, >= 0: agent ``i`` counts if ``| |v_i| - v_flock | <=
        rel_tol * v_flock`` (inclusive).

    Returns
    -------
    ndarray, shape (...)
        Share of the existing agents, in [0, 1]; 0.0 when no agent exists.
    """
    v = _as_states(v, "v")
    v_flock = _per_flock(_positive(v_flock, "v_flock", " [m/s]"), v.shape[:-2], "v_flock")[..., None]
    rel_tol = _nonnegative(rel_tol, "rel_tol")
    alive = _existing(v.shape[:-1], mask)
    near = np.abs(np.linalg.norm(v, axis=-1) - v_flock) <= rel_tol * v_flock
    return _share((near & alive).sum(axis=-1), alive.sum(axis=-1))


def arena_scores(x, arena, mask=None):
    """How much of the flock is outside the flight area, and how far (from :func:`arena_exits`).

    Parameters
    ----------
    x : array_like, shape (..., N, dim)
        Positions [m].
    arena : flockenv.geometry.Arena
        The flight area (outside the arena or inside an obstacle is outside).
    mask : array_like of bool, shape (..., N), optional
        Agents that exist.

    Returns
    -------
    share_outside : ndarray, shape (...)
        Share of the existing agents outside, in [0, 1].
    mean_distance : ndarray, shape (...)
        Distance outside [m] averaged over all existing agents (those inside count 0).
    mean_distance_outside : ndarray, shape (...)
        Distance outside [m] averaged over the agents outside only (the 2018 study's
        wall term); 0.0 when none is outside.

    All three are 0.0 when no agent exists.
    """
    x = _as_states(x, "x")
    n_out, _, distance = arena_exits(x, arena, mask)
    n = _existing(x.shape[:-1], mask).sum(axis=-1)
    total = distance.sum(axis=-1)
    return _share(n_out, n), _share(total, n), _share(total, n_out)


def cohesion_scores(x, radius, mask=None, dist=None, components=None):
    """Disconnected agents and cluster sizes of :func:`clusters` for link distance ``radius``.

    Parameters
    ----------
    x : array_like, shape (..., N, dim)
        Positions [m].
    radius : float
        Range [m] (strict): an agent is disconnected when no other existing agent is
        closer than ``radius``; clusters link agents closer than ``radius``.
    mask : array_like of bool, shape (..., N), optional
        Agents that exist.
    components : tuple, optional
        What :func:`clusters` returns for these ``x``, ``radius`` and ``mask``.

    Returns
    -------
    n_disconnected : ndarray of int, shape (...)
        Number of disconnected agents.
    disconnected_share : ndarray, shape (...)
        ``n_disconnected`` over the number of existing agents.
    largest_share : ndarray, shape (...)
        Size of the largest cluster over the number of existing agents (1 for one flock).
    smallest : ndarray of int, shape (...)
        Size of the smallest cluster (a disconnected agent is a cluster of 1).

    Every value is 0 when no agent exists.
    """
    x = _as_states(x, "x")
    labels, _, largest = components or clusters(x, radius, mask=mask, dist=dist)
    idx = np.arange(labels.shape[-1])
    sizes = np.sum(labels[..., :, None] == idx, axis=-2)  # (..., N): the cluster rooted at j
    singles = np.asarray((sizes == 1).sum(axis=-1), dtype=np.int64)
    n = (labels >= 0).sum(axis=-1)
    big = labels.shape[-1] + 1
    smallest = np.where(sizes > 0, sizes, big).min(axis=-1, initial=big)
    smallest = np.asarray(np.where(n > 0, smallest, 0), dtype=np.int64)
    return singles, _share(singles, n), _share(largest, n), smallest


def flock_center(x, mask=None):
    """Centre of mass of the existing agents.

    Parameters
    ----------
    x : array_like, shape (..., N, dim)
        Positions [m].

    Returns
    -------
    ndarray, shape (..., dim)
        [m]; 0 when no agent exists.
    """
    x = _as_states(x, "x")
    w = _existing(x.shape[:-1], mask).astype(float)
    n = w.sum(axis=-1)[..., None]
    return np.sum(x * w[..., None], axis=-2) / np.maximum(n, 1.0)


def target_distance(x, target, mask=None):
    """Distance of the flock's centre (:func:`flock_center`) from a target position.

    Parameters
    ----------
    x : array_like, shape (..., N, dim)
        Positions [m].
    target : array_like, shape (..., dim)
        Target position [m], one per flock or one for all.

    Returns
    -------
    ndarray, shape (...)
        [m]; 0.0 when no agent exists (there is no centre).
    """
    x = _as_states(x, "x")
    target = np.asarray(target, dtype=np.float64)
    if target.ndim < 1 or target.shape[-1] != x.shape[-1]:
        raise ValueError(f"target must be shaped (..., {x.shape[-1]}), got shape {target.shape}")
    _per_flock(target[..., 0], x.shape[:-2], "target")
    d = np.linalg.norm(flock_center(x, mask) - target, axis=-1)
    n = _existing(x.shape[:-1], mask).sum(axis=-1)
    return np.asarray(np.where(n > 0, d, 0.0))


def neighbor_distance_error(x, r0, mask=None, dist=None):
    """The formation measure of the paper's Fig. 6: closest-neighbour distances against ``r0``.

    Parameters
    ----------
    x : array_like, shape (..., N, dim)
        Positions [m].
    r0 : float or array_like, shape (...)
        Commanded equilibrium distance [m], > 0.

    Returns
    -------
    mean_error : ndarray, shape (...)
        Mean nearest-neighbour distance minus ``r0`` [m] (negative: too tight).
    std : ndarray, shape (...)
        Population std of the nearest-neighbour distances [m] (the paper's stability
        measure, "as small as 1 m").

    Both are 0.0 where fewer than two agents exist (no neighbour distance).
    """
    x = _as_states(x, "x")
    r0 = _per_flock(_positive(r0, "r0", " [m]"), x.shape[:-2], "r0")
    mean, std = nearest_neighbor_stats(x, mask, dist)
    enough = _existing(x.shape[:-1], mask).sum(axis=-1) >= 2
    return np.asarray(np.where(enough, mean - r0, 0.0)), np.asarray(np.where(enough, std, 0.0))


def ring_formation_radius(r0, n):
    """The radius of a ring of ``n`` agents spaced ``r0`` apart: ``r0 / (2 sin(pi / n))``.

    Parameters
    ----------
    r0 : float or array_like
        Spacing [m] between ring neighbours (the chord), >= 0.
    n : int
        Agents on the ring, >= 2 (one agent has no ring: 0.0 for ``n < 2``).

    Returns
    -------
    ndarray
        [m].
    """
    r0 = _nonnegative(r0, "r0", " [m]")
    if n < 2:
        return np.zeros_like(r0)
    return np.asarray(r0 / (2 * math.sin(math.pi / n)))


def ring_offsets(x, radius, mask=None):
    """Each agent's offset from a ring of the commanded radius about the flock's centre.

    Parameters
    ----------
    x : array_like, shape (..., N, dim)
        Positions [m].
    radius : float or array_like, shape (...)
        Commanded ring radius [m], > 0.

    Returns
    -------
    ndarray, shape (..., N)
        ``|x_i - c| - radius`` [m], ``c`` the :func:`flock_center` (negative: inside the
        ring); 0.0 for an agent that does not exist.
    """
    x = _as_states(x, "x")
    radius = _per_flock(_positive(radius, "radius", " [m]"), x.shape[:-2], "radius")
    alive = _existing(x.shape[:-1], mask)
    err = np.linalg.norm(x - flock_center(x, mask)[..., None, :], axis=-1) - radius[..., None]
    return np.where(alive, err, 0.0)


def ring_radius_error(x, radius, mask=None):
    """A ring formation's radius against the commanded radius, measured from the flock's
    centre: the mean and the root mean square over the existing agents of their
    :func:`ring_offsets` (the parameters are its own).

    Returns
    -------
    mean_error : ndarray, shape (...)
        [m], negative when the ring is too small.
    rms_error : ndarray, shape (...)
        [m].

    Both are 0.0 when no agent exists.
    """
    err = ring_offsets(x, radius, mask)
    n = _existing(err.shape, mask).sum(axis=-1)
    return _share(err.sum(axis=-1), n), np.sqrt(_share((err * err).sum(axis=-1), n))


def _centred(x, alive, mask):
    """Positions about the :func:`flock_center`, 0 for an agent that does not exist (the
    best-fit line's input)."""
    return np.where(alive[..., None], x - flock_center(x, mask)[..., None, :], 0.0)


def line_offsets(x, mask=None):
    """Each agent's distance from the flock's best-fit line (that of :func:`line_straightness`:
    through the :func:`flock_center` along the principal axis of the positions).

    Parameters
    ----------
    x : array_like, shape (..., N, dim)
        Positions [m].

    Returns
    -------
    ndarray, shape (..., N)
        [m]; 0.0 for an agent that does not exist, and for every agent in one dimension.
        Their root mean square over the existing agents is :func:`line_straightness`.
    """
    x = _as_states(x, "x")
    alive = _existing(x.shape[:-1], mask)
    if x.shape[-2] == 0 or x.shape[-1] < 2:
        return np.zeros(np.broadcast_shapes(x.shape[:-1], alive.shape))
    centred = _centred(x, alive, mask)
    axis = np.linalg.svd(centred, full_matrices=False)[2][..., 0, :]  # (..., dim), unit
    along = np.einsum("...nd,...d->...n", centred, axis)
    across2 = np.einsum("...nd,...nd->...n", centred, centred) - along * along
    return np.where(alive, np.sqrt(np.maximum(across2, 0.0)), 0.0)


def line_straightness(x, mask=None):
    """A line formation's straightness: RMS distance of the agents from their best-fit line.

    The line passes through the :func:`flock_center` along the principal axis of the
    agents' positions (the first right singular vector of the centred positions), so the
    squared distances sum to the squared singular values other than the largest.

    Parameters
    ----------
    x : array_like, shape (..., N, dim)
        Positions [m].

    Returns
    -------
    ndarray, shape (...)
        [m]; 0 for agents on one straight line, and 0.0 when no agent exists.
    """
    x = _as_states(x, "x")
    alive = _existing(x.shape[:-1], mask)
    n = alive.sum(axis=-1)
    if x.shape[-2] == 0 or x.shape[-1] < 2:
        return np.zeros(np.broadcast_shapes(x.shape[:-2], n.shape))
    s = np.linalg.svd(_centred(x, alive, mask), compute_uv=False)  # (..., min(N, dim)), descending
    return np.sqrt(_share(np.sum(s[..., 1:] ** 2, axis=-1), n))


def collision_ratio(x, r, mask=None, dist=None):
    """Share of the pairs of agents closer than ``r``: ``2 n_pairs / (N (N - 1))``.

    Parameters
    ----------
    x : array_like, shape (..., N, dim)
        Positions [m].
    r : float
        Collision distance [m] (strict; the 2018 study uses 3 m).

    Returns
    -------
    ndarray, shape (...)
        In [0, 1]; 0.0 where fewer than two agents exist.
    """
    x = _as_states(x, "x")
    n_agents = x.shape[-2]
    hits = _mask_pairs((_distances(x, dist) < r) & _upper(n_agents), mask).sum(axis=(-2, -1))
    n = _existing(x.shape[:-1], mask).sum(axis=-1)
    return _share(2 * hits, n * (n - 1))


# --- the 2018 fitness ---------------------------------------------------------


def smooth_step(phi, phi0, d):
    """F1 of the 2018 fitness: a smooth step up to 1 at ``phi0``.

    ``0`` for ``phi <= phi0 - d``, ``sin^2(pi (phi - phi0 + d) / (2 d))`` between, and
    ``1`` for ``phi >= phi0`` (a half cosine from 0 to 1 over a width ``d``).

    Parameters
    ----------
    phi, phi0 : float or array_like
        The value and where the step reaches 1 (same units; they broadcast).
    d : float or array_like
        Width of the step, > 0.

    Returns
    -------
    ndarray
        In [0, 1].
    """
    phi = np.asarray(phi, dtype=np.float64)
    phi0 = np.asarray(phi0, dtype=np.float64)
    d = _positive(d, "d (the width of the step)")
    s = np.clip((phi - phi0 + d) / d, 0.0, 1.0)
    return np.asarray(np.sin(0.5 * np.pi * s) ** 2)


def gaussian_decay(phi, sigma):
    """F2 of the 2018 fitness: ``exp(-phi^2 / sigma^2)``, 1 at 0.

    Parameters
    ----------
    phi : float or array_like
    sigma : float or array_like
        Width, > 0 (units of ``phi``).

    Returns
    -------
    ndarray
        In (0, 1].
    """
    sigma = _positive(sigma, "sigma")
    phi = np.asarray(phi, dtype=np.float64)
    return np.asarray(np.exp(-(phi / sigma) ** 2))


def rational_decay(phi, a):
    """F3 of the 2018 fitness: ``a^2 / (phi + a)^2``, 1 at 0, 1/4 at ``phi = a``.

    Parameters
    ----------
    phi : float or array_like
        A count or ratio, >= 0.
    a : float or array_like
        Scale, > 0 (units of ``phi``).

    Returns
    -------
    ndarray
        In (0, 1].
    """
    a = _positive(a, "a")
    phi = _nonnegative(phi, "phi")
    return np.asarray(a * a / (phi + a) ** 2)


@dataclasses.dataclass(frozen=True)
class FitnessTolerances:
    """The tolerances of the 2018 fitness (:func:`fitness_2018`).

    The paper's table of them is not reproduced here; the defaults are those of the
    public implementations of the fitness (the group's ``robotsim`` order parameters,
    CoFlyers' ``evaluation_0_module`` and MOflock's ``transfer_funcs.py``).

    Attributes
    ----------
    v_tol : float
        Width of the speed step, as a fraction of ``v_flock``: ``F_speed =
        F1(speed, v_flock, v_tol * v_flock)``.  Default 1.5 / 4 (1.5 m/s at 4 m/s), as
        CoFlyers' ``vTol = 1.5/4*v_flock``.
    a_tol : float
        Scale of the collision-ratio term ``F3(collision_ratio, a_tol)``.  Sources
        disagree: CoFlyers uses 0.00003, and 0.03 is quoted too.  The default is
        0.00003, which makes a single pair in collision in a flock of 100 (ratio
        2 / 9900) cost most of the fitness: the 2018 study treats any collision as a
        failure.
    r_tol : float
        Width [m] of the wall term ``F2(distance outside, r_tol)``. Default 2 m
        (CoFlyers' ``rTol``).
    disconnected : float
        Scale of ``F3(disconnected agents, disconnected * N)``, as a fraction of the
        flock size N. Default 1/5 (N / 5, as MOflock).
    cluster : float
        ``F_cluster = F1(smallest cluster, cluster * N, cluster * N)``, as a fraction of
        N. Default 1/5 (N / 5 for both, as MOflock).
    """

    v_tol: float = 1.5 / 4.0
    a_tol: float = 3e-5
    r_tol: float = 2.0
    disconnected: float = 0.2
    cluster: float = 0.2

    def __post_init__(self):
        for f in dataclasses.fields(self):
            value = getattr(self, f.name)
            number = isinstance(value, numbers.Real) and not isinstance(value, bool)
            if not (number and np.isfinite(value) and value > 0):
                raise ValueError(f"FitnessTolerances.{f.name} must be a finite number > 0 "
                                 f"(got {value!r})")


class Fitness2018(typing.NamedTuple):
    """:func:`fitness_2018`: the total and its six parts, each in [0, 1]."""

    total: np.ndarray
    speed: np.ndarray
    collisions: np.ndarray
    wall: np.ndarray
    correlation: np.ndarray
    disconnected: np.ndarray
    cluster: np.ndarray


def fitness_2018(*, speed, collision_ratio, wall_distance, correlation, disconnected,
                 smallest_cluster, v_flock, n_agents, tolerances=FitnessTolerances()):
    """The total fitness of Vásárhelyi et al. (2018): the product of six parts.

    Every input is a time average over one flight (the caller averages the per-step
    scores, as the 2018 study did); all broadcast, so flights can be batched.

    Parameters
    ----------
    speed : array_like
        Mean speed [m/s], >= 0 (:func:`mean_speed`).  Its part is 1 at and above
        ``v_flock``: the step does not penalise flying faster.
    collision_ratio : array_like
        Share of the pairs in collision, >= 0 (:func:`collision_ratio`, 3 m in 2018).
    wall_distance : array_like
        Mean distance outside [m] of the agents outside, >= 0 (:func:`arena_scores`'s
        ``mean_distance_outside``).
    correlation : array_like
        Velocity correlation within clusters, in [-1, 1]
        (:func:`cluster_velocity_correlation`).
    disconnected : array_like
        Number of disconnected agents, >= 0 (:func:`cohesion_scores`).
    smallest_cluster : array_like
        Size of the smallest cluster, >= 0 (:func:`cohesion_scores`).  robotsim links
        clusters (and finds disconnected agents) within the alignment range plus the
        braking distance; the caller chooses that range.
    v_flock : float or array_like
        Commanded speed [m/s], > 0.
    n_agents : int or array_like
        Flock size N, > 0.
    tolerances : FitnessTolerances

    Returns
    -------
    Fitness2018
        ``speed = F1(speed, v_flock, v_tol v_flock)``, ``collisions = F3(collision_ratio,
        a_tol)``, ``wall = F2(wall_distance, r_tol)``, ``correlation = max(0,
        correlation)``, ``disconnected = F3(disconnected, N / 5)``, ``cluster =
        F1(smallest_cluster, N / 5, N / 5)``, and ``total``, their product.

    Raises
    ------
    ValueError
        For an input outside the range given above (naming it), or a ``v_flock`` or
        ``n_agents`` that is not > 0.
    """
    v_flock = _positive(v_flock, "v_flock", " [m/s]")
    n_agents = _positive(n_agents, "n_agents")
    speed = _nonnegative(speed, "speed", " [m/s]")
    correlation = _check(correlation, "correlation", "a finite number in [-1, 1]",
                         lambda a: np.abs(a) <= 1.0)
    smallest_cluster = _nonnegative(smallest_cluster, "smallest_cluster")
    collision_ratio = _nonnegative(collision_ratio, "collision_ratio")
    wall_distance = _nonnegative(wall_distance, "wall_distance", " [m]")
    disconnected = _nonnegative(disconnected, "disconnected")
    tol = tolerances
    parts = dict(
        speed=smooth_step(speed, v_flock, tol.v_tol * v_flock),
        collisions=rational_decay(collision_ratio, tol.a_tol),
        wall=gaussian_decay(wall_distance, tol.r_tol),
        correlation=np.asarray(np.maximum(correlation, 0.0)),
        disconnected=rational_decay(disconnected, tol.disconnected * n_agents),
        cluster=smooth_step(smallest_cluster, tol.cluster * n_agents, tol.cluster * n_agents),
    )
    total = functools.reduce(np.multiply, parts.values())
    return Fitness2018(total=np.asarray(total), **parts)
