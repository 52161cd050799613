"""The paper's law, term by term against hand-computed values, and as a flock."""

import math

import numpy as np
import pytest

import flockenv.baselines as baselines
import flockenv
from flockenv.baselines import VasarhelyiPolicy, circle_packing_radius, make_policy, transfer
from flockenv.rollout import rollout

PS, VMAX = 25.0, 6.0  # default obs_pos_scale and v_max
#: The constants the term-by-term checks are computed by hand with (the defaults come from
#: the stability rule and put the walls' margin inside: tested below on their own).
EQ = dict(r1_frac=0.3, r2_frac=0.3, wall_margin=0.0, d_wall=10.0)


def obs_for(policy, v=(0.0, 0.0), neighbors=(), target=None, wall=None):
    """One observation row built by hand: neighbours are (rel_pos, rel_vel) pairs."""
    lay, K = policy.layout, policy.K
    o = np.zeros(policy.obs_dim)
    o[lay["own_velocity"]] = np.asarray(v) / VMAX
    if target is not None:
        o[lay["target"]] = np.asarray(target) / PS
    if "wall" in lay:
        vec, sd = wall if wall is not None else ((0.0, 100.0), 100.0)  # well inside
        o[lay["wall"]] = np.asarray(vec) / PS
        o[lay["wall_distance"]] = sd / PS
    rel = np.zeros((K, 2))
    rv = np.zeros((K, 2))
    for k, (p, u) in enumerate(neighbors):
        rel[k], rv[k] = p, u
        o[lay["neighbor_mask"].start + k] = 1.0
    o[lay["neighbor_rel_pos"]] = rel.ravel() / PS
    o[lay["neighbor_rel_vel"]] = rv.ravel() / VMAX
    return o


def v_des(policy, **kw):
    return policy.desired_velocity(obs_for(policy, **kw)[None])[0]


@pytest.fixture
def spp():
    """Flocking law with v_flock = 2 m/s, r0 = 10 m, D = 1, C = 20, r1 = r2 = 3 m."""
    return VasarhelyiPolicy(flockenv.make_config("flocking"), **EQ)


def test_transfer_function_eq5():
    assert transfer(3.0, 5.0, 10.0) == 0.0
    assert transfer(5.0, 5.0, 10.0) == 0.0
    assert transfer(10.0, 5.0, 10.0) == pytest.approx(0.5)
    assert transfer(15.0, 5.0, 10.0) == pytest.approx(1.0)
    assert transfer(100.0, 5.0, 10.0) == 1.0
    assert transfer(5.0 + 10.0 / 3, 5.0, 10.0) == pytest.approx((math.sin(math.pi / 3 - math.pi / 2) + 1) / 2)


def test_circle_packing_radius():
    assert circle_packing_radius(1) == 1.0
    assert circle_packing_radius(2) == 2.0
    assert circle_packing_radius(3) == pytest.approx(1 + 2 / math.sqrt(3), abs=1e-4)
    assert circle_packing_radius(7) == 3.0
    values = [circle_packing_radius(n) for n in range(1, 200)]
    assert all(b >= a for a, b in zip(values, values[1:]))
    with pytest.raises(ValueError, match="n must be"):
        circle_packing_radius(0)


def test_alone_the_copter_flies_at_v_flock_eq3(spp):
    np.testing.assert_allclose(v_des(spp, v=(0.5, 0.0)), [2.0, 0.0])
    np.testing.assert_allclose(v_des(spp, v=(0.0, 0.0)), [0.0, 0.0])  # no heading, no push


@pytest.mark.parametrize("dist, push", [(5.0, 3.0), (8.0, 2.0), (9.5, 0.5), (12.0, 0.0)])
def test_pair_repulsion_is_a_capped_half_spring_eq1(spp, dist, push):
    # neighbour straight ahead at rest relative to us: repulsion D min(r1, r0 - d) backwards
    out = v_des(spp, v=(1.0, 0.0), neighbors=[((dist, 0.0), (0.0, 0.0))])
    np.testing.assert_allclose(out, [2.0 - push, 0.0], atol=1e-12)


@pytest.mark.parametrize("dist, denom", [(1.0, 3.0), (10.0, 3.0), (12.0, 5.0), (20.0, 13.0)])
def test_viscous_friction_eq2(spp, dist, denom):
    # neighbour behind on the x axis, moving sideways relative to us at 1 m/s
    out = v_des(spp, v=(1.0, 0.0), neighbors=[((-dist, 0.0), (0.0, 1.0))])
    rep = max(0.0, min(3.0, 10.0 - dist))
    np.testing.assert_allclose(out, [2.0 + rep, 20.0 / denom ** 2], atol=1e-12)


def test_friction_off_removes_alignment(spp):
    free = VasarhelyiPolicy(flockenv.make_config("flocking"), C_frict=0.0)
    out = v_des(free, v=(1.0, 0.0), neighbors=[((-20.0, 0.0), (0.0, 1.0))])
    np.testing.assert_allclose(out, [2.0, 0.0])


def test_wall_pulls_back_only_outside_eq4(spp):
    # 5 m outside the east wall moving east at 1 m/s: the nearest wall point is 5 m west
    out = v_des(spp, v=(1.0, 0.0), wall=((-5.0, 0.0), -5.0))
    f = 0.5  # transfer(5, 0, d_wall = 10)
    np.testing.assert_allclose(out, [2.0 + 2.0 * f * (2.0 * -1.0 - 1.0), 0.0])
    inside = v_des(spp, v=(1.0, 0.0), wall=((5.0, 0.0), 5.0))  # 5 m inside
    np.testing.assert_allclose(inside, [2.0, 0.0])


def test_ring_arena_inner_wall_pushes_outwards():
    pol = VasarhelyiPolicy(flockenv.make_config("ring-arena"), **EQ)
    # 4 m inside the hole (radius 15) at (11, 0): the nearest wall point is 4 m east
    out = v_des(pol, v=(0.0, 1.0), wall=((4.0, 0.0), -4.0))
    f = float(transfer(4.0, 0.0, 10.0))
    np.testing.assert_allclose(out, [2.0 * f * 2.0, 2.0 - 2.0 * f * 1.0])


def test_obstacle_repels_within_its_margin():
    pol = VasarhelyiPolicy(flockenv.make_config("flocking", obstacle_circles=(((0.0, 0.0), 5.0),)), **EQ)
    o = obs_for(pol, v=(1.0, 0.0))
    lay = pol.layout
    o[lay["obstacle"]] = np.array([2.5, 0.0]) / PS          # obstacle surface 2.5 m east
    o[lay["obstacle_distance"]] = 2.5 / PS
    out = pol.desired_velocity(o[None])[0]
    f = float(transfer(5.0 - 2.5, 0.0, 10.0))
    np.testing.assert_allclose(out, [2.0 + 2.0 * f * (2.0 * -1.0 - 1.0), 0.0])


def test_walls_act_from_their_margin_inside():
    pol = VasarhelyiPolicy(flockenv.make_config("flocking"))  # wall_margin 5 m, d_wall 5 m
    assert (pol.params.wall_margin, pol.params.d_wall) == (5.0, 5.0)
    f = float(transfer(5.0 - 2.5, 0.0, 5.0))
    inside = v_des(pol, v=(1.0, 0.0), wall=((2.5, 0.0), 2.5))  # 2.5 m inside the east wall
    np.testing.assert_allclose(inside, [2.0 + 2.0 * f * (2.0 * -1.0 - 1.0), 0.0])
    np.testing.assert_allclose(v_des(pol, v=(1.0, 0.0), wall=((6.0, 0.0), 6.0)), [2.0, 0.0])


@pytest.fixture
def grid():
    """Tracking law: v0 = 3 m/s, slope 0.4 1/s -> d = 7.5 m, N = 10, r0 = 10 m."""
    return VasarhelyiPolicy(flockenv.make_config("tracking"))


@pytest.mark.parametrize("dist, speed", [(20.0, 3.0), (3.75, 1.5), (0.0, 0.0)])
def test_target_tracking_eq8(grid, dist, speed):
    out = v_des(grid, v=(0.3, 0.3), target=(dist, 0.0))
    np.testing.assert_allclose(out, [speed, 0.0], atol=1e-12)


def test_grid_pulls_in_beyond_packing_radius_eq7(grid):
    R = 10.0 / 2 * circle_packing_radius(10) - 10.0 / 2      # 14.07 m
    # one neighbour 2 (R + 3.75) m away: the COM is R + 3.75 m away, half way up f
    far = 2 * (R + 3.75)
    out = v_des(grid, neighbors=[((far, 0.0), (0.0, 0.0))], target=(far / 2, 0.0))
    np.testing.assert_allclose(out, [3.0 * 0.5, 0.0], atol=1e-9)   # v_shp; v_trg = 0
    near = v_des(grid, neighbors=[((2 * R - 1.0, 0.0), (0.0, 0.0))], target=(R - 0.5, 0.0))
    np.testing.assert_allclose(near, [0.0, 0.0], atol=1e-9)        # inside R: no pull


def test_track_velocity_is_capped_at_v0_eq6(grid):
    # target and shape both pull at full strength in perpendicular directions
    R = 10.0 / 2 * circle_packing_radius(10) - 10.0 / 2
    out = v_des(grid, neighbors=[((0.0, 2 * (R + 20)), (0.0, 0.0))], target=(100.0, R + 20))
    assert np.linalg.norm(out) == pytest.approx(3.0)


def test_ring_point_lies_on_the_bisectrix():
    cfg = flockenv.make_config("tracking", n_agents=4, formation="ring")
    pol = VasarhelyiPolicy(cfg)
    radius = 10.0 / (2 * math.sin(math.pi / 4))
    # around the COM (0, 5) of all four: own angle -90 deg, neighbours at 0, 90 and 180 deg
    rel = np.array([[5.0, 5.0], [0.0, 10.0], [-5.0, 5.0]])
    o = obs_for(pol, neighbors=[(r, (0.0, 0.0)) for r in rel])
    mask = np.ones((1, 3), bool)
    com = rel.sum(0)[None] / 4
    x_shp, tangent = pol._ring(rel[None], mask, com, np.array([10.0]), np.zeros((1, 2)), np.zeros((1, 3, 2)))
    # angular neighbours at 0 deg and 180 deg: the bisectrix through own side is -90 deg
    np.testing.assert_allclose(x_shp[0], com[0] + [0.0, -radius], atol=1e-9)
    assert o.shape == (pol.obs_dim,)


def test_line_point_between_neighbours_or_at_the_end():
    cfg = flockenv.make_config("tracking", n_agents=3, formation="line")
    pol = VasarhelyiPolicy(cfg)
    mask = np.ones((1, 2), bool)
    # middle agent: neighbours at -8 and +12 on the x axis -> midway point (2, 0)
    rel = np.array([[[-8.0, 0.0], [12.0, 0.0]]])
    com = rel.sum(1) / 3
    np.testing.assert_allclose(pol._line(rel, mask, com, np.array([10.0]))[0], [2.0, 0.0], atol=1e-9)
    # end agent: both neighbours on one side -> the near end, (N-1) r0 / 2 = 10 m from the COM
    rel = np.array([[[10.0, 0.0], [20.0, 0.0]]])
    com = rel.sum(1) / 3
    np.testing.assert_allclose(pol._line(rel, mask, com, np.array([10.0]))[0], com[0] - [10.0, 0.0],
                               atol=1e-9)


def test_final_speed_is_capped(spp):
    crowd = [((0.5, 0.0), (6.0, 6.0))] * 5
    out = v_des(spp, v=(6.0, 0.0), neighbors=crowd)
    assert np.linalg.norm(out) == pytest.approx(6.0)
    capped = VasarhelyiPolicy(flockenv.make_config("flocking"), v_limit=3.0)
    assert np.linalg.norm(v_des(capped, v=(6.0, 0.0), neighbors=crowd)) == pytest.approx(3.0)


def test_r0_follows_the_observed_schedule():
    cfg = flockenv.make_config("tracking", r0_schedule=((10.0, 20.0),))
    pol = VasarhelyiPolicy(cfg)
    o = obs_for(pol, v=(0.0, 0.0), neighbors=[((15.0, 0.0), (0.0, 0.0))], target=(7.5, 0.0))
    o[pol.layout["r0"]] = 20.0 / PS  # r0 = 20: a neighbour at 15 m now repels with min(6, 5)
    out = pol.desired_velocity(o[None])[0]
    np.testing.assert_allclose(out, [-5.0, 0.0], atol=1e-9)


def test_act_matches_act_batch_and_rejects_bad_shapes(spp):
    env = flockenv.parallel_env("flocking")
    obs, _ = env.reset(seed=0)
    pol = VasarhelyiPolicy(env)
    acts = pol.act(obs)
    batch = pol.act_batch(np.stack([obs[a] for a in env.agents]))
    for i, a in enumerate(env.agents):
        np.testing.assert_array_equal(acts[a], batch[i])
        assert env.action_space(a).shape == acts[a].shape
    with pytest.raises(ValueError, match=r"obs must have shape \(M, 63\)"):
        pol.act_batch(np.zeros((3, 5)))


def test_params_are_validated():
    with pytest.raises(ValueError, match="C_frict"):
        VasarhelyiPolicy(flockenv.make_config("flocking"), C_frict=-1.0)
    with pytest.raises(ValueError, match="tau"):
        VasarhelyiPolicy(flockenv.make_config("flocking"), tau=0.0)
    with pytest.raises(TypeError):
        VasarhelyiPolicy(flockenv.make_config("flocking"), not_a_param=1.0)


def test_registry_and_simple_policies():
    env = flockenv.parallel_env("flocking")
    obs, _ = env.reset(seed=0)
    assert set(baselines.POLICIES) == {"vasarhelyi", "vasarhelyi2018", "random", "zero"}
    assert isinstance(make_policy("vasarhelyi", env), VasarhelyiPolicy)
    zero = make_policy("zero", env).act(obs)
    assert all(np.array_equal(a, np.zeros(2)) for a in zero.values())
    r1 = make_policy("random", env, seed=3).act(obs)
    r2 = make_policy("random", env, seed=3).act(obs)
    assert all(np.array_equal(r1[a], r2[a]) and np.all(np.abs(r1[a]) <= 1) for a in r1)
    with pytest.raises(ValueError, match="did you mean 'vasarhelyi'"):
        make_policy("vasarheli", env)


# --------------------------------------------------------------- flocks
def _fly(seconds, seeds=range(5), policy_kw=None, **overrides):
    cfg = flockenv.make_config("flocking", max_seconds=seconds, **overrides)
    return rollout(cfg, VasarhelyiPolicy(cfg, **(policy_kw or {})), seeds)


def test_noise_and_delay_free_flock_is_ordered_and_safe():
    res = _fly(120, noise_sigma=0.0, gps_sigma=0.0, gps_vel_sigma=0.0, comm_delay=0.0,
               comm_jitter=0.0, ctrl_latency=0.0)
    settled = res.metrics["phi"][res.times > 30.0]            # after the transient
    assert settled.mean(axis=0).min() >= 0.95                 # every seed
    assert all(s["collision_events"] == 0 for s in res.summaries)


def test_realistic_flock_at_r0_10_never_collides_in_5_minutes():
    # default GPS error, noise, 0.4 +- 0.2 s radio delay and the copter's 1.5 s lag
    res = _fly(300)
    assert [s["collision_events"] for s in res.summaries] == [0] * 5
    assert np.mean([s["phi_mean"] for s in res.summaries]) > 0.6


def test_friction_is_what_holds_a_delayed_flock_together():
    with_friction = _fly(200, comm_delay=1.0)
    without = _fly(200, comm_delay=1.0, policy_kw={"C_frict": 0.0})
    phi_with = np.mean([s["phi_mean"] for s in with_friction.summaries])
    phi_without = np.mean([s["phi_mean"] for s in without.summaries])
    nn_with = np.mean([s["nn_mean"] for s in with_friction.summaries])
    nn_without = np.mean([s["nn_mean"] for s in without.summaries])
    assert phi_with > phi_without + 0.5
    assert nn_without > 1.5 * nn_with   # the flock falls apart into loose groups


# --- the law is stable where it flies -----------------------------------------------------


def _pair_response(name, law, seconds=40.0, kick=0.3):
    """Two copters of preset ``name``'s timing (decisions, reaction time, radio delay) and
    its law, at rest relative to each other at the law's r1, one of them kicked sideways by
    ``kick`` m/s: their relative velocity across the line between them, every decision."""
    from flockenv.engine import BatchedFlock

    base = flockenv.make_config(name)
    v = base.task.v_flock
    cfg = base.replace(n_agents=2, arena_shape="none", target_kind="none", formation="none",
                       noise_sigma=0.0, gps_sigma=0.0, gps_vel_sigma=0.0, comm_jitter=0.0,
                       outage_rate=0.0, r0_schedule=(), max_seconds=seconds, w_target=0.0)
    pol = VasarhelyiPolicy(cfg, **law)
    r0 = cfg.task.r0
    r1 = pol.params.r1_frac * r0 if pol.params.r1_frac else max(pol.params.r1_min_frac * r0,
                                                                pol.r1_stable)
    core = BatchedFlock(cfg)
    obs = core.reset([0], pos=np.array([[[0.0, 0.0], [r1, 0.0]]]),
                     vel=np.array([[[v, 0.0], [v, kick]]]))
    across = []
    for _ in range(cfg.n_steps):
        a = pol.act_batch(obs.reshape(2, -1)).reshape(1, 2, 2)
        obs = core.step(a).obs
        x, u = core.state.pos[0, :2], core.state.vel[0, :2]
        e = (x[1] - x[0]) / np.linalg.norm(x[1] - x[0])
        rel = u[1] - u[0]
        across.append(rel[0] * -e[1] + rel[1] * e[0])
    return np.array(across)


def _oscillates(across, kick) -> bool:
    """The pair does not settle: after the first swing (the delayed loop's response to the
    kick: in self-propelled flight one overshoot, since the kicked copter keeps its new
    heading until its neighbour's delayed messages turn it back), a swing is not smaller
    than 0.8 times the one before, or the motion has not died away by the end."""
    big = across[np.abs(across) > 0.02 * kick]
    cuts = np.flatnonzero(np.diff(np.sign(big)) != 0) + 1
    peaks = [np.abs(seg).max() for seg in np.split(big, cuts) if seg.size]
    growing = any(b > 0.8 * a for a, b in zip(peaks[1:], peaks[2:]))
    return bool(growing or abs(across[-1]) > 0.3 * kick)


PRESET_LAWS = [("flocking", {}), ("ring-arena", {}), ("tracking", {}), ("predator", {}),
               ("fig5", "formation"), ("fig6-ring", "formation"), ("fig6-line", "formation"),
               ("fig7", {}), ("fig8", "fig8")]


@pytest.mark.parametrize("name, law", PRESET_LAWS, ids=[n for n, _ in PRESET_LAWS])
def test_two_copters_near_r1_do_not_start_to_oscillate(name, law):
    from flockenv.app.reproduce import LAW_SETS

    law = LAW_SETS[law] if isinstance(law, str) else law
    across = _pair_response(name, law)
    assert not _oscillates(across, 0.3), f"{name}: across-velocity {np.round(across[::5], 3)}"


def test_the_fixed_r1_of_0_3_r0_did_oscillate_in_fig8():
    """The check sees an oscillation: fig8's C = 30 with r1 = r2 = 0.3 r0 flips a pair's
    relative velocity every decision (per-decision factor -1.07)."""
    from flockenv.app.reproduce import LAW_SETS

    across = _pair_response("fig8", {**LAW_SETS["fig8"], "r1_frac": 0.3, "r2_frac": 0.3})
    assert _oscillates(across, 0.3)


@pytest.mark.parametrize("scenario, overrides, params", [
    ("flocking", {}, {}),
    ("fig8", {}, {}),
    ("ring-arena", {}, dict(v_shill=1.5, r1_frac=0.4)),
    ("predator", {}, {}),
    ("flocking", dict(obstacle_circles=(((10.0, 0.0), 5.0),), obs_contract=True), {}),
    ("flocking", dict(dim=3), dict(r2_frac=0.5)),
    ("flocking", dict(v_flock_range=(1.0, 3.0), r0_range=(8.0, 12.0)), {}),
])
def test_the_compiled_law_gives_the_bits_of_its_numpy_source(scenario, overrides, params):
    # Without tracking the law runs as one compiled pass (law_kernels.flocking_law); it
    # must give what desired_velocity gives, bit for bit, on flown observations and on
    # observations pushed off them (walls crossed, neighbours inside r1, zero speeds).
    cfg = flockenv.make_config(scenario, **overrides)
    from flockenv.engine import BatchedFlock
    from flockenv.baselines.law_kernels import flocking_law

    core = BatchedFlock(cfg, 2)
    obs = core.reset([0, 1])
    policy = VasarhelyiPolicy(cfg, **params)
    assert policy._compiled is not None
    rng = np.random.default_rng(0)
    for _ in range(15):
        flat = obs.reshape(-1, obs.shape[-1])
        pushed = flat + rng.normal(0.0, 0.3, flat.shape).astype(flat.dtype)
        pushed[::3, policy.layout["own_velocity"]] = 0.0
        for o in (flat, pushed, pushed.astype(np.float64)):
            assert np.array_equal(flocking_law(o, *policy._compiled), policy.desired_velocity(o))
        assert np.array_equal(policy.act_batch(flat), policy.desired_velocity(flat) / cfg.physics.v_max)
        obs = core.step(policy.act_batch(flat).reshape(2, cfg.n_agents, -1)).obs


def test_the_law_with_tracking_stays_in_numpy():
    assert VasarhelyiPolicy(flockenv.make_config("fig5"))._compiled is None
