"""The simulator state: plain arrays with a leading batch dimension."""

from __future__ import annotations

import copy
from dataclasses import dataclass

import numpy as np

from flockenv.sim.kernels.records import Flight, Messages, Ring, RingLists

__all__ = ["SimState", "RECORDS", "HELD"]


#: The state's records (the fields holding them, and their classes), and the names under
#: which the state shows their arrays: ``st.pos`` is ``Flight.pos``, ``st.ring_from``
#: ``RingLists.senders``, ...
RECORDS = {"flight": Flight, "ring": Ring, "lists": RingLists, "messages": Messages}
_PREFIX = {"flight": "", "ring": "ring_", "lists": "ring_", "messages": "msg_"}
_RENAMED = {("lists", "senders"): "ring_from", ("messages", "senders"): "msg_from"}
#: flat name -> (record field, index in the record)
HELD = {_RENAMED.get((record, field), _PREFIX[record] + field): (record, i)
        for record, cls in RECORDS.items() for i, field in enumerate(cls._fields)}


@dataclass
class SimState:
    """Everything that evolves, for a batch of ``B`` independent flocks of ``M`` copters.

    ``M = n_agents + n_leaders``: a leader copter, when the target is one, is the last
    index.  The arrays the compiled loops take are grouped in records, each held packed
    (:func:`~flockenv.sim.kernels.records.packed`, field order and shapes in
    :mod:`flockenv.sim.kernels.records`) and shown by name here (:data:`HELD`: ``st.pos``
    is ``Flight.pos``, ``st.ring_pos`` ``Ring.pos``, ``st.ring_from``
    ``RingLists.senders``, ``st.msg_from`` ``Messages.senders``, ...); they are written in
    place, never replaced (replacing one raises an AttributeError).  ``capacity`` is
    the radio's (``min(comm_capacity, M - 1)``): message tables are indexed ``[batch,
    receiver, entry]`` with the sender of each entry in ``msg_from``.  Times are in seconds
    since each flock's own reset (``tick * dt_physics``).
    """

    flight: tuple             # Flight: tick, true and measured states, the random stream
    ring: tuple               # Ring: the broadcasts' contents
    lists: tuple              # RingLists: who heard each broadcast (flocks kept in lists)
    messages: tuple           # Messages: each receiver's table
    pair_due: np.ndarray      # (B, due_slots, M, capacity) int8 (wider for a long ring), flocks
    #                           kept per pair (the lists are then empty): at
    #                           [b, k % due_slots, i, c], the ring slot of the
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
    commands: np.ndarray      # (P, B, M, D) the last P desired velocities commanded, not all in
    #                           force yet (the copter's reaction time), in a circle from
    #                           command_head (the oldest)
    command_head: np.ndarray  # (1,) int64

    def __post_init__(self):
        for name, (record, index) in HELD.items():  # (plain attributes: read at every step)
            object.__setattr__(self, name, getattr(self, record)[index])

    def __setattr__(self, name, value):
        if (name in HELD or name in RECORDS) and name in self.__dict__:
            raise AttributeError(f"SimState.{name} is held in a record the compiled loops take: "
                                 "write into it in place")
        object.__setattr__(self, name, value)

    @property
    def batch_size(self) -> int:
        return self.pos.shape[0]

    @property
    def faultless(self) -> bool:
        """No flock of the batch has a fault stored: every copter flies and talks, and none
        can be lost (the fault arrays are grown only when a flock gets faults)."""
        return self.fault_start.shape[1] == 0

    def copy(self) -> "SimState":
        """An independent deep copy, to branch a rollout (the copy draws the same numbers)."""
        return copy.deepcopy(self)
