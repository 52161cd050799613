"""The records the compiled loops take: named groups of arrays and of parameters.

A loop takes a handful of records, each read by field name (``ring.pos``), instead of a
long positional list in which a swapped pair is a wrong result rather than an error.
The simulator builds the constant ones once (its parameters, the state's arrays, the
scratch of a decision's broadcasts) and a step passes them on.

Records cross numba's dispatcher as plain tuples: the dispatcher types a namedtuple
argument afresh at every call from its class and field names (with numba 0.68, ten arrays
in a namedtuple cost a call 1.6 µs more than the ten arrays one by one; in a plain tuple,
0.3 µs more).  ``Record.pack(field=..., ...)`` builds that tuple by field name (in a
sixth of the time a namedtuple takes to build by keyword: records built at every step
use it; :func:`flockenv.jit.record` gives a record its ``pack``, and the layers above the
simulator make their records the same way), :func:`packed` turns a record into it, and
each compiled function names its records again (``ring = Ring(*ring)``, free in compiled
code), so the field order is written once, here.  A loop also takes the records themselves
(compiled once more for them).  How records may be used inside a loop across cores:
:mod:`~flockenv.sim.kernels.parts`.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from flockenv.jit import record

__all__ = ["packed", "Clock", "Physics", "GPS", "Radio", "Flight", "Commands", "Held", "Ring",
           "RingLists", "Sent", "Messages", "Pairs", "PairResults", "Slots"]


def packed(record: tuple) -> tuple:
    """``record`` as the plain tuple a compiled loop is called with."""
    return tuple(record)


# ------------------------------------------------------------------ parameters
class Clock(NamedTuple):
    """The simulator's clock: a flock's time is ``tick * dt``."""

    dt: float         # physics step (s)
    ticks: int        # physics steps a decision
    gps_ticks: int    # physics steps between GPS fixes
    comm_ticks: int   # physics steps between broadcasts
    tolerance: float  # a decision's merge takes in arrivals up to its time plus this, so an
    #                   arrival due exactly then (t_fix + comm_delay == t) never rounds late


class Physics(NamedTuple):
    """The velocity controller, its reaction time and its noise."""

    inv_tau: float  # 1 / tau_ctrl
    a_max: float    # acceleration cap (norm)
    noise: float    # sqrt(2 noise_sigma dt): a physics step's velocity kick per unit normal
    switch: int     # the physics step of a decision from which Commands.now is in force


class GPS(NamedTuple):
    """The GPS error processes (Ornstein-Uhlenbeck, exact discretisation per fix)."""

    pos_decay: float  # exp(-period / gps_tau), the period between fixes
    pos_kick: float   # gps_sigma sqrt(1 - pos_decay**2): the innovation per unit normal
    vel_decay: float  # the same for the velocity error
    vel_kick: float


class Radio(NamedTuple):
    """The radio channel."""

    range: float          # comm_range (m)
    delay: float          # comm_delay (s)
    jitter: float         # comm_jitter (s)
    loss: float           # packet_loss
    loss_distance: float  # distance at which the loss probability is `loss` (m)
    loss_exponent: float  # packet_loss_exponent
    grid_from: int        # flock size from which who hears whom is found with a cell list


class Pairs(NamedTuple):
    """What the pair pass counts (:func:`flockenv.sim.kernels.pair_pass`)."""

    n_agents: int        # the first n_agents copters are agents (the metrics are theirs)
    r_collision: float
    phi_radius: float    # alignment neighbourhood
    link_radius: float   # cluster links
    grid_from: int       # flock size from which pairs are found with a cell list


class Slots(NamedTuple):
    """The neighbour slots of an observation (:func:`flockenv.sim.kernels.neighbor_slots`)."""

    n_agents: int          # senders shown: agents only
    slots: int             # K, the slots an agent has
    timeout: float         # messages this old or older are not shown (s)
    pos_scale: float
    vel_scale: float
    age_scale: float
    pos_at: int            # where in the observation the slots' fields start
    vel_at: int
    age_at: int
    mask_at: int


# ------------------------------------------------------------ the state's arrays
class Flight(NamedTuple):
    """What flies: time, true and measured states, and the random stream."""

    tick: np.ndarray         # (B,) int64 physics steps since reset
    pos: np.ndarray          # (B, M, D) true positions
    vel: np.ndarray          # (B, M, D) true velocities
    gps_err_pos: np.ndarray  # (B, M, D) current GPS errors
    gps_err_vel: np.ndarray  # (B, M, D)
    fix_pos: np.ndarray      # (B, M, D) latest GPS fix, held
    fix_vel: np.ndarray      # (B, M, D)
    fix_time: np.ndarray     # (B,) time of the latest fix
    rng_key: np.ndarray      # (B,) uint64 each flock's stream
    rng_counter: np.ndarray  # (B,) uint64 words of it used


class Commands(NamedTuple):
    """The desired velocities in force through a decision (the copter's reaction time)."""

    before: np.ndarray  # (B, M, D) in force up to physics step Physics.switch
    now: np.ndarray     # (B, M, D) in force from it on


class Held(NamedTuple):
    """The faults in force through a decision (as at its start)."""

    flying: np.ndarray  # (B, M) bool: not lost
    frozen: np.ndarray  # (B, M) bool: the GPS fix is held (gps_freeze)
    jump: np.ndarray    # (B, M, D) GPS offset (gps_jump)


class Ring(NamedTuple):
    """The ring of broadcasts: what each carries."""

    pos: np.ndarray   # (ring_slots, B, M, D) the senders' fixes
    vel: np.ndarray   # (ring_slots, B, M, D)
    time: np.ndarray  # (ring_slots, B) the fixes' time; -inf: an empty slot
    src: np.ndarray   # (ring_slots, B) int64: the slot whose pos and vel hold the fix (its
    #                   first broadcast: a fix broadcast again is not copied)
    head: np.ndarray  # (B,) int64: the next slot to write


class RingLists(NamedTuple):
    """Who heard each broadcast of the ring, by the merge that takes each in (flocks
    whose radio is kept in lists; empty for those kept per pair)."""

    senders: np.ndarray  # (ring_slots, B, M, capacity) int32: the senders each receiver heard
    count: np.ndarray    # (ring_slots, B, M) int32: how many
    done: np.ndarray     # (ring_slots, B, M) int32: how many of them are merged
    upto: np.ndarray     # (ring_slots, B, M, merge_spread) int32: how many merge k0 + g takes in
    k0: np.ndarray       # (ring_slots, B) int64: the decision of the merge g = 0
    first: np.ndarray    # (ring_slots, B) int64: the first merge that takes any in
    last: np.ndarray     # (ring_slots, B) int64: the last; -1 once done


class Sent(NamedTuple):
    """The broadcasts of one decision, noted for the radio to work out who heard them."""

    count: np.ndarray       # (B,) int64: broadcasts this decision
    stream: np.ndarray      # (B,) uint64: the flock's stream (Flight.rng_key) the radio draws from
    positions: np.ndarray   # (max_broadcasts, B, M, D) the true positions at sending
    time: np.ndarray        # (max_broadcasts, B) the time of sending
    first_word: np.ndarray  # (max_broadcasts, B) uint64: its block of the flock's stream
    slot: np.ndarray        # (max_broadcasts, B) int64: its ring slot


class Messages(NamedTuple):
    """Each receiver's table: the latest message of each sender it keeps."""

    senders: np.ndarray  # (B, M, capacity) int32
    count: np.ndarray    # (B, M) int32: entries in use
    pos: np.ndarray      # (B, M, capacity, D)
    vel: np.ndarray      # (B, M, capacity, D)
    time: np.ndarray     # (B, M, capacity) fix times (-inf: none yet)


class PairResults(NamedTuple):
    """What the pair pass writes (:func:`flockenv.sim.kernels.pair_pass`)."""

    touched: np.ndarray    # (B, M) int64: partners each copter touched during the step
    events: np.ndarray     # (B,) int64: collision events
    fraction: np.ndarray   # (B,) summed share of the step pairs spent in collision
    colliding: np.ndarray  # (B, M) int64: partners closer than r_collision at the end
    phi_agent: np.ndarray  # (B, N) each agent's mean alignment with its neighbours
    flock: np.ndarray      # (B, len(PAIR_METRICS)) the flock metrics


for _cls in (Clock, Physics, GPS, Radio, Pairs, Slots, Flight, Commands, Held, Ring, RingLists,
             Sent, Messages, PairResults):
    record(_cls)
