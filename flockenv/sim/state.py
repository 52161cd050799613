"""The simulator state: plain arrays with a leading batch dimension."""

from __future__ import annotations

import copy
from dataclasses import dataclass

import numpy as np


@dataclass
class SimState:
    """Everything that evolves, for a batch of ``B`` independent flocks of ``M`` copters.

    ``M = n_agents + n_leaders``: a leader copter, when the target is one, is the last
    index.  ``C`` is the radio capacity (``min(comm_capacity, M - 1)``): message tables
    are indexed ``[batch, receiver, entry]`` with the sender of each entry in
    ``msg_from``.  Times are in seconds since each flock's own reset (``tick * dt_physics``).
    """

    tick: np.ndarray          # (B,) int64: physics steps since reset
    pos: np.ndarray           # (B, M, D) true positions
    vel: np.ndarray           # (B, M, D) true velocities
    gps_err_pos: np.ndarray   # (B, M, D) current GPS position error
    gps_err_vel: np.ndarray   # (B, M, D) current GPS velocity error
    fix_pos: np.ndarray       # (B, M, D) latest GPS fix (measured position), held
    fix_vel: np.ndarray       # (B, M, D) latest GPS fix (measured velocity), held
    fix_time: np.ndarray      # (B,) time of the latest fix
    ring_from: np.ndarray     # (L, B, M, C) int32: senders each receiver hears in each broadcast,
    #                           grouped by the merge that takes each in
    ring_count: np.ndarray    # (L, B, M) int32: how many
    ring_done: np.ndarray     # (L, B, M) int32: how many of them are merged into the tables
    ring_upto: np.ndarray     # (L, B, M, G) int32: how many of them merge ring_k0 + g has taken in
    ring_pos: np.ndarray      # (L, B, M, D) content of each broadcast: the senders' fixes
    ring_vel: np.ndarray      # (L, B, M, D)
    ring_time: np.ndarray     # (L, B) fix time carried by each broadcast; -inf = empty slot
    ring_src: np.ndarray      # (L, B) int64: the slot whose ring_pos / ring_vel hold that fix (the
    #                           first broadcast of it: a fix broadcast again is not copied)
    ring_k0: np.ndarray       # (L, B) int64: the decision whose merge is each broadcast's g = 0
    ring_first: np.ndarray    # (L, B) int64: first decision whose merge takes any of it in
    ring_last: np.ndarray     # (L, B) int64: last such decision; -1 once done
    ring_head: np.ndarray     # (B,) int64: next slot to write
    msg_from: np.ndarray      # (B, M, C) int32: senders whose latest message each receiver holds
    msg_count: np.ndarray     # (B, M) int32: how many
    msg_pos: np.ndarray       # (B, M, C, D) those messages
    msg_vel: np.ndarray       # (B, M, C, D)
    msg_time: np.ndarray      # (B, M, C) their fix times
    outage_until: np.ndarray  # (B, M) radio silent while time < outage_until
    colliding: np.ndarray     # (B, M) int: copters each is closer than r_collision to, at the last check
    alive: np.ndarray         # (B, M) bool: not lost (faults)
    fault_agent: np.ndarray   # (B, F) int: copter of each fault (padded faults never start)
    fault_kind: np.ndarray    # (B, F) int: index into config.FAULT_KINDS
    fault_start: np.ndarray   # (B, F) s
    fault_end: np.ndarray     # (B, F) s
    fault_jump: np.ndarray    # (B, F, D) m: offset of a gps_jump
    rng_key: np.ndarray       # (B,) uint64: each flock's random stream (drawn from its seed)
    rng_counter: np.ndarray   # (B,) uint64: words of that stream used so far
    commands: np.ndarray      # (P, B, M, D) the last P desired velocities commanded, not all in
    #                           force yet (the base unit's reaction time), in a circle from
    #                           command_head (the oldest)
    command_head: np.ndarray  # (1,) int64
    pair_due: np.ndarray      # (B, Q, M, C) int32, flocks kept per pair (the ring_* lists are then
    #                           empty): at [b, k % Q, i, c], the ring slot of the newest broadcast
    #                           the merge of decision k takes in from sender c of receiver i (-1: none)

    @property
    def batch_size(self) -> int:
        return self.pos.shape[0]

    def copy(self) -> "SimState":
        """An independent deep copy, to branch a rollout (the copy draws the same numbers)."""
        return copy.deepcopy(self)
