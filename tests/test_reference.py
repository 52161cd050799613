"""The compiled simulator flies exactly the models of :mod:`flockenv.reference`.

A copy of a fresh simulator state is flown by the reference functions, physics step
by physics step, with the random numbers the simulator draws.  Flock b's come from
its counter-based stream (``kernels.draw``: word ``counter[b]`` on of stream
``rng_key[b]``), read in this order:

- each physics step, per flying copter, per axis: the velocity noise normal;
- after a step that ends a GPS period, per copter, per axis: the position-error
  normal, then the velocity-error normal;
- after a step that ends a radio period: a block of ``2 M**2`` words for the
  broadcast, pair (receiver i, sender j) reading words ``2 (i M + j)`` (loss) and
  ``+ 1`` (jitter) of it; the reset's broadcast at t = 0 takes words 0 .. 2 M**2 - 1;
- after the decision, with outages on: 2 M uniforms (outage starts, then lengths).

After every decision the true positions and velocities, the GPS errors and fixes, the
stream's counter, the outages and every message held (``Simulator.message``) must be
those of the reference, exactly: the reference rounds its arithmetic as the loops do.
So must the messages the observations show.  The initial GPS errors come from the
reset's numpy generator, so their law is checked statistically.
"""

import math

import numpy as np
import pytest

from flockenv import reference as R
from flockenv.observation import Observer, obs_layout
from flockenv.scenarios import task_for
from flockenv.task.spec import Episode
from flockenv.task.target import Target
from flockenv.config import make_config
from flockenv.sim import Simulator, kernels


def observe(sim, st, layout):
    """The observations of state ``st`` of simulator ``sim`` (as the engine builds them)."""
    cfg = sim.cfg
    observer = Observer(cfg, task_for(cfg), cfg.make_arena(), Target(cfg, sim.B), sim.build)
    assert observer.layout == layout
    episode = Episode(task={}, r0=np.full(sim.B, cfg.task.r0),
                      v_flock=np.full(sim.B, cfg.task.v_flock), frames=None)
    return observer(st, episode)


class Stream:
    """The flocks' random streams, from a counter on (kept here: the simulator's is its own)."""

    def __init__(self, key, counter):
        self.key, self.counter = key.copy(), counter.copy()
        self.B = len(key)

    def normals(self, n):
        """(B, n): the next n standard normals of every flock."""
        z = np.empty((self.B, n))
        kernels.draw(self.key, self.counter, z, np.empty((self.B, 0)))
        return z

    def noise(self, flying, D):
        """(B, M, D): a normal per axis of each flying copter, in copter order (zero for
        the others, which draw none)."""
        xi = np.zeros(flying.shape + (D,))
        for b in range(self.B):
            z = np.empty((1, int(flying[b].sum()) * D))
            kernels.draw(self.key[b:b + 1], self.counter[b:b + 1], z, np.empty((1, 0)))
            xi[b, flying[b]] = z.reshape(-1, D)
        return xi

    def uniforms(self, n, at=None):
        """(B, n) uniforms: the next n, or words ``at`` .. ``at + n - 1`` (the counter stays)."""
        counter = self.counter if at is None else at.copy()
        u = np.empty((self.B, n))
        kernels.draw(self.key, counter, np.empty((self.B, 0)), u)
        return u


class Flight:
    """The reference models flying a copy of the simulator's fresh state ``st``."""

    def __init__(self, sim, st):
        assert np.all(st.tick == 0), "a flight starts at a reset"
        self.sim, self.cfg = sim, sim.cfg
        s = st.copy()
        self.x, self.v, self.ex, self.ev = s.pos, s.vel, s.gps_err_pos, s.gps_err_vel
        self.fix_pos, self.fix_vel, self.fix_time = s.fix_pos, s.fix_vel, s.fix_time
        self.outage_until = s.outage_until
        self.fault_arrays = dict(agent=s.fault_agent, kind=s.fault_kind, start=s.fault_start,
                                 end=s.fault_end, jump=s.fault_jump, n_copters=sim.M)
        self.tick = 0
        self.start_v, self.issued = s.vel.copy(), []  # the commands, for the reaction time
        self.lag_ticks = int(round(self.cfg.physics.ctrl_latency / sim.dt_physics))
        self.stream = Stream(s.rng_key, np.zeros_like(s.rng_counter))
        g, p = self.cfg.gps, sim.gps_ticks * sim.dt_physics
        self.gps_pos = R.gps_coefficients(period=p, tau=g.gps_tau, sigma=g.gps_sigma)
        self.gps_vel = R.gps_coefficients(period=p, tau=g.gps_vel_tau, sigma=g.gps_vel_sigma)
        self.sent = {"merged_at": [], "fix_time": [], "fix_pos": [], "fix_vel": []}
        self.capped = self.uncapped = 0  # copter-steps the acceleration cap bound / did not
        self.beyond_capacity = 0  # senders heard in a broadcast but not among the nearest
        f = self.faults(0.0)
        self.broadcast(f["radio_off"] | f["lost"])  # the reset's

    def faults(self, t):
        return R.active_faults(np.full(self.sim.B, t), **self.fault_arrays)

    def broadcast(self, silent):
        """Every copter sends its latest fix: who gets it, and by which decision's merge."""
        sim, r = self.sim, self.cfg.radio
        M, t = sim.M, self.tick * sim.dt_physics
        base = self.stream.counter.copy()
        self.stream.counter += np.uint64(2 * M * M)
        u = self.stream.uniforms(2 * M * M, at=base).reshape(sim.B, M, M, 2)
        d2 = R.pair_squared_distance(self.x)
        sending = ~silent & (self.outage_until <= t)
        got = R.heard(d2, u[..., 0], silent, sending, comm_range=r.comm_range,
                      packet_loss=r.packet_loss,
                      loss_distance=r.packet_loss_distance or r.comm_range,
                      exponent=r.packet_loss_exponent)
        kept = R.nearest(got, d2, r.comm_capacity)
        self.beyond_capacity += int((got & ~kept).sum())
        got = kept
        arrive = R.arrival_time(t, self.fix_time[:, None, None], u[..., 1], delay=r.comm_delay,
                                jitter=r.comm_jitter)
        merged_at = R.merge_decision(arrive, h=sim.dt_physics, n_sub=sim.ticks_per_decision)
        self.sent["merged_at"].append(np.where(got, merged_at, np.inf))
        self.sent["fix_time"].append(self.fix_time.copy())
        self.sent["fix_pos"].append(self.fix_pos.copy())
        self.sent["fix_vel"].append(self.fix_vel.copy())

    def decide(self, v_des):
        """One decision under desired velocities ``v_des`` (B, M, D)."""
        sim, c = self.sim, self.cfg
        ph, h = c.physics, sim.dt_physics
        f = self.faults(self.tick * h)
        flying = ~f["lost"]
        silent = f["radio_off"] | f["lost"]
        self.issued.append(v_des)
        for _ in range(sim.ticks_per_decision):
            v_des = R.command_in_force(self.issued, self.start_v, self.tick,
                                       lag_ticks=self.lag_ticks, n_sub=sim.ticks_per_decision)
            xi = self.stream.noise(flying, sim.D)
            raw = np.linalg.norm(R.acceleration(v_des, self.v, self.ev, tau_ctrl=ph.tau_ctrl,
                                                a_max=np.inf), axis=-1)
            self.capped += int((flying & (raw > ph.a_max)).sum())
            self.uncapped += int((flying & (raw < ph.a_max)).sum())
            self.x, self.v = R.controller_step(self.x, self.v, v_des, self.ev, xi, h=h,
                                               tau_ctrl=ph.tau_ctrl, a_max=ph.a_max,
                                               noise_sigma=ph.noise_sigma, flying=flying)
            self.tick += 1
            if self.tick % sim.gps_ticks == 0:
                z = self.stream.normals(2 * sim.M * sim.D).reshape(sim.B, sim.M, sim.D, 2)
                self.ex = R.gps_error_step(self.ex, z[..., 0], *self.gps_pos)
                self.ev = R.gps_error_step(self.ev, z[..., 1], *self.gps_vel)
                self.fix_pos, self.fix_vel = R.gps_fix(self.x, self.v, self.ex, self.ev,
                                                       self.fix_pos, self.fix_vel,
                                                       frozen=f["gps_freeze"], jump=f["jump"])
                self.fix_time = np.full(sim.B, self.tick * h)
            if self.tick % sim.comm_ticks == 0:
                self.broadcast(silent)
        r = c.radio
        if r.outage_rate > 0:
            u = self.stream.uniforms(2 * sim.M).reshape(sim.B, 2, sim.M)
            self.outage_until = R.outage_step(self.outage_until, np.full(sim.B, self.tick * h),
                                              u[:, 0], u[:, 1], rate=r.outage_rate,
                                              duration=r.outage_duration,
                                              dt_decision=ph.dt_decision)

    def held(self):
        """(pos, vel, time) each receiver holds from each sender (B, M, M, ...)."""
        k = self.tick // self.sim.ticks_per_decision
        s = {key: np.stack(a, axis=1) for key, a in self.sent.items()}
        return R.held_messages(s["merged_at"], s["fix_time"], s["fix_pos"], s["fix_vel"],
                               decision=k, capacity=self.cfg.radio.comm_capacity)


def messages(sim, st):
    """(pos, vel, time) of what the simulator's receivers hold, (B, M, M, ...)."""
    B, M, D = sim.B, sim.M, sim.D
    pos, vel, time = np.zeros((B, M, M, D)), np.zeros((B, M, M, D)), np.full((B, M, M), -np.inf)
    for b, i, j in np.ndindex(B, M, M):
        m = sim.message(st, b, i, j)
        if m is not None:
            pos[b, i, j], vel[b, i, j], time[b, i, j] = m
    return pos, vel, time


def assert_same_messages(sim, st, flight):
    pos, vel, time = messages(sim, st)
    rpos, rvel, rtime = flight.held()
    np.testing.assert_array_equal(time, rtime)
    has = time > -np.inf
    np.testing.assert_array_equal(pos[has], rpos[has])
    np.testing.assert_array_equal(vel[has], rvel[has])
    return rtime


def assert_same_observed(sim, st, layout, time, alive):
    """The observations show, per agent, the held messages of agents younger than the
    timeout (:func:`reference.shown`), with their ages; a lost agent sees nothing."""
    c, N = sim.cfg, sim.N
    obs = observe(sim, st, layout)
    t = st.tick * sim.dt_physics
    fresh = R.shown(time[:, :N, :N], t[:, None, None], c.radio.timeout) & alive[:, :N, None]
    mask = obs[..., layout["neighbor_mask"]]
    np.testing.assert_array_equal(mask.sum(-1), fresh.sum(-1))
    ages = np.where(mask == 1.0, obs[..., layout["neighbor_age"]], np.inf)
    ref = np.where(fresh, ((t[:, None, None] - time[:, :N, :N]) / c.obs.obs_age_scale), np.inf)
    K = c.n_neighbors  # (at least every message a copter holds)
    np.testing.assert_array_equal(np.sort(ages, -1)[..., :K],
                                  np.sort(ref.astype(np.float32), -1)[..., :K])
    return int(fresh.sum()), int(((time[:, :N, :N] > -np.inf) & ~fresh).sum())


def fly(cfg, seeds, n_decisions, check_every=1, speed=5.0):
    """Fly ``cfg`` in the simulator and in the reference side by side, under random
    commands; compare after every decision (the messages every ``check_every``).
    Returns the reference flight, the simulator, its state and counts of what was in play."""
    sim = Simulator(cfg, len(seeds))
    st = sim.init_state(seeds)
    flight = Flight(sim, st)
    layout = obs_layout(cfg)
    g = np.random.default_rng(len(seeds) + n_decisions)
    seen = {"shown": 0, "timed out": 0, "held": 0, "not held": 0, "forgotten": 0}
    before = np.full((sim.B, sim.M, sim.M), -np.inf)
    for k in range(1, n_decisions + 1):
        v_des = g.uniform(-speed, speed, (sim.B, sim.N, sim.D))
        sim.step(st, v_des)
        flight.decide(v_des)
        for name, a, b in (("pos", st.pos, flight.x), ("vel", st.vel, flight.v),
                           ("gps_err_pos", st.gps_err_pos, flight.ex),
                           ("gps_err_vel", st.gps_err_vel, flight.ev),
                           ("fix_pos", st.fix_pos, flight.fix_pos),
                           ("fix_vel", st.fix_vel, flight.fix_vel),
                           ("fix_time", st.fix_time, flight.fix_time),
                           ("rng_counter", st.rng_counter, flight.stream.counter),
                           ("outage_until", st.outage_until, flight.outage_until)):
            np.testing.assert_array_equal(a, b, err_msg=f"{name} after decision {k}")
        if k % check_every == 0 or k == n_decisions:
            time = assert_same_messages(sim, st, flight)
            alive = ~flight.faults(st.tick[0] * sim.dt_physics)["lost"]
            n_shown, n_old = assert_same_observed(sim, st, layout, time, alive)
            seen["shown"] += n_shown
            seen["timed out"] += n_old
            off = ~np.eye(sim.M, dtype=bool)
            seen["held"] += int((time > -np.inf).sum())
            seen["not held"] += int(((time == -np.inf) & off).sum())
            seen["forgotten"] += int(((before > -np.inf) & (time == -np.inf)).sum())
            before = time
    return flight, sim, st, seen


# ------------------------------------------------------------------ the flights

QUIET = dict(arena_shape="none")

FLIGHTS = {
    # the acceleration cap: binding at almost every step, never, and now and then
    "cap binding, no noise": dict(tau_ctrl=0.1, a_max=2.0, noise_sigma=0.0, ctrl_latency=0.0),
    "no reaction time": dict(ctrl_latency=0.0),
    "reaction time of 1.75 decisions": dict(ctrl_latency=0.35, tau_ctrl=0.3),
    "cap never binding, strong noise": dict(a_max=1e3, noise_sigma=2.0),
    "defaults": dict(),
    # GPS: non-default errors, a period across decisions, a fast rate in 3D
    "GPS every 0.15 s": dict(gps_rate=1 / 0.15, gps_tau=0.7, gps_vel_tau=0.25, gps_sigma=2.5,
                             gps_vel_sigma=0.4, comm_rate=1 / 0.15),
    "GPS at 20 Hz, 3D": dict(dim=3, gps_rate=20.0, gps_tau=3.0, gps_sigma=0.3,
                             gps_vel_sigma=0.05, **QUIET),
    "GPS off": dict(gps_sigma=0.0, gps_vel_sigma=0.0),
    # faults (switched at decisions) and outages
    "faults": dict(faults=((1, "gps_jump", 0.4, 1.6), (2, "gps_freeze", 0.2, 1.2), (3, "lost", 0.6),
                           (4, "radio_off", 0.2, 1.0), (5, "gps_jump", 1.0)),
                   gps_jump_size=7.0),
    "random faults, each flock its own": dict(fault_rate_radio=0.3, fault_rate_gps=0.3,
                                              fault_rate_lost=0.1, max_seconds=4.0),
    "outages": dict(outage_rate=1.0, outage_duration=0.5),
    # the radio's delay and loss
    "no delay, jitter": dict(comm_delay=0.0, comm_jitter=0.3, comm_rate=5.0, packet_loss=0.3),
    "delay 0.4 with jitter, constant loss, timeout": dict(packet_loss=0.5, comm_timeout=0.7),
    "delay 1.0, loss growing with distance, range": dict(
        comm_delay=1.0, comm_jitter=0.5, packet_loss=0.6, packet_loss_exponent=2.0,
        packet_loss_distance=20.0, comm_range=25.0, comm_timeout=1.6),
    "older fixes arriving late": dict(gps_rate=10.0, comm_rate=10.0, comm_delay=0.5,
                                      comm_jitter=0.45),
    # the radio kept in lists (a table smaller than the flock)
    "lists, capacity 4 of 12, faults and outages": dict(
        n_agents=12, comm_capacity=4, comm_range=30.0, packet_loss=0.2, comm_jitter=0.3,
        outage_rate=0.5, outage_duration=0.6,
        faults=((2, "radio_off", 0.2, 1.0), (5, "lost", 0.8))),
}


@pytest.mark.parametrize("case", list(FLIGHTS))
def test_simulator_flies_the_reference_models(case):
    cfg = make_config("flocking", **FLIGHTS[case])
    flight, sim, st, seen = fly(cfg, [11, 12, 13], 13)
    assert sim.pairwise == ("lists" not in case)
    assert seen["held"] > 0 and seen["shown"] > 0
    if case == "cap binding, no noise":
        assert flight.capped > 10 * flight.uncapped > 0
    if case == "cap never binding, strong noise":
        assert flight.capped == 0
    if case == "defaults":
        assert flight.capped > 0 and flight.uncapped > 0
    if "timeout" in case or "range" in case:
        assert seen["timed out"] > 0  # held, but too old to be shown
    if "range" in case or "capacity" in case:
        assert seen["not held"] > 0
    if "capacity" in case:  # more heard than a broadcast keeps; full tables forget
        assert flight.beyond_capacity > 0 and seen["forgotten"] > 0
    else:
        assert flight.beyond_capacity == 0 and seen["forgotten"] == 0
    if case == "older fixes arriving late":  # a later broadcast merged before an earlier one
        m = np.stack(flight.sent["merged_at"], axis=1)  # (B, E, M, M)
        later_first = (m[:, 1:] < m[:, :-1]) & np.isfinite(m[:, 1:])
        assert later_first.any()
    if case == "faults":
        assert not st.alive[:, 3].any() and np.all(st.vel[:, 3] == 0.0)
    if case.startswith("random faults"):  # flocks lost different numbers of copters
        assert len(set(st.alive.sum(-1))) > 1
    if "outages" in case:
        assert np.isfinite(st.outage_until).any()


@pytest.mark.parametrize("n_agents", [127, 130])
def test_large_flocks_fly_the_reference_models(n_agents):
    """Up to 127 copters with room for every sender the radio is kept per pair; above,
    in lists (and a cell list finds who hears whom): the same reference models."""
    cfg = make_config("flocking", n_agents=n_agents, comm_capacity=200, comm_range=25.0,
                      packet_loss=0.3, packet_loss_exponent=2.0, init_spacing=6.0,
                      arena_size=400.0, outage_rate=0.3, faults=((7, "radio_off", 0.2),))
    flight, sim, st, seen = fly(cfg, [3], 6, check_every=3)
    assert sim.pairwise == (n_agents <= 127) and sim.capacity == sim.M - 1
    assert seen["held"] > 0 and seen["not held"] > 0


# ---------------------------------------------------------- deterministic scenes

STILL = dict(noise_sigma=0.0, gps_sigma=0.0, gps_vel_sigma=0.0, comm_jitter=0.0, init_speed=0.0,
             arena_shape="none", n_agents=3)


def still_flock(positions, **kw):
    """A flock hovering at ``positions``: nothing moves, fixes are exact."""
    cfg = make_config("flocking", **{**STILL, **kw})
    sim = Simulator(cfg, 1)
    st = sim.init_state([0], pos=np.array([positions], float), vel=np.zeros((1, 3, 2)))
    return sim, st


def test_range_cut_off_includes_the_boundary():
    """A sender exactly ``comm_range`` away is heard, one a micrometre farther is not."""
    sim, st = still_flock([[0.0, 0.0], [30.0, 0.0], [-30.000001, 0.0]], comm_range=30.0)
    for _ in range(4):
        sim.step(st, np.zeros((1, 3, 2)))
    assert sim.message(st, 0, 0, 1) is not None and sim.message(st, 0, 1, 0) is not None
    assert sim.message(st, 0, 0, 2) is None and sim.message(st, 0, 2, 0) is None
    d2 = R.pair_squared_distance(st.pos[0])
    np.testing.assert_array_equal(R.in_range(d2, 30.0)[0], [True, True, False])


@pytest.mark.parametrize("kept", ["per pair", "in lists"])
@pytest.mark.parametrize("delay", [0.0, 0.4, 1.0])
def test_a_fix_is_held_from_the_decision_after_fix_time_plus_delay(delay, kept):
    """Without jitter a fix of time f arrives at f + delay (never before it is sent) and
    is held from the first decision at or after that on: receiver 0 holds sender 1's
    newest such fix (a fix every 0.2 s, as the decisions).  The arrivals fall on decision
    times, so the merge's clock must not miss them by a rounding.  A table of one sender
    (the nearest) keeps the radio in lists."""
    sim, st = still_flock([[0.0, 0.0], [10.0, 0.0], [0.0, 20.0]], comm_delay=delay,
                          comm_capacity=1 if kept == "in lists" else 128)
    assert sim.pairwise == (kept == "per pair")
    for k in range(1, 12):
        sim.step(st, np.zeros((1, 3, 2)))
        t = st.tick[0] * sim.dt_physics
        # the fix times so far (decisions')
        fixes = (np.arange(k + 1) * sim.ticks_per_decision) * sim.dt_physics
        arrive = R.arrival_time(fixes, fixes, 0.5, delay=delay, jitter=0.0)
        due = fixes[R.merge_decision(arrive, h=sim.dt_physics, n_sub=sim.ticks_per_decision) <= k]
        got = sim.message(st, 0, 0, 1)
        if due.size == 0:
            assert got is None
            continue
        assert got[2] == due.max() and got[2] <= t
        np.testing.assert_array_equal(got[0], st.pos[0, 1])  # exact fixes of a still copter


def test_observations_forget_messages_older_than_the_timeout():
    """A copter that falls silent (radio off) is shown until its last message is
    ``comm_timeout`` old, then not, though it is still held."""
    sim, st = still_flock([[0.0, 0.0], [10.0, 0.0], [0.0, 10.0]], comm_timeout=1.0,
                          faults=((1, "radio_off", 1.0),))
    layout = obs_layout(sim.cfg)
    seen = []
    for _ in range(15):
        sim.step(st, np.zeros((1, 3, 2)))
        t = st.tick[0] * sim.dt_physics
        mask = observe(sim, st, layout)[0, 0, layout["neighbor_mask"]]
        if t < 0.4 - 1e-9:  # nothing has arrived yet (comm_delay)
            assert sim.message(st, 0, 0, 1) is None and mask.sum() == 0
            continue
        _, _, tm = sim.message(st, 0, 0, 1)
        assert tm <= 1.0  # nothing sent since the radio went off
        assert mask.sum() == 1 + bool(R.shown(tm, t, 1.0))  # sender 2, and sender 1 if fresh
        seen.append(bool(R.shown(tm, t, 1.0)))
    assert seen[0] and not seen[-1]


# ------------------------------------------------------------------- GPS's law


def test_gps_errors_start_stationary_and_fixes_are_true_plus_error():
    """At a reset each error is drawn from its stationary law N(0, sigma**2) per axis
    (20 000 draws a kind: the sample std is within 3 % of sigma, 4 standard errors),
    and the first fix is the true state plus the error."""
    cfg = make_config("flocking", gps_sigma=2.0, gps_vel_sigma=0.3)
    sim = Simulator(cfg, 1000)
    st = sim.init_state(range(1000))
    for err, sigma in ((st.gps_err_pos, 2.0), (st.gps_err_vel, 0.3)):
        assert err.std() == pytest.approx(sigma, rel=0.03)
        assert abs(err.mean()) < 4 * sigma / math.sqrt(err.size)
    np.testing.assert_array_equal(st.fix_pos, st.pos + st.gps_err_pos)
    np.testing.assert_array_equal(st.fix_vel, st.vel + st.gps_err_vel)
    np.testing.assert_array_equal(st.fix_time, 0.0)


@pytest.mark.parametrize("period, tau, sigma",
                         [(0.2, 10.0, 1.0), (0.15, 0.7, 2.5), (1.0, 0.1, 0.3)])
def test_a_gps_step_keeps_the_stationary_law(period, tau, sigma):
    a, b = R.gps_coefficients(period=period, tau=tau, sigma=sigma)
    assert a == pytest.approx(math.exp(-period / tau), rel=1e-15)
    assert a * a * sigma ** 2 + b * b == pytest.approx(sigma ** 2, rel=1e-12)
    z = np.random.default_rng(0).standard_normal((2, 100_000))
    e = R.gps_error_step(R.stationary_error(z[0], sigma), z[1], a, b)
    assert e.std() == pytest.approx(sigma, rel=0.015)  # 100 000 draws: 4.5 standard errors
