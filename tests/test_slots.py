"""The observations' neighbour slots (:mod:`flockenv.sim.kernels.slots`): nearest first,
equally near ones by sender, and a total order whatever the fixes hold (a distance that
is not a number never leaves a slot pointing at no message)."""

import math

import numpy as np
import pytest

from flockenv.sim import kernels
from flockenv.sim.kernels.slots import nearest_first


def _messages(g, B, M, C, D):
    """Random message tables: each receiver's senders distinct, grid positions (ties)."""
    msg_count = g.integers(0, C + 1, (B, M)).astype(np.int32)
    msg_from = np.stack([np.stack([g.permutation(M)[:C] for _ in range(M)]) for _ in range(B)])
    return kernels.Messages(senders=msg_from.astype(np.int32), count=msg_count,
                            pos=g.integers(-3, 4, (B, M, C, D)).astype(float),
                            vel=g.normal(0, 1, (B, M, C, D)), time=g.uniform(0, 2, (B, M, C)))


def _slots(n_agents, k_slots, D, timeout):
    return kernels.Slots(n_agents=n_agents, slots=k_slots, timeout=timeout, pos_scale=2.0,
                         vel_scale=3.0, age_scale=4.0, pos_at=0, vel_at=k_slots * D,
                         age_at=2 * k_slots * D, mask_at=k_slots * (2 * D + 1))


def _reference(messages, own_p, own_v, t, timeout, N, k_slots):
    """The slots by their definition: nearest first (not a number: infinite), then by sender."""
    B, D = own_p.shape[0], own_p.shape[2]
    m = messages
    ref = np.zeros((B, N, k_slots * (2 * D + 2)), np.float32)
    for b in range(B):
        for i in range(N):
            shown = [e for e in range(m.count[b, i])
                     if m.senders[b, i, e] < N and m.time[b, i, e] > t[b] - timeout]
            d = [np.sqrt(((m.pos[b, i, e] - own_p[b, i]) ** 2).sum()) for e in shown]
            d = [x if x <= math.inf else math.inf for x in d]
            order = sorted(range(len(shown)), key=lambda q: (d[q], m.senders[b, i, shown[q]]))
            for s, q in enumerate(order[:k_slots]):
                e, vel = shown[q], (k_slots + s) * D
                ref[b, i, s * D:(s + 1) * D] = (m.pos[b, i, e] - own_p[b, i]) / 2.0
                ref[b, i, vel:vel + D] = (m.vel[b, i, e] - own_v[b, i]) / 3.0
                ref[b, i, 2 * k_slots * D + s] = (t[b] - m.time[b, i, e]) / 4.0
                ref[b, i, k_slots * (2 * D + 1) + s] = 1.0
    return ref


@pytest.mark.parametrize("k_slots", [1, 3, 6, 12])
def test_neighbor_slots_order_by_distance_then_sender(k_slots):
    """Slots hold the shown messages (senders that are agents, younger than the timeout)
    nearest first, equally near ones by sender; few messages are ranked, many are put in
    order one by one, and both give this order.  Positions on a grid make ties common."""
    g = np.random.default_rng(k_slots)
    B, N, M, C, D = 3, 14, 15, 14, 2
    messages = _messages(g, B, M, C, D)
    own_p, own_v = g.integers(-1, 2, (B, M, D)).astype(float), g.normal(0, 1, (B, M, D))
    t, timeout = np.full(B, 2.0), 1.5
    ref = _reference(messages, own_p, own_v, t, timeout, N, k_slots)
    for split in (1, 2):
        out = np.zeros_like(ref)
        kernels.neighbor_slots(out, kernels.packed(messages), own_p, own_v, t,
                               kernels.packed(_slots(N, k_slots, D, timeout)), split)
        np.testing.assert_array_equal(out, ref)


@pytest.mark.parametrize("k_slots", [1, 2, 3, 5, 8])
@pytest.mark.parametrize("n", [0, 1, 2, 5, 9, 16])
def test_nearest_first_is_a_total_order_with_distances_not_numbers(n, k_slots):
    """Fed distances that are NaN or infinite (and ties), the ranking still writes
    ``min(n, k)`` distinct valid indices, finite distances first in order, the rest by
    tie: both ways (ranks for few, insertion for many) on the same draws."""
    g = np.random.default_rng(100 * n + k_slots)
    for _ in range(20):
        dist = g.integers(0, 4, n).astype(float)
        dist[g.random(n) < 0.4] = np.nan
        dist[g.random(n) < 0.1] = np.inf
        tie = g.permutation(3 * n)[:n].astype(np.int64)
        want = sorted(range(n), key=lambda f: (dist[f] if dist[f] <= math.inf else math.inf,
                                               tie[f]))[:k_slots]
        order = np.full(max(n, 1), -1, np.int64)             # (never left to chance)
        nearest_first(dist.copy(), tie, n, k_slots, order, np.empty(max(n, 1)))
        got = order[:min(n, k_slots)]
        assert ((got >= 0) & (got < n)).all() and len(set(got.tolist())) == len(got)
        assert got.tolist() == want


@pytest.mark.parametrize("k_slots", [2, 6])
def test_neighbor_slots_put_messages_not_numbers_last(k_slots):
    """Messages whose positions hold NaN (a fix gone bad) take the last slots, by sender;
    every other slot is as without them, and the masks count every shown message."""
    g = np.random.default_rng(7 + k_slots)
    B, N, M, C, D = 2, 10, 11, 10, 2
    messages = _messages(g, B, M, C, D)
    messages.pos[g.random((B, M, C)) < 0.5] = np.nan
    own_p, own_v = g.integers(-1, 2, (B, M, D)).astype(float), g.normal(0, 1, (B, M, D))
    own_p[0, 3] = np.nan                                     # an agent's own fix too
    t, timeout = np.full(B, 2.0), 1.5
    ref = _reference(messages, own_p, own_v, t, timeout, N, k_slots)
    out = np.zeros_like(ref)
    kernels.neighbor_slots(out, kernels.packed(messages), own_p, own_v, t,
                           kernels.packed(_slots(N, k_slots, D, timeout)), 1)
    np.testing.assert_array_equal(out, ref)
