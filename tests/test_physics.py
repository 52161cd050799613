"""The simulated copters, GPS and radio behave as the model says."""

import math

import numpy as np
import pytest

import flockenv
from flockenv.engine import BatchedFlock
from flockenv.sim import Simulator, kernels

QUIET = dict(noise_sigma=0.0, gps_sigma=0.0, gps_vel_sigma=0.0, comm_jitter=0.0,
             arena_shape="none", init_speed=0.0)


def run_env(n_steps, actions, **overrides):
    """Fly a PettingZoo env with fixed actions; return the true positions/velocities per step."""
    env = flockenv.parallel_env(**overrides)
    env.reset(seed=0)
    n = env.config.n_agents
    xs, vs = [], []
    for _ in range(n_steps):
        env.step({a: actions[i] for i, a in enumerate(env.agents)})
        s = env.state()
        xs.append(s[: 2 * n].reshape(n, 2))
        vs.append(s[2 * n:].reshape(n, 2))
    return env, np.array(xs), np.array(vs)


@pytest.mark.parametrize("latency", [0.0, 0.45, 0.2, 0.6])
def test_step_response_reaches_63_percent_tau_after_the_reaction_time(latency):
    """A step command takes effect after the base unit's reaction time; from then on the
    response is the first-order relaxation with time constant tau (physics steps of
    0.01 s resolve both)."""
    tau = 1.0
    cfg = flockenv.make_config("flocking", n_agents=1, tau_ctrl=tau, ctrl_latency=latency,
                               max_seconds=10, **QUIET)
    core = BatchedFlock(cfg)
    core.reset([0], pos=np.zeros((1, 1, 2)), vel=np.zeros((1, 1, 2)))
    v_des = 2.0 / cfg.physics.v_max
    speeds = []
    for _ in range(30):  # 6 s
        core.step(np.array([[[v_des, 0.0]]]))
        speeds.append(core.state.vel[0, 0, 0])
    t = 0.2 * np.arange(1, 31)
    expect = np.where(t > latency, 1 - np.exp(-np.maximum(t - latency, 0.0) / tau), 0.0)
    np.testing.assert_allclose(np.array(speeds) / 2.0, expect, atol=0.005)
    k = int(round((latency + tau) / 0.2)) - 1  # tau after the reaction time
    if abs((k + 1) * 0.2 - latency - tau) < 1e-9:
        assert speeds[k] / 2.0 == pytest.approx(1 - math.exp(-1), abs=0.005)
    assert np.array(speeds)[t <= latency].max(initial=0.0) == 0.0  # nothing before it
    assert core.state.vel[0, 0, 1] == 0.0


def test_a_command_in_force_is_the_one_issued_a_reaction_time_ago():
    """Each decision's command holds from its issue plus the reaction time, the one before
    it until then, whatever the commands do in between."""
    cfg = flockenv.make_config("flocking", n_agents=1, tau_ctrl=0.01, a_max=math.inf,
                               ctrl_latency=0.3, max_seconds=10, **QUIET)
    core = BatchedFlock(cfg)
    core.reset([0], pos=np.zeros((1, 1, 2)), vel=np.zeros((1, 1, 2)))
    commands = [0.5, -0.25, 1.0, 0.0, 0.75, 0.75, -1.0]
    seen = []
    for c in commands:
        v0 = core.state.vel[0, 0, 0]
        core.step(np.array([[[c, 0.0]]]))
        seen.append(core.state.vel[0, 0, 0])
    # tau_ctrl = one physics step: the velocity is the command in force at the last step of
    # each decision, issued 0.3 s (1.5 decisions) before it ends: the one before last
    expect = [0.0] + [commands[k - 1] * 6.0 for k in range(1, len(commands))]
    np.testing.assert_allclose(seen, expect, atol=1e-9)


def test_acceleration_never_exceeds_a_max():
    cfg = flockenv.make_config("flocking", n_agents=3, tau_ctrl=0.1, a_max=2.0,
                               dt_decision=0.01, max_seconds=10, **QUIET)
    sim = Simulator(cfg)
    st = sim.init_state([0])
    rng = np.random.default_rng(1)
    acc = []
    for _ in range(300):
        v0 = st.vel.copy()
        sim.step(st, rng.uniform(-6, 6, (1, 3, 2)))
        acc.append(np.linalg.norm(st.vel - v0, axis=-1) / cfg.physics.dt_physics)
    acc = np.array(acc)
    assert acc.max() <= 2.0 + 1e-9
    assert acc.max() > 1.99  # the cap is actually reached with these commands


def test_the_cap_holds_from_just_above_a_max_and_not_below():
    """Each copter's acceleration is capped at a_max from just above it on, and left as it
    is just below it (the cap's root and division are skipped only where they give 1)."""
    factors = np.array([0.5, 1 - 1e-6, 1 + 1e-6, 1.001, 1.01, 1.04, 1.2, 3.0])
    n, a_max, tau = len(factors), 2.0, 0.5
    cfg = flockenv.make_config("flocking", n_agents=n, tau_ctrl=tau, a_max=a_max,
                               ctrl_latency=0.0, dt_decision=0.01, max_seconds=10, **QUIET)
    core = BatchedFlock(cfg)
    pos = np.zeros((1, n, 2))
    pos[0, :, 1] = 50.0 * np.arange(n)
    core.reset([0], pos=pos, vel=np.zeros((1, n, 2)))
    command = np.zeros((1, n, 2))
    command[0, :, 0] = factors * a_max * tau / cfg.physics.v_max  # |a| = factor * a_max
    core.step(command)
    dt = cfg.physics.dt_physics
    np.testing.assert_allclose(core.state.vel[0, :, 0], np.minimum(factors, 1.0) * a_max * dt,
                               rtol=1e-12)
    assert (core.state.vel[0, :, 1] == 0.0).all()


def test_desired_speed_is_capped_at_v_max():
    _, _, vs = run_env(100, [[5.0, 5.0]], n_agents=1, v_max=3.0, **QUIET)
    assert np.linalg.norm(vs[-1, 0]) == pytest.approx(3.0, abs=1e-3)


def test_velocity_noise_has_diffusion_strength():
    sigma = 0.5
    cfg = flockenv.make_config("flocking", n_agents=50, noise_sigma=sigma, tau_ctrl=1e9,
                               gps_sigma=0.0, gps_vel_sigma=0.0, arena_shape="none",
                               init_speed=0.0, dt_decision=1.0, max_seconds=10)
    sim = Simulator(cfg, batch_size=20)
    st = sim.init_state(range(20))
    sim.step(st, np.zeros((20, 50, 2)))
    # a free random walk in velocity: variance 2 sigma t per axis after t = 1 s
    assert st.vel.var() == pytest.approx(2 * sigma * 1.0, rel=0.05)


@pytest.mark.parametrize("delay", [0.4, 0.6, 1.0])
def test_delayed_neighbour_appears_where_it_was(delay):
    v = np.array([[0.0, 0.0], [1.5, 0.5]])
    env = flockenv.parallel_env(n_agents=2, comm_delay=delay, tau_ctrl=0.5, max_seconds=20,
                                **QUIET)
    env.reset(seed=0, options={"positions": [[0.0, 0.0], [8.0, 0.0]], "velocities": v})
    lay, ps = env.obs_layout, env.config.obs.obs_pos_scale
    history = {0: env.state()[2:4].copy()}  # drone_1's true position by step
    for k in range(1, 40):
        obs, *_ = env.step({"drone_0": v[0] / 6.0, "drone_1": v[1] / 6.0})
        history[k] = env.state()[2:4].copy()
        o = obs["drone_0"]
        t = 0.2 * k
        if t < delay - 1e-9:
            assert o[lay["neighbor_mask"]][0] == 0.0  # nothing has arrived yet
            continue
        assert o[lay["neighbor_mask"]][0] == 1.0
        age = o[lay["neighbor_age"]][0] * env.config.obs.obs_age_scale
        assert age >= delay - 1e-6
        assert age < delay + 0.2 + 1e-6  # a fix is taken every 0.2 s
        seen = o[lay["neighbor_rel_pos"]][:2] * ps + env.state()[0:2]
        then = k - round(age / 0.2)
        np.testing.assert_allclose(seen, history[then], atol=1e-4)
        if abs(delay / 0.2 - round(delay / 0.2)) < 1e-9:
            assert age == pytest.approx(delay, abs=1e-6)


def test_neighbour_beyond_comm_range_is_never_observed():
    env = flockenv.parallel_env(n_agents=3, comm_range=30.0, max_seconds=20, **QUIET)
    start = [[0.0, 0.0], [20.0, 0.0], [45.0, 0.0]]
    env.reset(seed=0, options={"positions": start})
    lay = env.obs_layout
    for k in range(60):
        obs, *_ = env.step({a: np.zeros(2) for a in env.agents})
        if k < 3:  # the first messages arrive after comm_delay = 0.4 s
            continue
        # drone_0 and drone_2 (45 m apart) each hear drone_1 but never each other
        assert obs["drone_0"][lay["neighbor_mask"]].tolist() == [1.0, 0.0]
        assert obs["drone_2"][lay["neighbor_mask"]].tolist() == [1.0, 0.0]
        assert obs["drone_1"][lay["neighbor_mask"]].tolist() == [1.0, 1.0]


def test_neighbour_leaving_range_disappears_after_timeout():
    env = flockenv.parallel_env(n_agents=2, comm_range=30.0, comm_timeout=1.0,
                                max_seconds=30, ctrl_latency=0.0, **QUIET)
    env.reset(seed=0, options={"positions": [[0.0, 0.0], [10.0, 0.0]]})
    lay = env.obs_layout
    masks = []
    for _ in range(60):  # drone_1 flies away at 2 m/s
        obs, *_ = env.step({"drone_0": np.zeros(2), "drone_1": np.array([2.0, 0.0]) / 6.0})
        masks.append(obs["drone_0"][lay["neighbor_mask"]][0])
        x1 = env.state()[2]
        if x1 > 30.0 + 2.0 * 1.0 + 0.5:  # out of range for longer than the timeout
            assert masks[-1] == 0.0
    assert masks[5] == 1.0 and masks[-1] == 0.0


def test_gps_error_has_configured_std_and_is_held_between_fixes():
    sigma = 1.5
    cfg = flockenv.make_config("flocking", n_agents=20, gps_sigma=sigma, gps_tau=2.0,
                               gps_rate=1.0, max_seconds=100, arena_shape="none")
    sim = Simulator(cfg, batch_size=10)
    st = sim.init_state(range(10))
    errs, fixes = [], []
    for k in range(1, 151):  # 30 s
        sim.step(st, np.zeros((10, 20, 2)))
        fixes.append(st.fix_pos.copy())
        errs.append(st.fix_pos - st.pos)
        t = k * 0.2
        if k == 1:
            continue
        if abs(t - round(t)) > 1e-9:  # between two 1 Hz fixes the fix is held
            np.testing.assert_array_equal(fixes[-1], fixes[-2])
        elif k > 1:
            assert not np.array_equal(fixes[-1], fixes[-2])
    at_fix = np.array(errs[4::5])  # errors right at each fix
    assert at_fix.std() == pytest.approx(sigma, rel=0.08)
    # time-correlated, not white: correlation over 1 s is exp(-1 / gps_tau)
    a, b = at_fix[:-1].ravel(), at_fix[1:].ravel()
    assert np.corrcoef(a, b)[0, 1] == pytest.approx(math.exp(-1 / 2.0), abs=0.05)


def test_gps_disabled_gives_exact_fixes():
    cfg = flockenv.make_config("flocking", gps_sigma=0.0, gps_vel_sigma=0.0)
    sim = Simulator(cfg)
    st = sim.init_state([3])
    sim.step(st, np.zeros((1, 10, 2)))
    np.testing.assert_array_equal(st.fix_pos, st.pos)


def _fresh_message_fraction(pos=None, **overrides):
    """Share of (receiver, sender, step) whose newest message is from this step's fix."""
    cfg = flockenv.make_config("flocking", **{**QUIET, "n_agents": 10, "comm_delay": 0.0,
                                              "comm_rate": 5.0, "max_seconds": 100, **overrides})
    core = BatchedFlock(cfg, batch_size=20)
    core.reset(range(20), pos=None if pos is None else np.broadcast_to(pos, (20, *np.shape(pos))))
    lay, fresh = core.layout, []
    for _ in range(50):
        obs = core.step(np.zeros((20, cfg.n_agents, 2))).obs
        age = obs[..., lay["neighbor_age"]]
        mask = obs[..., lay["neighbor_mask"]]
        fresh.append(((age < 1e-6) & (mask > 0)).mean())
    return float(np.mean(fresh))


def test_packet_loss_drops_the_expected_fraction():
    assert _fresh_message_fraction(packet_loss=0.0) == 1.0
    assert _fresh_message_fraction(packet_loss=0.3) == pytest.approx(0.7, abs=0.02)


def test_packet_loss_grows_with_distance():
    # P(d) = 0.8 (d / 40)^2: agents 10 m apart (P = 0.05) vs 30 m apart (P = 0.45)
    loss = dict(packet_loss=0.8, packet_loss_distance=40.0, packet_loss_exponent=2.0, n_agents=2)
    near = _fresh_message_fraction([[0.0, 0.0], [10.0, 0.0]], **loss)
    far = _fresh_message_fraction([[0.0, 0.0], [30.0, 0.0]], **loss)
    assert near == pytest.approx(0.95, abs=0.03)
    assert far == pytest.approx(0.55, abs=0.05)


def test_outages_silence_radios():
    quiet = _fresh_message_fraction(outage_rate=0.0)
    noisy = _fresh_message_fraction(outage_rate=0.2, outage_duration=2.0)
    # each radio is silent about rate*duration / (1 + rate*duration) = 29 % of the time
    assert quiet == 1.0
    assert noisy == pytest.approx(1 - 0.4 / 1.4, abs=0.08)


def test_jitter_spreads_message_ages():
    cfg = flockenv.make_config("flocking", comm_delay=0.5, comm_jitter=0.3,
                               noise_sigma=0.0, gps_sigma=0.0, max_seconds=100)
    core = BatchedFlock(cfg, batch_size=10)
    core.reset(range(10))
    ages = []
    for _ in range(30):
        obs = core.step(np.zeros((10, 10, 2))).obs
        m = obs[..., core.layout["neighbor_mask"]] > 0
        ages.append(obs[..., core.layout["neighbor_age"]][m])
    ages = np.concatenate(ages)
    assert ages.min() >= 0.2 - 1e-9 and ages.max() <= 0.8 + 0.2 + 1e-9
    assert len(np.unique(np.round(ages, 6))) >= 3


def test_head_on_pass_counts_one_collision_event_and_its_duration():
    # two copters 20 m apart fly through each other at 2 m/s each (4 m/s closing)
    env = flockenv.parallel_env(n_agents=2, tau_ctrl=1e-2, a_max=1e6, max_seconds=10, **QUIET)
    v = np.array([[2.0, 0.0], [-2.0, 0.0]])
    env.reset(seed=0, options={"positions": [[-10.0, 0.0], [10.0, 0.0]], "velocities": v})
    events = in_time = 0.0
    for _ in range(50):
        _, _, _, _, infos = env.step({"drone_0": v[0] / 6, "drone_1": v[1] / 6})
        events += infos["drone_0"]["collisions"]
        in_time += infos["drone_0"]["collision_time"]
    assert events == 1
    # within 3 m over a closing distance of 6 m at 4 m/s: 1.5 s
    assert in_time == pytest.approx(1.5, abs=1e-3)
    assert infos["drone_0"]["episode"]["collision_events"] == 1


def test_leader_target_is_seen_through_the_radio():
    env = flockenv.parallel_env("tracking", target_kind="leader", comm_jitter=0.0,
                                gps_sigma=0.0, gps_vel_sigma=0.0, max_seconds=10)
    env.reset(seed=0)
    lay, ps = env.obs_layout, env.config.obs.obs_pos_scale
    leader = env.core.state.pos[0, -1].copy()
    assert env.core.sim.M == env.config.n_agents + 1
    for _ in range(10):
        obs, *_ = env.step({a: np.zeros(2) for a in env.agents})
    o = obs["drone_3"]
    assert o[lay["target_mask"]][0] == 1.0
    st = env.core.state
    seen = o[lay["target"]] * ps + st.fix_pos[0, 3]
    sim = env.core.sim
    np.testing.assert_allclose(seen, sim.message(st, 0, 3, sim.M - 1)[0], atol=1e-4)
    assert not np.allclose(st.pos[0, -1], leader)  # the leader flies its path


def test_moving_target_is_known_exactly():
    env = flockenv.parallel_env("tracking", gps_sigma=0.0, gps_vel_sigma=0.0, max_seconds=30)
    env.reset(seed=0)
    for _ in range(75):  # 15 s at 2 m/s along the first edge from (-30, -20)
        obs, *_ = env.step({a: np.zeros(2) for a in env.agents})
    o, lay = obs["drone_0"], env.obs_layout
    target = o[lay["target"]] * 25.0 + env.core.state.fix_pos[0, 0]
    np.testing.assert_allclose(target, [0.0, -20.0], atol=1e-4)
    np.testing.assert_allclose(o[lay["target_velocity"]] * 6.0, [2.0, 0.0], atol=1e-5)


def test_obstacle_is_observed_where_it_is():
    env = flockenv.parallel_env(n_agents=2, obstacle_circles=(((30.0, 0.0), 5.0),),
                                obstacle_polygons=(((-40.0, -5.0), (-30.0, -5.0), (-30.0, 5.0)),),
                                max_seconds=2, **QUIET)
    env.reset(seed=0, options={"positions": [[10.0, 0.0], [-20.0, 0.0]]})
    obs, *_ = env.step({a: np.zeros(2) for a in env.agents})
    lay, ps = env.obs_layout, env.config.obs.obs_pos_scale
    np.testing.assert_allclose(obs["drone_0"][lay["obstacle"]] * ps, [15.0, 0.0], atol=1e-4)
    assert obs["drone_0"][lay["obstacle_distance"]][0] * ps == pytest.approx(15.0, abs=1e-4)
    np.testing.assert_allclose(obs["drone_1"][lay["obstacle"]] * ps, [-10.0, 0.0], atol=1e-4)


@pytest.mark.parametrize("name, kw", [
    ("flocking", {}), ("fig5", {}), ("fig6-ring", {}), ("tracking", {}), ("ring-arena", {}),
    ("flocking", dict(n_neighbors=0, arena_shape="none")),
    ("flocking", dict(obstacle_circles=(((30.0, 0.0), 5.0),), fault_lost_fraction=0.3,
                      fault_lost_at=0.4, comm_range=15.0))])
def test_observation_writes_every_entry(name, kw):
    """What is observed does not depend on what the buffer held before."""
    core = BatchedFlock(flockenv.make_config(name, **kw), batch_size=2)
    core.reset([0, 1])
    for _ in range(4):
        core.step(np.zeros((2, core.N, 2)))
    shape = (2, core.N, core.obs_dim)
    filled = [core.observer(core.state, core.episode, out=np.full(shape, v, np.float32))
              for v in (np.nan, 0.0, 7.0)]
    assert np.isfinite(filled[0]).all()
    for o in filled[1:] + [core.observe()]:
        np.testing.assert_array_equal(o, filled[0])


def test_step_infos_match_the_metrics_of_the_true_state():
    from flockenv import metrics

    env = flockenv.parallel_env(max_seconds=10)
    env.reset(seed=4)
    rng = np.random.default_rng(0)
    for _ in range(20):
        *_, infos = env.step({a: rng.uniform(-1, 1, 2) for a in env.agents})
    x, v = env.core.state.pos[0], env.core.state.vel[0]
    info = infos["drone_0"]
    assert info["phi"] == pytest.approx(float(metrics.velocity_correlation(v)))
    assert info["nn_mean"] == pytest.approx(float(metrics.nearest_neighbor_stats(x)[0]))
    assert info["in_collision"] == int(metrics.count_collisions(x, 3.0))
    assert info["mean_speed"] == pytest.approx(float(metrics.mean_speed(v)))


@pytest.mark.parametrize("comm_rate, gps_rate", [(10.0, 5.0), (20.0, 5.0), (5.0, 10.0)])
def test_a_fix_broadcast_again_is_read_from_its_first_broadcast(comm_rate, gps_rate):
    """Between GPS updates the radio sends the same fix again: the ring keeps one copy."""
    cfg = flockenv.make_config("flocking", comm_rate=comm_rate, gps_rate=gps_rate)
    core = BatchedFlock(cfg, batch_size=2)
    core.reset([0, 1])
    copies = int(math.ceil(comm_rate / gps_rate))
    for _ in range(12):
        core.step(np.zeros((2, 10, 2)))
        st = core.state
        src = st.ring_src
        np.testing.assert_array_equal(st.ring_time, np.take_along_axis(st.ring_time, src, 0))
        first = np.take_along_axis(src, src, 0)
        np.testing.assert_array_equal(first, src)  # a first broadcast points to itself
    again = (src != np.arange(core.sim.ring_slots)[:, None]).mean()
    assert again == pytest.approx(1 - 1 / copies, abs=1 / core.sim.ring_slots)
    # the copy a merge reads is the fix as it was sent
    for b in range(2):
        for i, j in ((0, 1), (4, 9)):
            pos, vel, tm = core.sim.message(st, b, i, j)
            s = np.flatnonzero(st.ring_time[:, b] == tm)[0]
            np.testing.assert_array_equal(pos, st.ring_pos[src[s, b], b, j])
            np.testing.assert_array_equal(vel, st.ring_vel[src[s, b], b, j])


@pytest.mark.parametrize("kept", ["per pair", "in lists"])
def test_a_message_never_arrives_before_it_is_sent(kept, monkeypatch):
    if kept == "in lists":
        monkeypatch.setattr(kernels, "PAIRS_MAX", 0)
    cfg = flockenv.make_config("flocking", comm_delay=0.0, comm_jitter=0.3, comm_rate=5.0,
                               noise_sigma=0.0, max_seconds=20, packet_loss=0.3)
    core = BatchedFlock(cfg, batch_size=5)
    assert core.sim.pairwise == (kept == "per pair")
    core.reset(range(5))
    for _ in range(20):
        core.step(np.zeros((5, 10, 2)))
        st = core.state
        if kept == "per pair":
            # the merge just run took in (and cleared) what was due, nothing else is past due
            k = st.tick[0] // core.sim.ticks_per_decision
            assert np.all(st.pair_due[:, k % core.sim.due_slots] == -1)
            assert (st.pair_due >= 0).any()
        else:
            # no merge before the one at or after the sending takes anything in ...
            live = st.ring_last >= 0
            assert np.all(st.ring_first[live] >= st.ring_k0[live])
            # ... and by its last merge a broadcast's every list is taken in whole
            for s, b in zip(*np.nonzero(live)):
                g = st.ring_last[s, b] - st.ring_k0[s, b]
                np.testing.assert_array_equal(st.ring_upto[s, b, :, g], st.ring_count[s, b])
                assert np.all(np.diff(st.ring_upto[s, b], axis=-1) >= 0)
        age = core.observe()[..., core.layout["neighbor_age"]]
        assert age.min() >= 0.0
