"""The observations' neighbour slots (:mod:`flockenv.sim.kernels.slots`): nearest first,
equally near ones by sender, and a total order whatever the fixes hold (a distance that
is not a number never leaves a slot pointing at no message)."""

import math

import numpy as np
import pytest

from flockenv.sim import kernels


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
def test_distances_not_numbers_leave_no_slot_without_a_message_of_its_own(k_slots):
    """Fed distances that are NaN or infinite (positions that are), with ties: every slot
    in use shows a distinct valid entry of the table (read back from the velocities, which
    hold each entry's index), finite distances first in order, then the rest by sender;
    few messages (ranks) and many (insertion) alike."""
    g = np.random.default_rng(k_slots)
    B, N, C, D = 4, 17, 16, 2
    for _ in range(10):
        count = g.integers(0, C + 1, (B, N)).astype(np.int32)
        senders = np.stack([np.stack([np.delete(g.permutation(N), i)[:C] for i in range(N)])
                            for _ in range(B)]).astype(np.int32)
        pos = g.integers(-2, 3, (B, N, C, D)).astype(float)
        pos[g.random((B, N, C)) < 0.4] = np.nan
        pos[g.random((B, N, C)) < 0.1] = np.inf
        vel = np.broadcast_to(np.arange(C, dtype=float)[:, None], (B, N, C, D)).copy()
        messages = kernels.Messages(senders=senders, count=count, pos=pos, vel=vel,
                                    time=np.full((B, N, C), 1.0))
        own_p, own_v = np.zeros((B, N, D)), np.zeros((B, N, D))
        layout = kernels.Slots(n_agents=N, slots=k_slots, timeout=5.0, pos_scale=1.0,
                               vel_scale=1.0, age_scale=1.0, pos_at=0, vel_at=k_slots * D,
                               age_at=2 * k_slots * D, mask_at=k_slots * (2 * D + 1))
        out = np.full((B, N, k_slots * (2 * D + 2)), -7.0, np.float32)
        kernels.neighbor_slots(out, kernels.packed(messages), own_p, own_v, np.full(B, 1.0),
                               kernels.packed(layout), 1)
        for b in range(B):
            for i in range(N):
                n = count[b, i]
                used = out[b, i, layout.mask_at:layout.mask_at + k_slots]
                assert used.tolist() == [1.0] * min(n, k_slots) + [0.0] * max(k_slots - n, 0)
                shown = out[b, i, layout.vel_at:layout.vel_at + k_slots * D:D][:min(n, k_slots)]
                entries = shown.astype(np.int64).tolist()
                assert all(0 <= e < n for e in entries) and len(set(entries)) == len(entries)
                d = np.sqrt((pos[b, i, :n] ** 2).sum(-1))
                d = np.where(d <= np.inf, d, np.inf)
                want = sorted(range(n), key=lambda e: (d[e], senders[b, i, e]))[:k_slots]
                assert entries == want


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
