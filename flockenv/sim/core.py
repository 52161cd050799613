"""The batched flock simulator: one core that every interface steps.

State arrays are shaped ``(batch, copters, dim)``; nothing loops over copters or
pairs in Python.  One decision step advances every flock of the batch by
``dt_decision`` in ``ticks_per_decision`` physics steps of ``dt_physics``:

1. **Velocity controller** (paper §II.D): ``a = (v_desired - v_measured) / tau_ctrl``,
   capped at ``a_max`` in norm; ``v += a h + sqrt(2 noise_sigma h) xi``; ``x += v h``.
   ``v_measured`` is the true velocity plus the current GPS velocity error, so the
   controller regulates what it measures.  The desired velocity is held for the
   whole decision and is at most ``v_max`` in norm.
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
(``state.rng_key[b]``, a counter-based generator in :mod:`flockenv.sim.kernels`) for
everything after, in one block per decision.  So a flock's trajectory depends on its
seed alone, never on the batch it runs in.  Steps 1-4 run in the compiled loops of
:mod:`flockenv.sim.kernels`: the physics, GPS and broadcasts of a decision, who heard
each broadcast, the merge of arrived messages, and one pass over the pairs that also
yields the flock metrics of the end state.  Large batches run them across cores, flock
by flock; flocks of ``kernels.SPLIT_MIN`` copters or more share their copters out among
the cores (the same flight; the pair sums of rewards and metrics add up in another
order, the same on every machine).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from flockenv.config import FAULT_KINDS, FlockConfig
from flockenv.sim import kernels
from flockenv.sim import memory
from flockenv.sim.state import SimState

__all__ = ["Simulator", "StepData", "PAIR_METRICS"]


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


#: The columns of ``StepData.flock`` (definitions in :mod:`flockenv.metrics`).
PAIR_METRICS = ("phi", "phi_local", "nn_mean", "nn_std", "n_clusters", "largest_cluster",
                "mean_speed")


def _no_faults(B: int, M: int) -> dict:
    """The fault masks of flocks without faults (read-only)."""
    none = np.zeros((B, M), bool)
    none.flags.writeable = False
    return {**{k: none for k in FAULT_KINDS}, "jump": None}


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
        c = self.cfg = config
        self.B = int(batch_size)
        self.N = c.n_agents
        self.M = c.n_agents + c.n_leaders
        self.D = c.physics.dim
        self.h = c.physics.dt_physics
        self.n_sub = c.ticks_per_decision
        # the base unit's reaction time: a command of decision k is in force from physics
        # step `late_switch` of decision k + late_decisions on (the one before it until then)
        lag_ticks = int(round(c.physics.ctrl_latency / c.physics.dt_physics))
        self.late_decisions, self.late_switch = divmod(lag_ticks, self.n_sub)
        self.gps_ticks = c.gps_ticks
        self.comm_ticks = c.comm_ticks
        self.arena = c.make_arena()
        self.path = c.make_path()
        r = c.radio
        # A broadcast must be merged before its ring slot is written again, and so must the
        # first copy a fix broadcast again points to (kernels._send), up to a GPS period older.
        again = (-(-self.gps_ticks // self.comm_ticks) - 1) * self.comm_ticks * self.h
        latency = r.comm_delay + r.comm_jitter + c.physics.dt_decision + again
        self.L = int(math.floor(latency / (self.comm_ticks * self.h))) + 2
        M, D = self.M, self.D
        self.C = min(r.comm_capacity, max(M - 1, 1))  # messages per receiver
        self._loss_distance = r.packet_loss_distance or r.comm_range
        self._tol = 1e-6 * self.h  # merges at t + tol: t_fix + comm_delay == t never rounds late
        # the merges one broadcast's arrivals spread over, at most
        self.G = kernels.n_merges(r.comm_delay, r.comm_jitter, self.h, self.n_sub)
        # small flocks whose tables hold every sender keep their radio per pair
        self.pairwise = self.C == M - 1 and M <= kernels.PAIRS_MAX
        # per pair, a power of 2 above the merges one broadcast's arrivals spread over
        spread = int(math.ceil((r.comm_delay + r.comm_jitter) / c.physics.dt_decision)) + 2
        self.Q = 1 << spread.bit_length()
        g = c.gps
        p = self.gps_ticks * self.h
        self._gps_a = (math.exp(-p / g.gps_tau), math.exp(-p / g.gps_vel_tau))
        self._gps_b = (g.gps_sigma * math.sqrt(1 - self._gps_a[0] ** 2),
                       g.gps_vel_sigma * math.sqrt(1 - self._gps_a[1] ** 2))
        self._noise = math.sqrt(2.0 * c.physics.noise_sigma * self.h)
        self._outage_p = 1.0 - math.exp(-r.outage_rate * c.physics.dt_decision)
        memory.check(self)  # before anything large is allocated
        self._no_jump = np.zeros((self.B, M, D))
        self._no_faults = _no_faults(self.B, M)
        self._all_flocks = np.arange(self.B)
        # what a step without faults uses (read-only): all fly, none silent, who counts
        self._steady = {"flying": ~self._no_faults["lost"], "silent": self._no_faults["lost"],
                        "counted": self._counted(np.ones((self.B, M), bool))}
        for a in self._steady.values():
            a.flags.writeable = False
        fixed = c.target_position if c.target.target_kind == "point" else c.center
        self._static_target = tuple(np.broadcast_to(np.asarray(a, float), (self.B, D))
                                    for a in (fixed, np.zeros(D)))
        self.loops, self.split, self.par = kernels.for_batch(self.B, M)
        E = -(-self.n_sub // self.comm_ticks)  # broadcasts in a decision, at most
        self._n_sent = np.zeros(self.B, np.int64)  # what each decision's broadcasts need
        self._sent = (np.zeros((E, self.B, M, D)), np.zeros((E, self.B)),
                      np.zeros((E, self.B), np.uint64), np.zeros((E, self.B), np.int64))
        self.grid_from = kernels.GRID_MIN  # flock size from which searches use a cell list
        self._no_normal = np.empty((self.B, 0))
        self._outage_u = np.empty((self.B, 2 * M))  # per decision: starts and lengths

    # ------------------------------------------------------------------ reset
    def init_state(self, seeds, pos=None, vel=None) -> SimState:
        """A fresh state of the whole batch; ``seeds`` holds one seed per flock.

        ``pos`` and ``vel`` (B, N, D), if given, replace the random start of the agents.
        """
        B, M, D, L, C = self.B, self.M, self.D, self.L, self.C
        z = lambda *s: np.zeros(s)  # noqa: E731
        # a fix's position and velocity side by side in memory (read and written together)
        ring_fix, msg_fix = z(L, B, M, 2 * D), z(B, M, C, 2 * D)
        # the radio's bookkeeping: lists per broadcast, or what is due per pair (the other empty)
        Ml, Mp = (0, M) if self.pairwise else (M, 0)
        st = SimState(
            tick=np.zeros(B, dtype=np.int64), pos=z(B, M, D), vel=z(B, M, D),
            gps_err_pos=z(B, M, D), gps_err_vel=z(B, M, D), fix_pos=z(B, M, D),
            fix_vel=z(B, M, D), fix_time=z(B),
            ring_from=np.zeros((L, B, Ml, C), np.int32), ring_count=np.zeros((L, B, Ml), np.int32),
            ring_done=np.zeros((L, B, Ml), np.int32),
            ring_upto=np.zeros((L, B, Ml, self.G), np.int32), ring_pos=ring_fix[..., :D],
            ring_vel=ring_fix[..., D:], ring_time=np.full((L, B), -np.inf),
            ring_src=np.zeros((L, B), np.int64),  # (set by reset_flocks)
            ring_k0=np.zeros((L, B), np.int64), ring_first=np.zeros((L, B), np.int64),
            ring_last=np.full((L, B), -1, np.int64),
            ring_head=np.zeros(B, dtype=np.int64), msg_from=np.zeros((B, M, C), np.int32),
            msg_count=np.zeros((B, M), np.int32), msg_pos=msg_fix[..., :D],
            msg_vel=msg_fix[..., D:],
            msg_time=np.full((B, M, C), -np.inf),
            outage_until=np.full((B, M), -np.inf), colliding=np.zeros((B, M), np.int64),
            alive=np.ones((B, M), bool), fault_agent=np.zeros((B, 0), np.int64),
            fault_kind=np.zeros((B, 0), np.int64), fault_start=np.zeros((B, 0)),
            fault_end=np.zeros((B, 0)), fault_jump=np.zeros((B, 0, D)),
            rng_key=np.zeros(B, np.uint64), rng_counter=np.zeros(B, np.uint64),
            commands=z(self.late_decisions + 1, B, M, D), command_head=np.zeros(1, np.int64),
            pair_due=np.full((B, self.Q, Mp, C), -1, np.int32))
        if self.pairwise:  # column c of receiver i: sender c + (c >= i)
            col = np.arange(C)
            st.msg_from[:] = col + (col >= np.arange(M)[:, None])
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
        c, M, D, C = self.cfg, self.M, self.D, self.C
        start = self._start_center()
        gens = []
        for b, seed in zip(idx, seeds):
            g = seed if isinstance(seed, np.random.Generator) else np.random.default_rng(seed)
            gens.append(g)
            cells = int(math.ceil(M ** (1.0 / D) - 1e-9))
            pick = g.permutation(cells ** D)[:M]
            grid = np.stack(np.unravel_index(pick, (cells,) * D), axis=-1).astype(float)
            s = c.init.init_spacing
            jitter = g.uniform(-1.0, 1.0, (M, D)) * c.init.init_jitter * s
            st.pos[b] = start + (grid - (cells - 1) / 2.0) * s + jitter
            direction = g.standard_normal((M, D))
            direction /= np.maximum(np.linalg.norm(direction, axis=-1, keepdims=True), 1e-12)
            st.vel[b] = direction * c.init.init_speed
        if pos is not None:
            st.pos[idx, :self.N] = pos
        if vel is not None:
            st.vel[idx, :self.N] = vel
        st.commands[:, idx] = st.vel[idx]  # as if the start velocity had been commanded
        for b, g in zip(idx, gens):  # GPS errors start stationary
            st.gps_err_pos[b] = g.standard_normal((M, D)) * c.gps.gps_sigma
            st.gps_err_vel[b] = g.standard_normal((M, D)) * c.gps.gps_vel_sigma
            self._set_faults(st, b, self._draw_faults(g))
            st.rng_key[b] = g.integers(0, 2 ** 64, dtype=np.uint64)  # the stream of the flight
        st.rng_counter[idx] = 0
        st.tick[idx] = 0
        st.fix_pos[idx] = st.pos[idx] + st.gps_err_pos[idx]
        st.fix_vel[idx] = st.vel[idx] + st.gps_err_vel[idx]
        st.fix_time[idx] = 0.0
        st.ring_count[:, idx] = 0
        st.ring_upto[:, idx] = 0
        st.ring_time[:, idx] = -np.inf
        st.ring_src[:, idx] = np.arange(self.L)[:, None]
        st.ring_first[:, idx] = 0
        st.ring_last[:, idx] = -1
        st.ring_done[:, idx] = 0
        st.ring_head[idx] = 0
        st.msg_count[idx] = C if self.pairwise else 0
        st.pair_due[idx] = -1
        st.msg_time[idx] = -np.inf
        st.msg_pos[idx] = 0.0
        st.msg_vel[idx] = 0.0
        st.outage_until[idx] = -np.inf
        faults = self._fault_masks(st, self.time(st))
        if faults["jump"] is not None:  # a GPS jump in force from the start is in the first fix
            st.fix_pos[idx] += faults["jump"][idx]
        silent = faults["radio_off"] | faults["lost"]
        self._n_sent[:] = 0
        kernels.send(idx, 0.0, st.pos, st.fix_pos, st.fix_vel, st.fix_time, st.rng_counter,
                     st.ring_pos, st.ring_vel, st.ring_time, st.ring_src, st.ring_head,
                     self._n_sent, *self._sent)  # every copter broadcasts its first fix at t = 0
        self._hear(st, silent)
        self._merge(st, idx)
        st.alive[idx] = ~faults["lost"][idx]
        still = st.pos[idx]
        ok = self._counted(st.alive)[idx]
        *_, colliding, _ = self._pair_pass(still, still, st.vel[idx], ok, ok, st.alive[idx, :self.N])
        st.colliding[idx] = colliding

    # ----------------------------------------------------------------- faults
    def _draw_faults(self, g: np.random.Generator) -> list:
        """This flock's faults: the scheduled ones, then the random ones (drawn only when
        asked for, so flocks without random faults keep their random streams)."""
        f, N, D = self.cfg.faults, self.N, self.D
        kind = {k: i for i, k in enumerate(FAULT_KINDS)}
        out = [(a, kind[k], s, e) for a, k, s, e in f.faults]
        n_lost = int(round(f.fault_lost_fraction * N))
        if n_lost:
            out += [(int(a), kind["lost"], f.fault_lost_at, math.inf) for a in g.permutation(N)[:n_lost]]
        T = self.cfg.max_seconds
        for name, rate in (("radio_off", f.fault_rate_radio), ("gps", f.fault_rate_gps),
                           ("lost", f.fault_rate_lost)):
            if rate <= 0:
                continue
            counts = g.poisson(rate * T, N)
            agents = np.repeat(np.arange(N), counts)
            starts = g.uniform(0.0, T, agents.size)
            ends = starts + g.exponential(f.fault_duration, agents.size)
            if name == "lost":
                first = {}
                for a, s in zip(agents, starts):
                    first[a] = min(first.get(a, math.inf), s)
                out += [(int(a), kind["lost"], float(s), math.inf) for a, s in first.items()]
                continue
            kinds = ([kind["radio_off"]] * agents.size if name == "radio_off" else
                     np.where(g.random(agents.size) < 0.5, kind["gps_jump"], kind["gps_freeze"]))
            out += [(int(a), int(k), float(s), float(e)) for a, k, s, e in zip(agents, kinds, starts, ends)]
        jumps = g.standard_normal((len(out), D)) if any(k == kind["gps_jump"] for _, k, _, _ in out) \
            else np.zeros((len(out), D))
        jumps *= f.gps_jump_size / np.maximum(np.linalg.norm(jumps, axis=-1, keepdims=True), 1e-12)
        return [(a, k, s, e, j) for (a, k, s, e), j in zip(out, jumps)]

    def _set_faults(self, st: SimState, b: int, faults: list) -> None:
        """Store flock ``b``'s faults, growing the padded fault arrays when needed."""
        F = st.fault_start.shape[1]
        if len(faults) > F:
            grow = len(faults) - F
            st.fault_agent = np.pad(st.fault_agent, ((0, 0), (0, grow)))
            st.fault_kind = np.pad(st.fault_kind, ((0, 0), (0, grow)))
            st.fault_start = np.pad(st.fault_start, ((0, 0), (0, grow)), constant_values=np.inf)
            st.fault_end = np.pad(st.fault_end, ((0, 0), (0, grow)), constant_values=np.inf)
            st.fault_jump = np.pad(st.fault_jump, ((0, 0), (0, grow), (0, 0)))
        st.fault_start[b] = np.inf  # padding: never starts
        st.fault_end[b] = np.inf
        for i, (a, k, s, e, j) in enumerate(faults):
            st.fault_agent[b, i], st.fault_kind[b, i] = a, k
            st.fault_start[b, i], st.fault_end[b, i], st.fault_jump[b, i] = s, e, j

    def _fault_masks(self, st: SimState, t: np.ndarray) -> dict:
        """Per kind, (B, M) bool of the copters with that fault active at times ``t`` (B,);
        and ``"jump"``, the (B, M, D) GPS offset in force."""
        B, M = st.pos.shape[:2]
        if st.fault_start.shape[1] == 0:
            return self._no_faults if B == self.B else _no_faults(B, M)
        tt = t[:, None] + 1e-9
        active = (st.fault_start <= tt) & (tt < st.fault_end)                  # (B, F)
        onehot = st.fault_agent[..., None] == np.arange(M)                      # (B, F, M)
        out = {k: (onehot & (active & (st.fault_kind == i))[..., None]).any(1)
               for i, k in enumerate(FAULT_KINDS)}
        jumping = onehot & (active & (st.fault_kind == FAULT_KINDS.index("gps_jump")))[..., None]
        out["jump"] = np.einsum("bfm,bfd->bmd", jumping.astype(float), st.fault_jump) \
            if jumping.any() else None
        return out

    def _counted(self, flying: np.ndarray) -> np.ndarray:
        """(B, M) bool: copters whose near passes count as collisions (both of a pair must)."""
        ok = flying.copy()
        if self.M > self.N and not self.cfg.target.leader_collides:
            ok[:, self.N:] = False  # the leader flies above the flock
        return ok

    def _start_center(self) -> np.ndarray:
        c = self.cfg
        if c.init.init_center is not None:
            return np.asarray(c.init.init_center, float)
        if c.target.target_kind == "point":
            return np.asarray(c.target_position, float)
        if self.path is not None:
            return self.path.position(0.0)
        return np.asarray(c.center, float)

    # ------------------------------------------------------------------- step
    def time(self, st: SimState) -> np.ndarray:
        """(B,) simulated seconds since each flock's reset."""
        return st.tick * self.h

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
        within ``v_max``: :meth:`flockenv.engine.BatchedFlock.command`).
        """
        B, M, h = self.B, self.M, self.h
        c = self.cfg
        v_cmd = np.ascontiguousarray(v_des, dtype=np.float64)
        if M > self.N:
            v_cmd = np.concatenate([v_cmd, self.leader_command(st)], axis=1)
        v_cmd, v_prev = self._in_force(st, v_cmd)
        pos0 = st.pos.copy()
        steady = st.fault_start.shape[1] == 0  # no faults in the batch: all fly, all talk
        faults = self._no_faults if steady else self._fault_masks(st, self.time(st))  # held
        if steady:
            flying, silent = self._steady["flying"], self._steady["silent"]
        else:
            flying = ~faults["lost"]
            if not flying.all():  # lost copters have landed: they stay where they are
                st.vel *= flying[..., None]
            silent = faults["radio_off"] | ~flying
        jump = faults["jump"] if faults["jump"] is not None else self._no_jump
        (ap, av), (bp, bv) = self._gps_a, self._gps_b
        self.loops["substeps"](
            st.pos, st.vel, v_cmd, v_prev, self.late_switch, st.gps_err_pos, st.gps_err_vel, st.fix_pos, st.fix_vel,
            st.fix_time, st.tick, st.rng_key, st.rng_counter, self._noise, flying,
            faults["gps_freeze"], jump, h, 1.0 / c.physics.tau_ctrl, c.physics.a_max, self.n_sub,
            self.gps_ticks, self.comm_ticks, ap, bp, av, bv, st.ring_pos, st.ring_vel,
            st.ring_time, st.ring_src, st.ring_head, self._n_sent, *self._sent)
        self._hear(st, silent)
        self._merge(st, self._all_flocks)
        if self._outage_p > 0:
            self.loops["draw"](st.rng_key, st.rng_counter, self._no_normal, self._outage_u)
            self._outages(st, self._outage_u.reshape(B, 2, M))
        if steady:
            alive, counted, newly_lost = st.alive, self._steady["counted"], self._steady["silent"]
            counted_alive = counted
        else:
            alive = ~self._fault_masks(st, self.time(st))["lost"]
            counted, counted_alive = self._counted(flying), self._counted(alive)
            newly_lost = st.alive & ~alive
        touched, events, pair_time, flock, colliding, phi_agent = self._pair_pass(
            pos0, st.pos, st.vel, counted, counted_alive, alive[:, :self.N])
        st.colliding = colliding
        data = StepData(touched=touched, events=events, pair_time=pair_time, phi_agent=phi_agent,
                        flock=flock, flying=flying, newly_lost=newly_lost)
        st.alive = alive
        return data

    def _in_force(self, st: SimState, issued: np.ndarray):
        """The commands in force during this decision, (this one's, the one before): with a
        reaction time of ``late_decisions`` decisions and ``late_switch`` physics steps, the
        command issued ``late_decisions`` decisions ago from step ``late_switch`` on."""
        if self.late_decisions == 0 and self.late_switch == 0:
            return issued, issued
        P = st.commands.shape[0]
        head = int(st.command_head[0])
        before = st.commands[head].copy()                        # issued late_decisions + 1 ago
        now = issued if P == 1 else st.commands[(head + 1) % P].copy()
        st.commands[head] = issued
        st.command_head[0] = (head + 1) % P
        return now, before

    def _pair_pass(self, x0, x, v, counted_fly, counted_alive, agents):
        """:func:`kernels.pair_pass` of a batch of flocks (any number): (touched, events,
        pair_time, flock metrics, colliding, phi_agent)."""
        c, (B, M), N = self.cfg, x.shape[:2], self.N
        out = (np.empty((B, M), np.int64), np.empty(B, np.int64), np.empty(B),
               np.empty((B, len(PAIR_METRICS))), np.empty((B, M), np.int64), np.empty((B, N)))
        touched, events, pair_time, flock, colliding, phi_agent = out
        self.loops["pair_pass"](x0, x, v, N, c.r_collision, counted_fly, counted_alive, agents,
                                c.phi_radius, c.radio.comm_range, self.grid_from, self.split,
                                touched, events, pair_time, colliding, phi_agent, flock)
        return out

    # ---------------------------------------------------------------- sensing
    def _hear(self, st: SimState, silent: np.ndarray) -> None:
        """Who heard the broadcasts just sent, and when (:func:`kernels.hear`)."""
        r = self.cfg.radio
        if self.pairwise:
            self.loops["hear_pairs"](self._n_sent, *self._sent, st.outage_until, silent,
                                     st.rng_key, r.comm_range, r.comm_delay, r.comm_jitter,
                                     r.packet_loss, self._loss_distance, r.packet_loss_exponent,
                                     self.h, self.n_sub, self._tol, st.ring_time, st.pair_due)
            return
        self.loops["hear"](self._n_sent, *self._sent, st.outage_until, silent, st.rng_key,
                           r.comm_range, r.comm_delay, r.comm_jitter, r.packet_loss,
                           self._loss_distance, r.packet_loss_exponent, self.grid_from, self.h,
                           self.n_sub, self._tol, self.split, st.ring_from, st.ring_count,
                           st.ring_done, st.ring_upto, st.ring_time, st.ring_k0, st.ring_first,
                           st.ring_last)

    def _merge(self, st: SimState, flocks: np.ndarray) -> None:
        """Each receiver of ``flocks`` keeps, per sender, the newest fix that has arrived."""
        if self.pairwise:
            self.loops["merge_pairs"](flocks, st.tick, self.n_sub, st.ring_pos, st.ring_vel,
                                      st.ring_time, st.ring_src, st.msg_pos, st.msg_vel,
                                      st.msg_time, st.pair_due)
            return
        self.loops["merge"](flocks, st.tick, self.n_sub, self.split, st.ring_from, st.ring_done,
                            st.ring_upto, st.ring_pos, st.ring_vel, st.ring_time, st.ring_src,
                            st.ring_k0, st.ring_first, st.ring_last, st.msg_from, st.msg_count,
                            st.msg_pos, st.msg_vel, st.msg_time)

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

    # ------------------------------------------------------------ true target
    def target_state(self, st: SimState) -> tuple[np.ndarray, np.ndarray]:
        """(B, D) true position and velocity of what the flock tracks (arena centre if nothing)."""
        c = self.cfg
        kind = c.target.target_kind
        if kind == "leader":
            return st.pos[:, self.N], st.vel[:, self.N]
        if kind == "path":
            t = self.time(st)
            return self.path.position(t), self.path.velocity(t)
        return self._static_target  # read-only views: a fixed point, not moving
