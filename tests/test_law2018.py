"""The 2018 optimized flocking law, term by term against hand-computed values, and as a flock."""

import math

import numpy as np
import pytest

import flockenv
from flockenv.baselines import (POLICIES, Vasarhelyi2018Params, Vasarhelyi2018Policy, braking_curve,
                                make_policy)
from flockenv.baselines.law2018_kernels import law2018
from flockenv.engine import BatchedFlock
from flockenv.rollout import rollout

PS, VMAX, VFLOCK = 25.0, 6.0, 2.0  # default obs_pos_scale, v_max and flocking's v_flock


def obs_for(policy, v=(0.0, 0.0), neighbors=(), wall=None, obstacle=None):
    """One observation row built by hand: neighbours are (rel_pos, rel_vel) pairs in m and
    m/s; ``wall`` / ``obstacle`` are (vector to the nearest point, signed distance)."""
    lay, K = policy.layout, policy.K
    o = np.zeros(policy.obs_dim)
    o[lay["own_velocity"]] = np.asarray(v) / VMAX
    if "v_flock" in lay:
        o[lay["v_flock"]] = VFLOCK / VMAX
    for name, value, far in (("wall", wall, ((0.0, 100.0), 100.0)),
                             ("obstacle", obstacle, ((0.0, 100.0), 100.0))):
        if name in lay:
            vec, sd = value if value is not None else far
            o[lay[name]] = np.asarray(vec) / PS
            o[lay[f"{name}_distance"]] = sd / PS
            if f"{name}_mask" in lay:
                o[lay[f"{name}_mask"]] = 1.0
    rel, rv = np.zeros((K, 2)), np.zeros((K, 2))
    for k, (p, u) in enumerate(neighbors):
        rel[k], rv[k] = p, u
        o[lay["neighbor_mask"].start + k] = 1.0
    o[lay["neighbor_rel_pos"]] = rel.ravel() / PS
    o[lay["neighbor_rel_vel"]] = rv.ravel() / VMAX
    return o


def v_des(policy, **kw):
    """The desired velocity (m/s) of one hand-built observation, through ``act_batch``."""
    return policy.act_batch(obs_for(policy, **kw)[None])[0] * VMAX


def law(arena_shape="none", **params):
    return Vasarhelyi2018Policy(flockenv.make_config("flocking", arena_shape=arena_shape), **params)


# --------------------------------------------------------------- the braking curve
def test_braking_curve_has_three_pieces_and_is_continuous():
    a, p = 4.0, 2.0                                   # a / p = 2 m/s, reached at r = a / p^2 = 1 m
    assert braking_curve(-1.0, a, p) == 0.0
    assert braking_curve(0.0, a, p) == 0.0
    assert braking_curve(0.2, a, p) == pytest.approx(0.4)               # r p
    assert braking_curve(2.0, a, p) == pytest.approx(math.sqrt(12.0))   # sqrt(2 a r - a^2/p^2)
    assert braking_curve(1.0 - 1e-9, a, p) == pytest.approx(2.0, abs=1e-8)
    assert braking_curve(1.0 + 1e-9, a, p) == pytest.approx(2.0, abs=1e-8)
    r = np.linspace(-2.0, 50.0, 2001)
    d = braking_curve(r, a, p)
    assert np.all(np.diff(d) >= 0) and np.max(np.abs(np.diff(d))) < 0.1   # rising, no jump


# --------------------------------------------------------------- terms
def test_alone_it_flies_at_v_flock_along_its_velocity():
    np.testing.assert_allclose(v_des(law(), v=(1.0, 0.0)), (VFLOCK, 0.0), atol=1e-12)
    np.testing.assert_allclose(v_des(law(), v=(0.0, -3.0)), (0.0, -VFLOCK), atol=1e-12)
    np.testing.assert_allclose(v_des(law(), v=(0.0, 0.0)), (0.0, 0.0), atol=1e-12)


@pytest.mark.parametrize("dist, push", [(10.0, 0.13 * (25.6 - 10.0)), (25.0, 0.13 * 0.6),
                                        (26.0, 0.0), (40.0, 0.0)])
def test_repulsion_is_linear_within_r0_rep(dist, push):
    got = v_des(law(), v=(VFLOCK, 0.0), neighbors=[((dist, 0.0), (0.0, 0.0))])
    np.testing.assert_allclose(got, (VFLOCK - push, 0.0), atol=1e-9)


def test_repulsion_sums_over_neighbours_away_from_each():
    got = v_des(law(), v=(VFLOCK, 0.0), neighbors=[((10.0, 0.0), (0.0, 0.0)),
                                                     ((0.0, -20.0), (0.0, 0.0))])
    np.testing.assert_allclose(got, (VFLOCK - 0.13 * 15.6, 0.13 * 5.6), atol=1e-9)


@pytest.mark.parametrize("rel_v, gain", [(0.5, 0.0), (0.63, 0.0), (2.0, 0.05 * (2.0 - 0.63))])
def test_alignment_acts_only_above_v_frict(rel_v, gain):
    # 30 m away: no repulsion; 30 - 85.3 < 0, so v_frictmax = v_frict = 0.63 m/s
    got = v_des(law(), v=(VFLOCK, 0.0), neighbors=[((30.0, 0.0), (0.0, rel_v))])
    np.testing.assert_allclose(got, (VFLOCK, gain), atol=1e-9)


def test_alignment_allows_the_braking_curve_beyond_r0_frict():
    # r - r0_frict = 10 m: D(10, 4.16, 3.2) = sqrt(2 * 4.16 * 10 - (4.16 / 3.2)^2) = 9.0283 m/s
    allowed = math.sqrt(83.2 - 1.3 ** 2)
    pol = law(r0_frict=20.0)
    slow = v_des(pol, v=(VFLOCK, 0.0), neighbors=[((30.0, 0.0), (0.0, 8.0))])
    np.testing.assert_allclose(slow, (VFLOCK, 0.0), atol=1e-9)
    fast = v_des(pol, v=(VFLOCK, 0.0), neighbors=[((30.0, 0.0), (0.0, -12.0))])
    np.testing.assert_allclose(fast, (VFLOCK, -0.05 * (12.0 - allowed)), atol=1e-9)
    # the linear piece: r - r0_frict = 0.1 m, D = 0.1 * 3.2 = 0.32 m/s above v_frict = 0
    near = v_des(law(r0_frict=29.9, v_frict=0.0), v=(VFLOCK, 0.0),
                 neighbors=[((30.0, 0.0), (0.0, 1.0))])
    np.testing.assert_allclose(near, (VFLOCK, 0.05 * (1.0 - 0.32)), atol=1e-9)


def test_alignment_pulls_towards_the_neighbours_velocity():
    got = v_des(law(C_frict=0.5), v=(VFLOCK, 0.0), neighbors=[((30.0, 0.0), (-2.0, 0.0))])
    np.testing.assert_allclose(got, (VFLOCK - 0.5 * (2.0 - 0.63), 0.0), atol=1e-9)


def test_a_wall_is_a_shill_agent_moving_inwards():
    pol = law("square", v_shill=2.0)
    # wall 1 m ahead: v_s = (-2, 0), |v_s - v| = 4, and the braking curve allows
    # D(1 - 0.3, 3.02, 3.55) = sqrt(2 3.02 0.7 - (3.02 / 3.55)^2) (its square-root piece)
    allowed = math.sqrt(2 * 3.02 * 0.7 - (3.02 / 3.55) ** 2)
    got = v_des(pol, v=(VFLOCK, 0.0), wall=((1.0, 0.0), 1.0))
    np.testing.assert_allclose(got, (VFLOCK - (4.0 - allowed), 0.0), atol=1e-9)
    # far inside, the braking curve allows the whole difference: no wall term
    np.testing.assert_allclose(v_des(pol, v=(VFLOCK, 0.0), wall=((30.0, 0.0), 30.0)),
                               (VFLOCK, 0.0), atol=1e-9)
    # 2 m outside (the wall point behind): D = 0, the whole difference v_s - v = (-4, 0)
    np.testing.assert_allclose(v_des(pol, v=(VFLOCK, 0.0), wall=((-2.0, 0.0), -2.0)),
                               (VFLOCK - 4.0, 0.0), atol=1e-9)


def test_an_obstacle_is_a_shill_agent_moving_outwards():
    cfg = flockenv.make_config("flocking", arena_shape="none",
                               obstacle_circles=(((0.0, 0.0), 10.0),))
    pol = Vasarhelyi2018Policy(cfg, v_shill=2.0)
    allowed = math.sqrt(2 * 3.02 * 0.7 - (3.02 / 3.55) ** 2)
    got = v_des(pol, v=(0.0, VFLOCK), obstacle=((0.0, 1.0), 1.0))     # 1 m before it
    np.testing.assert_allclose(got, (0.0, VFLOCK - (4.0 - allowed)), atol=1e-9)
    inside = v_des(pol, v=(0.0, VFLOCK), obstacle=((0.0, -1.0), -1.0))  # 1 m in: surface behind
    np.testing.assert_allclose(inside, (0.0, VFLOCK - 4.0), atol=1e-9)


def test_masked_walls_and_obstacles_do_not_act():
    pol = Vasarhelyi2018Policy(flockenv.make_config("flocking", obs_contract=True), v_shill=2.0)
    o = obs_for(pol, v=(VFLOCK, 0.0), wall=((1.0, 0.0), 1.0), obstacle=((1.0, 0.0), 1.0))
    for name in ("wall_mask", "obstacle_mask"):
        o[pol.layout[name]] = 0.0
    np.testing.assert_allclose(pol.act_batch(o[None])[0] * VMAX, (VFLOCK, 0.0), atol=1e-9)


def test_observed_v_flock_sets_the_self_propulsion():
    pol = Vasarhelyi2018Policy(flockenv.make_config("flocking", arena_shape="none",
                                                    obs_contract=True))
    o = obs_for(pol, v=(0.0, 1.0))
    o[pol.layout["v_flock"]] = 3.0 / VMAX
    np.testing.assert_allclose(pol.act_batch(o[None])[0] * VMAX, (0.0, 3.0), atol=1e-6)


def test_the_sum_is_capped_at_v_max_keeping_its_direction():
    got = v_des(law(p_rep=100.0), v=(0.0, VFLOCK), neighbors=[((-3.0, -4.0), (0.0, 0.0))])
    push = 100.0 * (25.6 - 5.0) * np.array([0.6, 0.8])
    want = (push + (0.0, VFLOCK)) / np.linalg.norm(push + (0.0, VFLOCK)) * VMAX
    np.testing.assert_allclose(got, want, atol=1e-9)
    assert np.linalg.norm(got) == pytest.approx(VMAX)


# --------------------------------------------------------------- what it sees
def test_it_sees_only_its_observation():
    cfg = flockenv.make_config("flocking", max_seconds=5)
    pol = Vasarhelyi2018Policy(cfg)
    rng = np.random.default_rng(0)
    obs = rng.normal(0.0, 0.5, (6, pol.obs_dim))
    obs[:, pol.layout["neighbor_mask"]] = rng.random((6, pol.K)) > 0.3
    first = pol.act_batch(obs)
    rollout(cfg, pol, [3, 4])                                  # fly it in between
    np.testing.assert_array_equal(pol.act_batch(obs), first)
    np.testing.assert_array_equal(Vasarhelyi2018Policy(cfg).act_batch(obs), first)
    # each row depends on its own observation only
    other = obs.copy()
    other[1:] = rng.normal(0.0, 0.5, (5, pol.obs_dim))
    np.testing.assert_array_equal(pol.act_batch(other)[0], first[0])
    np.testing.assert_array_equal(pol.act_batch(obs.astype(np.float32)),
                                  pol.act_batch(obs.astype(np.float32).astype(np.float64)))


def test_rejects_bad_observations():
    pol = law()
    with pytest.raises(ValueError, match="obs must have shape"):
        pol.act_batch(np.zeros((3, pol.obs_dim + 1)))
    with pytest.raises(ValueError, match="obs must have shape"):
        pol.act_batch(np.zeros(pol.obs_dim))


# --------------------------------------------------------------- parameters
@pytest.mark.parametrize("name, bad", [("r0_rep", 0.0), ("r0_rep", 2e3), ("p_rep", -0.1),
                                       ("r0_frict", -1.0), ("C_frict", 1.5), ("v_frict", -1.0),
                                       ("p_frict", 0.0), ("a_frict", 0.0), ("r0_shill", -0.5),
                                       ("v_shill", 1e4), ("p_shill", 0.0), ("a_shill", -3.0),
                                       ("p_rep", math.nan), ("a_shill", math.inf),
                                       ("C_frict", True), ("v_shill", "fast")])
def test_parameters_are_checked_by_name_with_their_range(name, bad):
    with pytest.raises(ValueError, match=rf"^{name} must be .*(in|number)"):
        Vasarhelyi2018Params(**{name: bad})
    with pytest.raises(ValueError, match=name):
        law(**{name: bad})


def test_defaults_are_the_recurring_set_and_every_range_holds_them():
    p = Vasarhelyi2018Params()
    assert (p.r0_rep, p.p_rep, p.r0_frict, p.C_frict, p.v_frict, p.p_frict, p.a_frict, p.r0_shill,
            p.v_shill, p.p_shill, p.a_shill) == (25.6, 0.13, 85.3, 0.05, 0.63, 3.2, 4.16, 0.3,
                                                 13.6, 3.55, 3.02)
    ranges = Vasarhelyi2018Params.ranges()
    assert len(ranges) == 11 and all(lo <= getattr(p, n) <= hi for n, (lo, hi) in ranges.items())


def test_unknown_parameters_and_configs_are_refused():
    with pytest.raises(ValueError, match="unknown parameter.*r0_repp"):
        law(r0_repp=3.0)
    with pytest.raises(ValueError, match="params must be a Vasarhelyi2018Params"):
        Vasarhelyi2018Policy(flockenv.make_config("flocking"), params={"p_rep": 1.0})
    with pytest.raises(ValueError, match="needs a flockenv env or FlockConfig"):
        Vasarhelyi2018Policy("flocking")


def test_it_is_a_built_in_policy():
    from flockenv.benchmark.policies import contender
    from flockenv.training.policy import load_policy

    cfg = flockenv.make_config("flocking")
    assert POLICIES["vasarhelyi2018"] is Vasarhelyi2018Policy
    assert isinstance(make_policy("vasarhelyi2018", cfg, C_frict=0.1), Vasarhelyi2018Policy)
    assert isinstance(load_policy("vasarhelyi2018", cfg), Vasarhelyi2018Policy)
    assert contender("vasarhelyi2018").label == "vasarhelyi2018"


# --------------------------------------------------------------- a flock
def test_a_real_flock_flies_near_v_flock_without_collisions():
    cfg = flockenv.make_config("flocking", max_seconds=60)
    res = rollout(cfg, Vasarhelyi2018Policy(cfg), range(3))
    # measured (seeds 0-2, 60 s): no collision, mean speed 1.80-1.85 m/s, nobody outside
    assert [s["collision_events"] for s in res.summaries] == [0, 0, 0]
    assert all(1.6 <= s["mean_speed"] <= 2.1 for s in res.summaries)
    assert all(s["outside_fraction"] == 0.0 for s in res.summaries)


# --------------------------------------------------------------- the compiled pass
#: configs of the equality tests: no walls, square and circular walls, obstacles (masked
#: in the observation's contract), dim 3, the ring-shaped arena, commanded speeds observed
KERNEL_CASES = [
    ("flocking", dict(arena_shape="none"), {}),
    ("flocking", dict(arena_shape="square"), dict(v_shill=2.0)),
    ("flocking", dict(arena_shape="circle", obstacle_circles=(((10.0, 0.0), 5.0),),
                      obs_contract=True), dict(C_frict=0.5, v_frict=0.0)),
    ("flocking", dict(dim=3, obstacle_circles=(((10.0, 0.0, 5.0), 5.0),)), dict(r0_frict=20.0)),
    ("ring-arena", {}, {}),
    ("flocking", dict(v_flock_range=(1.0, 3.0)), dict(p_frict=1.0, p_shill=1.0)),
]


def random_obs(policy, rng, rows=1000):
    """Rows with every term's branches in reach: neighbours at 0-130 m (some at 0 m, some
    at 1e-10 m, some unheard), relative speeds up to ~15 m/s (some 0), own velocities
    some 0, walls and obstacles from 10 m beyond their surface to 40 m before it, half of
    them within 1.5 m before it (some masked); the fields the law does not read are noise."""
    lay, K, D = policy.layout, policy.K, policy.dim
    o = rng.normal(0.0, 1.0, (rows, policy.obs_dim))
    unit = rng.normal(size=(rows, max(K, 1), D))
    unit /= np.linalg.norm(unit, axis=-1, keepdims=True)
    rel = unit[:, :K] * rng.uniform(0.0, 130.0, (rows, K, 1))
    rel[::7, :1] = 0.0
    rel[1::7, :1] = unit[1::7, :1] * 1e-10                # within the unit vector's 1e-9 m
    o[:, lay["neighbor_rel_pos"]] = rel.reshape(rows, -1) / PS
    o[:, lay["neighbor_rel_vel"]] *= 1.5
    o[::5, lay["neighbor_rel_vel"].start:lay["neighbor_rel_vel"].start + D] = 0.0
    o[:, lay["neighbor_mask"]] = rng.random((rows, K)) > 0.3
    o[:, lay["own_velocity"]] *= 0.5
    o[::4, lay["own_velocity"]] = 0.0
    for name in ("wall", "obstacle"):
        if name in lay:
            sd = rng.uniform(-10.0, 40.0, (rows, 1))
            sd[::2] = rng.uniform(0.0, 1.5, (rows // 2, 1))  # around the stopping point
            o[:, lay[name]] = unit[:, 0] * np.abs(sd) / PS
            o[:, lay[f"{name}_distance"]] = sd / PS
            if f"{name}_mask" in lay:
                o[:, lay[f"{name}_mask"]] = rng.random((rows, 1)) > 0.2
    if "v_flock" in lay:
        o[:, lay["v_flock"]] = rng.uniform(0.0, 0.6, (rows, 1))
    return o


def branches(policy, obs):
    """How many heard pairs (and wall or obstacle rows) of ``obs`` take each branch of the
    law's terms, from the observation read back in m and m/s."""
    p, lay, K, D = policy.params, policy.layout, policy.K, policy.dim
    heard = obs[:, lay["neighbor_mask"]] > 0.5
    r = np.linalg.norm(obs[:, lay["neighbor_rel_pos"]].reshape(-1, K, D) * PS, axis=-1)[heard]
    dv = np.linalg.norm(obs[:, lay["neighbor_rel_vel"]].reshape(-1, K, D) * VMAX, axis=-1)[heard]
    into = r - p.r0_frict
    allowed = np.maximum(p.v_frict, braking_curve(into, p.a_frict, p.p_frict))
    out = {"repulsion": r < p.r0_rep, "no repulsion": r >= p.r0_rep,
           "alignment": dv > allowed, "no alignment": dv <= allowed,
           "alignment braking linear": (into > 0) & (into * p.p_frict < p.a_frict / p.p_frict),
           "alignment braking root": into * p.p_frict >= p.a_frict / p.p_frict}
    for name in ("wall", "obstacle"):
        if name in lay:
            gap = obs[:, lay[f"{name}_distance"]][:, 0] * PS - p.r0_shill
            out[f"{name} beyond its stopping point"] = gap <= 0
            out[f"{name} braking linear"] = (gap > 0) & (gap * p.p_shill < p.a_shill / p.p_shill)
            out[f"{name} braking root"] = gap * p.p_shill >= p.a_shill / p.p_shill
    return {key: int(np.sum(hit)) for key, hit in out.items()}


@pytest.mark.parametrize("scenario, overrides, params", KERNEL_CASES)
def test_the_compiled_law_gives_the_bits_of_its_numpy_source(scenario, overrides, params):
    # act_batch runs the law as one compiled pass (law2018_kernels.law2018); it must give
    # what desired_velocity, the law's numpy source, gives, bit for bit, in both precisions
    pol = Vasarhelyi2018Policy(flockenv.make_config(scenario, **overrides), **params)
    obs = random_obs(pol, np.random.default_rng(0))
    hits = branches(pol, obs)
    assert min(hits.values()) >= 3, hits                 # every branch is exercised
    for o in (obs, obs.astype(np.float32)):
        assert np.array_equal(law2018(o, *pol._compiled), pol.desired_velocity(o))
        assert np.array_equal(pol.act_batch(o), pol.desired_velocity(o) / VMAX)


@pytest.mark.parametrize("scenario, overrides, params", KERNEL_CASES[1:])
def test_the_compiled_law_gives_the_bits_of_its_numpy_source_in_flight(scenario, overrides,
                                                                         params):
    # on the observations of real flights (float32, of BatchedFlock), flown by act_batch
    cfg = flockenv.make_config(scenario, **overrides)
    pol = Vasarhelyi2018Policy(cfg, **params)
    core = BatchedFlock(cfg, 2)
    obs = core.reset([0, 1])
    for _ in range(15):
        flat = obs.reshape(-1, obs.shape[-1])
        act = pol.act_batch(flat)
        assert np.array_equal(act, pol.desired_velocity(flat) / VMAX)
        obs = core.step(act.reshape(2, cfg.n_agents, -1)).obs
    assert flat[:, pol.layout["neighbor_mask"]].any()           # neighbours were heard
