"""The batched flock simulator: one core that every interface steps.

State arrays are shaped ``(batch, copters, dim)``; nothing loops over copters or
pairs in Python.  One decision step advances every flock of the batch by
``dt_decision`` in ``ticks_per_decision`` physics steps of ``dt_physics``:

1. **Velocity controller** (paper §II.D): ``a = (v_desired - v_measured) / tau_ctrl``,
   capped at ``a_max`` in norm; ``v += a dt + sqrt(2 noise_sigma dt) xi``; ``x += v dt``.
   ``v_measured`` is the true velocity plus the current GPS velocity error, so the
   controller regulates what it measures.  A desired velocity (at most ``v_max`` in
   norm) comes into force ``ctrl_latency`` after it is commanded, rounded to physics
   steps (the copter's reaction time), and is held until the next one does.
2. **GPS**: every ``1/gps_rate`` s the error processes (Ornstein-Uhlenbeck, exact
   discretisation, stationary std ``gps_sigma`` / ``gps_vel_sigma``, correlation
   times ``gps_tau`` / ``gps_vel_tau``) advance and a new fix ``true + error`` is
   taken and held until the next one.  Errors start from their stationary law.
3. **Radio**: every ``1/comm_rate`` s each copter broadcasts its latest fix.  Receiver
   ``i`` gets it at ``t_fix + comm_delay + U(-comm_jitter, comm_jitter)`` (never before
   it was sent) if the sender was within ``comm_range`` when sending, the packet is
   not lost (probability ``packet_loss * (d / packet_loss_distance) ** exponent``) and
   the sender is not in an outage.  Broadcasts wait in a ring buffer; at each decision
   every receiver keeps, per sender, the newest fix that has arrived and its time.
4. **Collisions**: a pair's relative position is taken to move linearly over the
   decision; it is *in collision* for the part of the interval it spends closer
   than ``r_collision``, and a collision *event* is counted when a pair that was not
   in collision at the start comes within ``r_collision``.  Nothing is resolved.

Every random number of flock ``b`` comes from its own seed: its start is drawn from
``numpy.random.default_rng(seed)``, which also draws the key of the flock's own stream
(``state.rng_key[b]``, :mod:`flockenv.sim.kernels.streams`) for everything after, in
one block per decision.  So a flock's trajectory depends on its seed alone, never on
the batch it runs in.

Steps 1-4 run in the compiled loops of :mod:`flockenv.sim.kernels`, one module per
concern: the flight of a decision (``dynamics``), who heard each broadcast and the
merge of arrived messages (``radio_pairs`` for small flocks, ``radio_lists`` for large
ones), and one pass over the pairs that also yields the flock metrics of the end state
(``pairs``).  They take named records (:mod:`flockenv.sim.kernels.records`) built here
once.  Large batches run them across cores, flock by flock; flocks of
``kernels.SPLIT_MIN`` copters or more share their copters out among the cores (the same
flight; the pair sums of rewards and metrics add up in another order, the same on every
machine).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from flockenv.config import FlockConfig
from flockenv.sim import kernels
from flockenv.sim import memory
from flockenv.sim.faults import draw_faults, fault_masks, no_faults, store_faults
from flockenv.sim.kernels import (GPS, Clock, Commands, Flight, Held, Messages, PairResults,
                                  Pairs, Physics, Radio, Ring, RingLists, Sent, packed)
from flockenv.sim.state import SimState

__all__ = ["Simulator", "StepData", "PAIR_METRICS"]

#: The columns of ``StepData.flock`` (definitions in :mod:`flockenv.metrics`).
PAIR_METRICS = kernels.PAIR_METRICS


@dataclass
class StepData:
    """What one decision step produced besides the new state (pair results of the
    compiled pair pass, :func:`flockenv.sim.kernels.pair_pass`)."""

    touched: np.ndarray     # (B, M) int: copters each copter was in collision with during the step
    events: np.ndarray      # (B,) int: collision events (a pair coming within r_collision)
    pair_time: np.ndarray   # (B,) summed share of the step that pairs spent in collision
    phi_agent: np.ndarray   # (B, N) each agent's mean alignment with neighbours within phi_radius
    flock: np.ndarray       # (B, len(PAIR_METRICS)) flock metrics of the true end state
    flying: np.ndarray      # (B, M) bool: copters that flew this step (not lost before it)
    newly_lost: np.ndarray  # (B, M) bool: copters lost during this step


def _start_array(name: str, a, shape: tuple) -> np.ndarray:
    a = np.asarray(a, dtype=np.float64)
    if a.shape != shape:
        raise ValueError(f"{name} must have shape {shape} (got {a.shape})")
    if not np.all(np.isfinite(a)):
        raise ValueError(f"{name} must be finite")
    return a


class Simulator:
    """Batched dynamics, sensing and radio for ``batch_size`` flocks of one config."""

    def __init__(self, config: FlockConfig, batch_size: int = 1):
        if not isinstance(config, FlockConfig):
            raise TypeError(f"config must be a FlockConfig (got {type(config).__name__})")
        if int(batch_size) != batch_size or batch_size < 1:
            raise ValueError(f"batch_size must be an integer >= 1 (got {batch_size!r})")
        cfg = self.cfg = config
        self.B = int(batch_size)
        self.N = cfg.n_agents
        self.M = cfg.n_agents + cfg.n_leaders
        self.D = cfg.physics.dim
        self.dt_physics = cfg.physics.dt_physics
        self.ticks_per_decision = cfg.ticks_per_decision
        # the base unit's reaction time: a command of decision k is in force from physics
        # step `late_switch` of decision k + late_decisions on (the one before it until then)
        lag_ticks = int(round(cfg.physics.ctrl_latency / cfg.physics.dt_physics))
        self.late_decisions, self.late_switch = divmod(lag_ticks, self.ticks_per_decision)
        self.gps_ticks = cfg.gps_ticks
        self.comm_ticks = cfg.comm_ticks
        self.arena = cfg.make_arena()
        self.path = cfg.make_path()
        radio, dt = cfg.radio, self.dt_physics
        B, M, D = self.B, self.M, self.D
        # A broadcast must be merged before its ring slot is written again, and so must the
        # first copy a fix broadcast again points to (kernels.dynamics._send), up to a GPS
        # period older.
        again = (-(-self.gps_ticks // self.comm_ticks) - 1) * self.comm_ticks * dt
        latency = radio.comm_delay + radio.comm_jitter + cfg.physics.dt_decision + again
        self.ring_slots = int(math.floor(latency / (self.comm_ticks * dt))) + 2
        self.capacity = min(radio.comm_capacity, max(M - 1, 1))  # messages per receiver
        # the merges one broadcast's arrivals spread over, at most
        self.merge_spread = kernels.n_merges(radio.comm_delay, radio.comm_jitter, dt,
                                             self.ticks_per_decision)
        # small flocks whose tables hold every sender keep their radio per pair
        self.pairwise = self.capacity == M - 1 and M <= kernels.PAIRS_MAX
        # per pair, a power of 2 above the merges one broadcast's arrivals spread over
        latest = radio.comm_delay + radio.comm_jitter  # an arrival after its fix, at most
        spread = int(math.ceil(latest / cfg.physics.dt_decision)) + 2
        self.due_slots = 1 << spread.bit_length()
        # its entries are ring slots (-1: none), in the smallest signed type that holds them
        # (int8 unless the ring is long: a quarter of the memory of int32, and the radio's
        # merges read fewer cache lines)
        self.due_dtype = np.min_scalar_type(-self.ring_slots)
        self.max_broadcasts = -(-self.ticks_per_decision // self.comm_ticks)  # in a decision
        self._grid_from = kernels.GRID_MIN
        self.build = kernels.Build(kernels.for_batch(B, M))  # the engine's components share it
        self._outage_p = 1.0 - math.exp(-radio.outage_rate * cfg.physics.dt_decision)
        memory.check(self)  # before anything large is allocated

        # the loops' parameters
        gps, period = cfg.gps, self.gps_ticks * dt
        pos_decay, vel_decay = math.exp(-period / gps.gps_tau), math.exp(-period / gps.gps_vel_tau)
        self._clock = Clock.pack(dt=dt, ticks=self.ticks_per_decision, gps_ticks=self.gps_ticks,
                                 comm_ticks=self.comm_ticks, tolerance=1e-6 * dt)
        self._physics = Physics.pack(inv_tau=1.0 / cfg.physics.tau_ctrl,
                                     a_max=float(cfg.physics.a_max),
                                     noise=math.sqrt(2.0 * cfg.physics.noise_sigma * dt),
                                     switch=self.late_switch)
        self._gps = GPS.pack(pos_decay=pos_decay,
                             pos_kick=gps.gps_sigma * math.sqrt(1 - pos_decay ** 2),
                             vel_decay=vel_decay,
                             vel_kick=gps.gps_vel_sigma * math.sqrt(1 - vel_decay ** 2))
        loss_distance = radio.packet_loss_distance or radio.comm_range
        self._radio = Radio.pack(range=float(radio.comm_range), delay=float(radio.comm_delay),
                                 jitter=float(radio.comm_jitter), loss=float(radio.packet_loss),
                                 loss_distance=float(loss_distance),
                                 loss_exponent=float(radio.packet_loss_exponent),
                                 grid_from=self._grid_from)
        self._pairs = Pairs.pack(n_agents=self.N, r_collision=float(cfg.r_collision),
                                 phi_radius=float(cfg.phi_radius),
                                 link_radius=float(radio.comm_range), grid_from=self._grid_from)
        # what each decision's broadcasts leave for the radio
        sends = self.max_broadcasts
        sent = Sent(count=np.zeros(B, np.int64), stream=np.zeros(B, np.uint64),
                    positions=np.zeros((sends, B, M, D)), time=np.zeros((sends, B)),
                    first_word=np.zeros((sends, B), np.uint64),
                    slot=np.zeros((sends, B), np.int64))
        self._sent, self._sent_count = packed(sent), sent.count

        self._no_faults = no_faults(B, M)
        self._all_flocks = np.arange(B)
        # what a step without faults uses (read-only): all fly, none silent, who counts
        self._steady = {"flying": ~self._no_faults["lost"], "silent": self._no_faults["lost"],
                        "counted": self._counted(np.ones((B, M), bool))}
        for a in self._steady.values():
            a.flags.writeable = False
        self._no_jump = np.zeros((B, M, D))
        self._steady_held = Held.pack(flying=self._steady["flying"],
                                      frozen=self._no_faults["gps_freeze"], jump=self._no_jump)
        self._no_normal = np.empty((B, 0))
        self._outage_u = np.empty((B, 2 * M))  # per decision: starts and lengths

    @property
    def grid_from(self) -> int:
        """Flock size from which neighbour searches use a cell list (``kernels.GRID_MIN``
        when the simulator was built)."""
        return self._grid_from

    @property
    def dispatch(self) -> kernels.Dispatch:
        """How this batch runs (:func:`kernels.for_batch`): ``loops``, the build of each
        loop; ``split``, the parts each flock's copters are shared out in (1: none);
        ``par``, 1 for the builds across cores; held by :attr:`build`, which the engine's
        observer and rewarder share."""
        return self.build.dispatch

    @dispatch.setter
    def dispatch(self, dispatch: kernels.Dispatch) -> None:
        self.build.dispatch = dispatch

    @property
    def loops(self) -> kernels.Loops:
        return self.build.dispatch.loops

    @property
    def split(self) -> int:
        return self.build.dispatch.split

    @property
    def par(self) -> int:
        return self.build.dispatch.par

    # ------------------------------------------------------------------ reset
    def init_state(self, seeds, pos=None, vel=None) -> SimState:
        """A fresh state of the whole batch; ``seeds`` holds one seed per flock.

        ``pos`` and ``vel`` (B, N, D), if given, replace the random start of the agents.
        """
        B, M, D, slots, capacity = self.B, self.M, self.D, self.ring_slots, self.capacity
        zeros = lambda *shape: np.zeros(shape)  # noqa: E731
        # a fix's position and velocity side by side in memory (read and written together)
        ring_fix, msg_fix = zeros(slots, B, M, 2 * D), zeros(B, M, capacity, 2 * D)
        # the radio's bookkeeping: lists per broadcast, or what is due per pair (the other empty)
        list_rows, pair_rows = (0, M) if self.pairwise else (M, 0)
        flight = Flight(tick=np.zeros(B, dtype=np.int64), pos=zeros(B, M, D), vel=zeros(B, M, D),
                        gps_err_pos=zeros(B, M, D), gps_err_vel=zeros(B, M, D),
                        fix_pos=zeros(B, M, D), fix_vel=zeros(B, M, D), fix_time=zeros(B),
                        rng_key=np.zeros(B, np.uint64), rng_counter=np.zeros(B, np.uint64))
        ring = Ring(pos=ring_fix[..., :D], vel=ring_fix[..., D:], time=np.full((slots, B), -np.inf),
                    src=np.zeros((slots, B), np.int64),  # (set by reset_flocks)
                    head=np.zeros(B, dtype=np.int64))
        lists = RingLists(senders=np.zeros((slots, B, list_rows, capacity), np.int32),
                          count=np.zeros((slots, B, list_rows), np.int32),
                          done=np.zeros((slots, B, list_rows), np.int32),
                          upto=np.zeros((slots, B, list_rows, self.merge_spread), np.int32),
                          k0=np.zeros((slots, B), np.int64), first=np.zeros((slots, B), np.int64),
                          last=np.full((slots, B), -1, np.int64))
        messages = Messages(senders=np.zeros((B, M, capacity), np.int32),
                            count=np.zeros((B, M), np.int32), pos=msg_fix[..., :D],
                            vel=msg_fix[..., D:], time=np.full((B, M, capacity), -np.inf))
        st = SimState(
            flight=packed(flight), ring=packed(ring), lists=packed(lists),
            messages=packed(messages),
            pair_due=np.full((B, self.due_slots, pair_rows, capacity), -1, self.due_dtype),
            outage_until=np.full((B, M), -np.inf), colliding=np.zeros((B, M), np.int64),
            alive=np.ones((B, M), bool), fault_agent=np.zeros((B, 0), np.int64),
            fault_kind=np.zeros((B, 0), np.int64), fault_start=np.zeros((B, 0)),
            fault_end=np.zeros((B, 0)), fault_jump=np.zeros((B, 0, D)),
            commands=zeros(self.late_decisions + 1, B, M, D), command_head=np.zeros(1, np.int64))
        if self.pairwise:  # column c of receiver i: sender c + (c >= i)
            column = np.arange(capacity)
            st.msg_from[:] = column + (column >= np.arange(M)[:, None])
        self.reset_flocks(st, np.arange(B), seeds, pos, vel)
        return st

    def reset_flocks(self, st: SimState, idx, seeds, pos=None, vel=None) -> None:
        """Reset the flocks ``idx`` of ``st`` in place, each from its own seed.

        ``pos`` and ``vel`` (len(idx), N, D), if given, replace the random start positions
        and velocities of the agents (a leader copter keeps its random start).
        """
        idx = np.atleast_1d(np.asarray(idx, dtype=np.int64))
        seeds = list(seeds)
        if len(seeds) != len(idx):
            raise ValueError(f"seeds must hold one seed per reset flock ({len(idx)}), got {len(seeds)}")
        shape = (len(idx), self.N, self.D)
        pos, vel = (None if a is None else _start_array(name, a, shape)
                    for name, a in (("positions", pos), ("velocities", vel)))
        cfg, M, D = self.cfg, self.M, self.D
        start = self._start_center()
        rngs = []
        for b, seed in zip(idx, seeds):
            rng = seed if isinstance(seed, np.random.Generator) else np.random.default_rng(seed)
            rngs.append(rng)
            cells = int(math.ceil(M ** (1.0 / D) - 1e-9))
            pick = rng.permutation(cells ** D)[:M]
            grid = np.stack(np.unravel_index(pick, (cells,) * D), axis=-1).astype(float)
            spacing = cfg.init.init_spacing
            jitter = rng.uniform(-1.0, 1.0, (M, D)) * cfg.init.init_jitter * spacing
            st.pos[b] = start + (grid - (cells - 1) / 2.0) * spacing + jitter
            direction = rng.standard_normal((M, D))
            direction /= np.maximum(np.linalg.norm(direction, axis=-1, keepdims=True), 1e-12)
            st.vel[b] = direction * cfg.init.init_speed
        if pos is not None:
            st.pos[idx, :self.N] = pos
        if vel is not None:
            st.vel[idx, :self.N] = vel
        st.commands[:, idx] = st.vel[idx]  # as if the start velocity had been commanded
        for b, rng in zip(idx, rngs):  # GPS errors start stationary
            st.gps_err_pos[b] = rng.standard_normal((M, D)) * cfg.gps.gps_sigma
            st.gps_err_vel[b] = rng.standard_normal((M, D)) * cfg.gps.gps_vel_sigma
            store_faults(st, b, draw_faults(cfg, rng))
            st.rng_key[b] = rng.integers(0, 2 ** 64, dtype=np.uint64)  # the stream of the flight
        st.rng_counter[idx] = 0
        st.tick[idx] = 0
        st.fix_pos[idx] = st.pos[idx] + st.gps_err_pos[idx]
        st.fix_vel[idx] = st.vel[idx] + st.gps_err_vel[idx]
        st.fix_time[idx] = 0.0
        st.ring_count[:, idx] = 0
        st.ring_upto[:, idx] = 0
        st.ring_time[:, idx] = -np.inf
        st.ring_src[:, idx] = np.arange(self.ring_slots)[:, None]
        st.ring_first[:, idx] = 0
        st.ring_last[:, idx] = -1
        st.ring_done[:, idx] = 0
        st.ring_head[idx] = 0
        st.msg_count[idx] = self.capacity if self.pairwise else 0
        st.pair_due[idx] = -1
        st.msg_time[idx] = -np.inf
        st.msg_pos[idx] = 0.0
        st.msg_vel[idx] = 0.0
        st.outage_until[idx] = -np.inf
        faults = self._fault_masks(st, self.time(st))
        if faults["jump"] is not None:  # a GPS jump in force from the start is in the first fix
            st.fix_pos[idx] += faults["jump"][idx]
        silent = faults["radio_off"] | faults["lost"]
        # every copter broadcasts its first fix at t = 0
        self._sent_count[:] = 0
        kernels.send(idx, 0.0, st.flight, st.ring, self._sent)
        self._listen(st, silent, idx)
        st.alive[idx] = ~faults["lost"][idx]
        still = st.pos[idx]
        ok = self._counted(st.alive)[idx]
        results = self._pair_pass(still, still, st.vel[idx], ok, ok, st.alive[idx, :self.N])
        st.colliding[idx] = results.colliding

    # ----------------------------------------------------------------- faults
    def _fault_masks(self, st: SimState, t: np.ndarray) -> dict:
        """:func:`flockenv.sim.faults.fault_masks` at times ``t`` (B,)."""
        return fault_masks(st, t, self._no_faults)

    def _counted(self, flying: np.ndarray) -> np.ndarray:
        """(B, M) bool: copters whose near passes count as collisions (both of a pair must)."""
        ok = flying.copy()
        if self.M > self.N and not self.cfg.target.leader_collides:
            ok[:, self.N:] = False  # the leader flies above the flock
        return ok

    def _start_center(self) -> np.ndarray:
        cfg = self.cfg
        if cfg.init.init_center is not None:
            return np.asarray(cfg.init.init_center, float)
        if cfg.target.target_kind == "point":
            return np.asarray(cfg.target_position, float)
        if self.path is not None:
            return self.path.position(0.0)
        return np.asarray(cfg.center, float)

    # ------------------------------------------------------------------- step
    def time(self, st: SimState) -> np.ndarray:
        """(B,) simulated seconds since each flock's reset."""
        return st.tick * self.dt_physics

    def leader_command(self, st: SimState) -> np.ndarray:
        """(B, n_leaders, D) desired velocity of the leader copter: pursue the path point."""
        if self.M == self.N:
            return np.zeros((self.B, 0, self.D))
        t = self.time(st)
        goal = self.path.position(t)
        v = self.path.velocity(t) + (goal - st.fix_pos[:, self.N]) / self.cfg.target.leader_tau
        return kernels.clip_norm(v, self.cfg.physics.v_max, self.par)[:, None, :]

    def step(self, st: SimState, v_des: np.ndarray) -> StepData:
        """Advance every flock by one decision under desired velocities ``v_des`` (B, N, D).

        ``st`` is updated in place (its arrays are owned by the state; use
        ``st.copy()`` to branch).  ``v_des`` is the command as given (the engine keeps it
        within ``v_max``: :meth:`flockenv.engine.BatchedFlock.command`); it comes into
        force a reaction time later (:meth:`_in_force`).
        """
        B, M = self.B, self.M
        v_cmd = np.ascontiguousarray(v_des, dtype=np.float64)
        if M > self.N:
            v_cmd = np.concatenate([v_cmd, self.leader_command(st)], axis=1)
        commands = self._in_force(st, v_cmd)
        pos0 = st.pos.copy()
        steady = st.faultless  # all fly, all talk
        if steady:
            flying, silent, held = self._steady["flying"], self._steady["silent"], self._steady_held
        else:
            faults = self._fault_masks(st, self.time(st))  # held through the decision
            flying = ~faults["lost"]
            if not flying.all():  # lost copters have landed: they stay where they are
                st.vel[...] *= flying[..., None]
            silent = faults["radio_off"] | ~flying
            jump = faults["jump"] if faults["jump"] is not None else self._no_jump
            held = Held.pack(flying=flying, frozen=faults["gps_freeze"], jump=jump)
        self.loops.substeps(commands, held, st.flight, st.ring, self._sent, self._clock,
                            self._physics, self._gps)
        self._listen(st, silent, self._all_flocks)
        if self._outage_p > 0:
            self.loops.draw(st.rng_key, st.rng_counter, self._no_normal, self._outage_u)
            self._outages(st, self._outage_u.reshape(B, 2, M))
        if steady:
            alive, counted, newly_lost = st.alive, self._steady["counted"], self._steady["silent"]
            counted_alive = counted
        else:
            alive = ~self._fault_masks(st, self.time(st))["lost"]
            counted, counted_alive = self._counted(flying), self._counted(alive)
            newly_lost = st.alive & ~alive
        results = self._pair_pass(pos0, st.pos, st.vel, counted, counted_alive, alive[:, :self.N],
                                  colliding=st.colliding)
        if alive is not st.alive:
            st.alive = alive
        return StepData(touched=results.touched, events=results.events, pair_time=results.fraction,
                        phi_agent=results.phi_agent, flock=results.flock, flying=flying,
                        newly_lost=newly_lost)

    def _in_force(self, st: SimState, issued: np.ndarray) -> tuple:
        """The :class:`~flockenv.sim.kernels.records.Commands` in force during this decision:
        with a reaction time of ``late_decisions`` decisions and ``late_switch`` physics
        steps, the command issued ``late_decisions`` decisions ago from step ``late_switch``
        on (``now``), the one issued before it until then (``before``)."""
        if self.late_decisions == 0 and self.late_switch == 0:
            return Commands.pack(before=issued, now=issued)
        P = st.commands.shape[0]
        head = int(st.command_head[0])
        before = st.commands[head].copy()                        # issued late_decisions + 1 ago
        now = issued if P == 1 else st.commands[(head + 1) % P].copy()
        st.commands[head] = issued
        st.command_head[0] = (head + 1) % P
        return Commands.pack(before=before, now=now)

    def _pair_pass(self, x0, x, v, counted_fly, counted_alive, agents,
                   colliding: np.ndarray | None = None) -> PairResults:
        """:func:`kernels.pair_pass` of a batch of flocks (any number); ``colliding``, if
        given, is written in place (the state's own)."""
        (B, M), N = x.shape[:2], self.N
        if colliding is None:
            colliding = np.empty((B, M), np.int64)
        results = PairResults.pack(touched=np.empty((B, M), np.int64),
                                   events=np.empty(B, np.int64), fraction=np.empty(B),
                                   colliding=colliding, phi_agent=np.empty((B, N)),
                                   flock=np.empty((B, len(PAIR_METRICS))))
        if self.split > 1:
            self.loops.pair_pass_parts(x0, x, v, counted_fly, counted_alive, agents, self._pairs,
                                       results, self.split)
        else:
            self.loops.pair_pass(x0, x, v, counted_fly, counted_alive, agents, self._pairs,
                                 results)
        return PairResults._make(results)

    # ---------------------------------------------------------------- sensing
    def _listen(self, st: SimState, silent: np.ndarray, flocks: np.ndarray) -> None:
        """Who heard the broadcasts just sent (by ``flocks``), and when; then each receiver
        of ``flocks`` keeps, per sender, the newest fix that has arrived."""
        if self.pairwise:
            self.loops.listen_pairs(flocks, st.tick, self._sent, st.ring, st.messages, st.pair_due,
                                    silent, st.outage_until, self._clock, self._radio)
            return
        if self.split > 1:
            self.loops.hear_parts(self._sent, st.ring_time, st.lists, silent, st.outage_until,
                                  self._clock, self._radio, self.split)
            self.loops.merge_parts(flocks, st.tick, st.lists, st.ring, st.messages, self._clock,
                                   self.split)
            return
        self.loops.hear(self._sent, st.ring_time, st.lists, silent, st.outage_until, self._clock,
                        self._radio)
        self.loops.merge(flocks, st.tick, st.lists, st.ring, st.messages, self._clock)

    def message(self, st: SimState, b: int, receiver: int, sender: int):
        """``(pos, vel, fix_time)`` of the latest message ``receiver`` holds from ``sender``
        in flock ``b``, or None."""
        n = st.msg_count[b, receiver]
        e = np.flatnonzero(st.msg_from[b, receiver, :n] == sender)
        if not e.size or st.msg_time[b, receiver, e[0]] == -np.inf:  # (per pair: never heard)
            return None
        e = e[0]
        return st.msg_pos[b, receiver, e], st.msg_vel[b, receiver, e], float(st.msg_time[b, receiver, e])

    def _outages(self, st: SimState, u: np.ndarray) -> None:
        """Radios fall silent at ``outage_rate`` for exponentially distributed times."""
        if self._outage_p <= 0:
            return
        t = self.time(st)[:, None]
        start = (u[:, 0] < self._outage_p) & (st.outage_until <= t)
        length = -np.log1p(-u[:, 1]) * self.cfg.radio.outage_duration
        st.outage_until = np.where(start, t + length, st.outage_until)
