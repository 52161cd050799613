"""The neighbour slots of the observations, and the leader's messages, from the message tables.

Agent i's slots hold, nearest first by measured distance (equally near: the lower
sender first), the senders j < N whose latest message is younger than the timeout:
message position and velocity relative to i's own fix, the message age, and mask 1;
unused slots are set to 0.  The order is total whatever the fixes hold: a distance that
is not a number counts as infinite (last), and messages equal in distance and sender go
in table order, so each slot shows a message of its own and every slot index is a valid
one.  :func:`neighbor_slots`'s work items (:mod:`~flockenv.sim.kernels.parts`) are ranges
of (flock, part of its agents).
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numba
import numpy as np

from flockenv.jit import jit
from flockenv.sim.kernels.parts import items, part_rows
from flockenv.sim.kernels.records import Messages, Slots

__all__ = ["neighbor_slots", "leader_messages"]


class _Own(NamedTuple):
    """What each agent observes from: its own fix, and its flock's time."""

    pos: np.ndarray  # (B, >= N, D) each agent's own fix
    vel: np.ndarray
    t: np.ndarray    # (B,) the flocks' times


@jit(inline="always")
def _slot_rows(b, i0, i1, out, messages, own, layout, dists, orders):
    """The slots of agents ``i0 .. i1 - 1`` of flock ``b`` (``dists``, ``orders``: scratch)."""
    msg_from, msg_count, msg_time = messages.senders, messages.count, messages.time
    msg_pos, msg_vel = messages.pos, messages.vel
    own_p, own_v, t = own.pos, own.vel, own.t
    N, K, D = layout.n_agents, layout.slots, own_p.shape[2]
    pos_at, vel_at, age_at, mask_at = layout.pos_at, layout.vel_at, layout.age_at, layout.mask_at
    pos_scale, vel_scale, age_scale = layout.pos_scale, layout.vel_scale, layout.age_scale
    dist, near = dists[0], dists[1]
    order, shown, tie = orders[0], orders[1], orders[2]
    capacity = msg_from.shape[2]
    oldest = t[b] - layout.timeout  # messages this old or older are not shown
    for i in range(i0, i1):
        n = 0
        for e in range(msg_count[b, i]):  # the messages to show, and their distances
            if msg_from[b, i, e] >= N or msg_time[b, i, e] <= oldest:
                continue
            d2 = 0.0
            for k in range(D):
                diff = msg_pos[b, i, e, k] - own_p[b, i, k]
                d2 += diff * diff
            d = math.sqrt(d2)
            dist[n] = d if d <= math.inf else math.inf  # not a number: last
            shown[n] = e
            tie[n] = msg_from[b, i, e] * capacity + n  # the sender, then table order: all differ
            n += 1
        # nearest first (equally near: the lower tie), as indices f into the shown ones: the
        # order is total, so ranks 0 .. n - 1 each come once and slots 0 .. min(n, K) - 1
        # each get one
        if n <= 2 * K:  # few: each one's rank, counted with no branches to mispredict
            for f in range(n):
                d, j = dist[f], tie[f]
                rank = 0
                for r in range(n):
                    rank += (dist[r] < d) | ((dist[r] == d) & (tie[r] < j))
                if rank < K:
                    order[rank] = f
        else:  # many: insertion into the sorted first K
            for f in range(n):
                d, j = dist[f], tie[f]
                p = min(f, K)
                while p > 0 and (near[p - 1] > d or (near[p - 1] == d and tie[order[p - 1]] > j)):
                    if p < K:
                        near[p] = near[p - 1]
                        order[p] = order[p - 1]
                    p -= 1
                if p < K:
                    near[p] = d
                    order[p] = f
        for s in range(min(n, K)):
            e = shown[order[s]]
            if D == 2:  # the loop below in scalars (the same values: the slots a twentieth faster)
                out[b, i, pos_at + 2 * s] = (msg_pos[b, i, e, 0] - own_p[b, i, 0]) / pos_scale
                out[b, i, pos_at + 2 * s + 1] = (msg_pos[b, i, e, 1] - own_p[b, i, 1]) / pos_scale
                out[b, i, vel_at + 2 * s] = (msg_vel[b, i, e, 0] - own_v[b, i, 0]) / vel_scale
                out[b, i, vel_at + 2 * s + 1] = (msg_vel[b, i, e, 1] - own_v[b, i, 1]) / vel_scale
            else:
                for k in range(D):
                    at = s * D + k
                    out[b, i, pos_at + at] = (msg_pos[b, i, e, k] - own_p[b, i, k]) / pos_scale
                    out[b, i, vel_at + at] = (msg_vel[b, i, e, k] - own_v[b, i, k]) / vel_scale
            out[b, i, age_at + s] = (t[b] - msg_time[b, i, e]) / age_scale
            out[b, i, mask_at + s] = 1.0
        for s in range(min(n, K), K):
            for k in range(D):
                out[b, i, pos_at + s * D + k] = 0.0
                out[b, i, vel_at + s * D + k] = 0.0
            out[b, i, age_at + s] = 0.0
            out[b, i, mask_at + s] = 0.0


@jit
def _slot_items(q0, q1, split, out, messages, own, layout):
    """:func:`neighbor_slots` of work items ``q0 .. q1 - 1``: item ``q`` is part
    ``q % split`` of flock ``q // split``'s agents."""
    messages, own, layout = Messages(*messages), _Own(*own), Slots(*layout)
    capacity = messages.senders.shape[2]
    dists, orders = np.empty((2, capacity)), np.empty((3, capacity), np.int64)
    for q in range(q0, q1):
        i0, i1 = part_rows(q % split, split, layout.n_agents)
        _slot_rows(q // split, i0, i1, out, messages, own, layout, dists, orders)


def neighbor_slots(out, messages, own_p, own_v, t, slots, split):
    """The neighbour fields of every agent's observation (the module docstring), written
    into ``out`` (B, N, obs) where ``slots`` (:class:`~flockenv.sim.kernels.records.Slots`)
    has them, from the tables of ``messages``, the agents' own fixes ``own_p`` and
    ``own_v`` and the flocks' times ``t``.  With ``split`` > 1 the agents of each flock
    are shared out in that many parts (all parts of all flocks as work items: a part
    needs nothing of its flock's others).
    """
    own = _Own(pos=own_p, vel=own_v, t=t)
    n_parts = out.shape[0] * split
    n_items = items(n_parts)
    for item in numba.prange(n_items):
        q0, q1 = part_rows(item, n_items, n_parts)
        _slot_items(q0, q1, split, out, messages, own, slots)


@jit
def leader_messages(messages, leader, n_agents):
    """(B, N, D) position and velocity, and (B, N) time, of each agent's latest message
    from copter ``leader`` (time -inf: none)."""
    messages = Messages(*messages)
    B, D = messages.senders.shape[0], messages.pos.shape[3]
    pos, vel = np.zeros((B, n_agents, D)), np.zeros((B, n_agents, D))
    time = np.full((B, n_agents), -np.inf)
    for b in range(B):
        for i in range(n_agents):
            for e in range(messages.count[b, i]):
                if messages.senders[b, i, e] == leader:
                    pos[b, i], vel[b, i] = messages.pos[b, i, e], messages.vel[b, i, e]
                    time[b, i] = messages.time[b, i, e]
                    break
    return pos, vel, time
