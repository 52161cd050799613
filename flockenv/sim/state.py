"""The simulator state: plain arrays with a leading batch dimension."""

from __future__ import annotations

import copy
from dataclasses import dataclass

import numpy as np

from flockenv.sim.kernels.records import Flight, Messages, Ring, RingLists

__all__ = ["SimState"]


def _held_in(record: str, cls, field: str) -> property:
    """The array ``field`` of the state's record ``record`` (of class ``cls``), by name."""
    index = cls._fields.index(field)
    return property(lambda self: getattr(self, record)[index],
                    doc=f"``{record}.{field}`` (:class:`~flockenv.sim.kernels.records.{cls.__name__}`)")


@dataclass
class SimState:
    """Everything that evolves, for a batch of ``B`` independent flocks of ``M`` copters.

    ``M = n_agents + n_leaders``: a leader copter, when the target is one, is the last
    index.  The arrays the compiled loops take are grouped in records, each held packed
    (:func:`~flockenv.sim.kernels.records.packed`, field order and shapes in
    :mod:`flockenv.sim.kernels.records`) and read by name here (``st.pos`` is
    ``Flight.pos``, ``st.ring_pos`` ``Ring.pos``, ``st.ring_from`` ``RingLists.senders``,
    ``st.msg_from`` ``Messages.senders``, ...); write into them in place.  ``capacity`` is
    the radio's (``min(comm_capacity, M - 1)``): message tables are indexed ``[batch,
    receiver, entry]`` with the sender of each entry in ``msg_from``.  Times are in seconds
    since each flock's own reset (``tick * dt_physics``).
    """

    flight: tuple             # Flight: tick, true and measured states, the random stream
    ring: tuple               # Ring: the broadcasts' contents
    lists: tuple              # RingLists: who heard each broadcast (flocks kept in lists)
    messages: tuple           # Messages: each receiver's table
    pair_due: np.ndarray      # (B, due_slots, M, capacity) int32, flocks kept per pair (the lists
    #                           are then empty): at [b, k % due_slots, i, c], the ring slot of the
    #                           newest broadcast the merge of decision k takes in from sender
    #                           c + (c >= i) of receiver i (-1: none)
    outage_until: np.ndarray  # (B, M) radio silent while time < outage_until
    colliding: np.ndarray     # (B, M) int: copters each is closer than r_collision to, at the last check
    alive: np.ndarray         # (B, M) bool: not lost (faults)
    fault_agent: np.ndarray   # (B, F) int: copter of each fault (padded faults never start)
    fault_kind: np.ndarray    # (B, F) int: index into config.FAULT_KINDS
    fault_start: np.ndarray   # (B, F) s
    fault_end: np.ndarray     # (B, F) s
    fault_jump: np.ndarray    # (B, F, D) m: offset of a gps_jump

    tick = _held_in("flight", Flight, "tick")
    pos = _held_in("flight", Flight, "pos")
    vel = _held_in("flight", Flight, "vel")
    gps_err_pos = _held_in("flight", Flight, "gps_err_pos")
    gps_err_vel = _held_in("flight", Flight, "gps_err_vel")
    fix_pos = _held_in("flight", Flight, "fix_pos")
    fix_vel = _held_in("flight", Flight, "fix_vel")
    fix_time = _held_in("flight", Flight, "fix_time")
    rng_key = _held_in("flight", Flight, "rng_key")
    rng_counter = _held_in("flight", Flight, "rng_counter")
    ring_pos = _held_in("ring", Ring, "pos")
    ring_vel = _held_in("ring", Ring, "vel")
    ring_time = _held_in("ring", Ring, "time")
    ring_src = _held_in("ring", Ring, "src")
    ring_head = _held_in("ring", Ring, "head")
    ring_from = _held_in("lists", RingLists, "senders")
    ring_count = _held_in("lists", RingLists, "count")
    ring_done = _held_in("lists", RingLists, "done")
    ring_upto = _held_in("lists", RingLists, "upto")
    ring_k0 = _held_in("lists", RingLists, "k0")
    ring_first = _held_in("lists", RingLists, "first")
    ring_last = _held_in("lists", RingLists, "last")
    msg_from = _held_in("messages", Messages, "senders")
    msg_count = _held_in("messages", Messages, "count")
    msg_pos = _held_in("messages", Messages, "pos")
    msg_vel = _held_in("messages", Messages, "vel")
    msg_time = _held_in("messages", Messages, "time")

    @property
    def batch_size(self) -> int:
        return self.pos.shape[0]

    def copy(self) -> "SimState":
        """An independent deep copy, to branch a rollout (the copy draws the same numbers)."""
        return copy.deepcopy(self)
