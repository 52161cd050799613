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
"""

import functools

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
