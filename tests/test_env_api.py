"""PettingZoo API conformance and behaviour of flockenv.FlockEnv."""

import math
import re

import numpy as np
import pytest
from gymnasium import spaces
from pettingzoo.test import api_test, parallel_api_test

import flockenv
from flockenv.engine import STEP_METRICS, SUMMARY_METRICS

SCENARIOS = flockenv.list_scenarios()
SHORT = 4.0  # s: 20 decisions at the default dt_decision = 0.2 s

pytestmark = pytest.mark.filterwarnings(
    "ignore:Agent's (minimum|maximum) observation space value is:UserWarning")

NEIGHBOR_FIELDS = ("neighbor_rel_pos", "neighbor_rel_vel", "neighbor_age", "neighbor_mask")
LAYOUT_KEYS = ("own_velocity", "target") + NEIGHBOR_FIELDS


def make(scenario="flocking", **kw):
    kw.setdefault("max_seconds", SHORT)
    return flockenv.parallel_env(scenario, **kw)


def random_actions(env, rng):
    d = env.config.physics.dim
    return {a: rng.uniform(-1.0, 1.0, d) for a in env.agents}


def same(a, b, path="") -> None:
    """Assert a == b exactly, recursing into dicts, lists and arrays (NaN == NaN)."""
    if isinstance(a, dict):
        assert isinstance(b, dict) and a.keys() == b.keys(), path
        for k in a:
            same(a[k], b[k], f"{path}/{k}")
    elif isinstance(a, (list, tuple)):
        assert isinstance(b, (list, tuple)) and len(a) == len(b), path
        for i, (x, y) in enumerate(zip(a, b)):
            same(x, y, f"{path}[{i}]")
    elif isinstance(a, np.ndarray):
        assert isinstance(b, np.ndarray) and a.dtype == b.dtype, path
        np.testing.assert_array_equal(a, b, err_msg=path)
    elif isinstance(a, float) and math.isnan(a):
        assert isinstance(b, float) and math.isnan(b), path
    else:
        assert type(a) is type(b) and a == b, (path, a, b)


def run_steps(env, actions_seq):
    """Step through a list of action dicts, returning every transition."""
    return [env.step(act) for act in actions_seq]


def action_sequence(env, n, seed):
    rng = np.random.default_rng(seed)
    d = env.config.physics.dim
    return [{a: rng.uniform(-1.0, 1.0, d) for a in env.possible_agents} for _ in range(n)]


# --- PettingZoo conformance ---------------------------------------------------


@pytest.mark.parametrize("scenario", SCENARIOS)
@pytest.mark.filterwarnings("ignore:reset option 'options'")  # the test's own option
def test_parallel_api(scenario):
    parallel_api_test(make(scenario), num_cycles=50)  # > 20 steps: crosses an episode end


@pytest.mark.filterwarnings("ignore:reset option 'options'")
def test_aec_api():
    api_test(flockenv.env("flocking", max_seconds=SHORT), num_cycles=30)


def test_reset_accepts_no_options():
    a, b, c = make(), make(), make()
    same(a.reset(seed=2), b.reset(seed=2, options=None))
    same(a.reset(seed=2), c.reset(seed=2, options={}))


def test_metadata():
    env = make()
    assert env.metadata["name"]
    assert env.metadata.get("is_parallelizable") is True
    assert env.render_mode is None


# --- agents and spaces --------------------------------------------------------


@pytest.mark.parametrize("n", [1, 3, 10])
def test_agent_names(n):
    env = make(n_agents=n)
    names = [f"drone_{i}" for i in range(n)]
    assert env.possible_agents == names
    assert env.agents == []
    obs, infos = env.reset(seed=0)
    assert env.agents == names
    assert list(obs) == names and list(infos) == names
    assert env.max_num_agents == n


def test_spaces_are_cached_objects():
    env = make()
    for a in env.possible_agents:
        assert env.observation_space(a) is env.observation_space(a)
        assert env.action_space(a) is env.action_space(a)
    before = {a: (env.observation_space(a), env.action_space(a)) for a in env.possible_agents}
    env.reset(seed=3)
    env.step({a: np.zeros(2) for a in env.agents})
    env.reset()
    for a in env.possible_agents:
        assert env.observation_space(a) is before[a][0]
        assert env.action_space(a) is before[a][1]


@pytest.mark.parametrize("scenario", SCENARIOS)
@pytest.mark.parametrize("n_neighbors", [None, 3])
def test_space_shapes_and_dtypes(scenario, n_neighbors):
    env = make(scenario, n_agents=6, n_neighbors=n_neighbors)
    d = env.config.physics.dim
    obs_dim = max(s.stop for s in env.obs_layout.values())
    for a in env.possible_agents:
        osp, asp = env.observation_space(a), env.action_space(a)
        assert isinstance(osp, spaces.Box) and isinstance(asp, spaces.Box)
        assert osp.dtype == np.float32 and asp.dtype == np.float32
        assert osp.shape == (obs_dim,)
        assert asp.shape == (d,)
        np.testing.assert_array_equal(asp.low, -1.0)
        np.testing.assert_array_equal(asp.high, 1.0)
    assert isinstance(env.state_space, spaces.Box)
    assert env.state_space.shape == (2 * 6 * d,)


@pytest.mark.parametrize("scenario", SCENARIOS)
def test_observations_inside_space_float32_finite(scenario):
    env = make(scenario, max_seconds=3.0)
    rng = np.random.default_rng(1)
    obs, _ = env.reset(seed=1)
    seen = [obs]
    while env.agents:
        obs, *_ = env.step(random_actions(env, rng))
        seen.append(obs)
    for step, o in enumerate(seen):
        assert set(o) == set(env.possible_agents)
        for a, x in o.items():
            assert isinstance(x, np.ndarray) and x.dtype == np.float32, (step, a)
            assert np.all(np.isfinite(x)), (step, a)
            assert env.observation_space(a).contains(x), (step, a)
    for a in env.possible_agents:  # observe() gives the latest observation
        np.testing.assert_array_equal(env.observe(a), seen[-1][a])


# --- observation layout -------------------------------------------------------


@pytest.mark.parametrize("scenario", SCENARIOS)
@pytest.mark.parametrize("n_agents, n_neighbors", [(10, None), (10, 3), (10, 0), (5, 4), (1, None)])
def test_obs_layout_tiles_observation(scenario, n_agents, n_neighbors):
    env = make(scenario, n_agents=n_agents, n_neighbors=n_neighbors)
    layout = env.obs_layout
    assert set(LAYOUT_KEYS) <= set(layout)
    d = env.config.physics.dim
    k = n_agents - 1 if n_neighbors is None else n_neighbors
    obs_dim = env.observation_space("drone_0").shape[0]
    # Slices, in order, cover [0, obs_dim) with neither gaps nor overlaps.
    pos = 0
    for name, s in sorted(layout.items(), key=lambda kv: kv[1].start):
        assert isinstance(s, slice) and s.step in (None, 1), name
        assert s.start == pos, name
        assert s.stop >= s.start, name
        pos = s.stop
    assert pos == obs_dim
    size = {name: s.stop - s.start for name, s in layout.items()}
    assert size["own_velocity"] == d and size["target"] == d
    assert size["neighbor_rel_pos"] == k * d
    assert size["neighbor_rel_vel"] == k * d
    assert size["neighbor_age"] == k
    assert size["neighbor_mask"] == k
    obs, _ = env.reset(seed=0)
    x = obs["drone_0"]
    assert x[layout["neighbor_rel_pos"]].reshape(k, d).shape == (k, d)
    mask = x[layout["neighbor_mask"]]
    assert set(np.unique(mask)) <= {0.0, 1.0}


def test_neighbor_slots_empty_where_mask_is_zero():
    env = make(n_agents=8, comm_range=15.0, max_seconds=3.0)
    lay, d, k = env.obs_layout, 2, 7
    rng = np.random.default_rng(0)
    env.reset(seed=0)
    for _ in range(10):
        obs, *_ = env.step(random_actions(env, rng))
        for x in obs.values():
            m = x[lay["neighbor_mask"]].astype(bool)
            assert not np.any(x[lay["neighbor_rel_pos"]].reshape(k, d)[~m])
            assert not np.any(x[lay["neighbor_rel_vel"]].reshape(k, d)[~m])
            assert not np.any(x[lay["neighbor_age"]][~m])
            # Filled slots come first (nearest first).
            assert np.all(np.diff(m.astype(int)) <= 0)


# --- state --------------------------------------------------------------------


@pytest.mark.parametrize("scenario", SCENARIOS)
def test_state_is_true_positions_then_velocities(scenario):
    env = make(scenario, n_agents=7)
    n, d = 7, env.config.physics.dim
    assert env.state_space.shape == (2 * n * d,)
    with pytest.raises(RuntimeError):
        env.state()
    env.reset(seed=5)
    rng = np.random.default_rng(5)
    for step in range(4):
        s = env.state()
        assert s.shape == env.state_space.shape
        assert s.dtype == env.state_space.dtype == np.float32  # as the observations
        assert env.state_space.contains(s)
        st = env.core.state
        np.testing.assert_array_equal(s[: n * d], st.pos[0, :n].ravel().astype(np.float32))
        np.testing.assert_array_equal(s[n * d:], st.vel[0, :n].ravel().astype(np.float32))
        env.step(random_actions(env, rng))


# --- determinism and seeding --------------------------------------------------


def test_same_seed_same_actions_identical_for_300_steps():
    a, b = make(max_seconds=60.0), make(max_seconds=60.0)
    acts = action_sequence(a, 300, seed=123)
    same(a.reset(seed=42), b.reset(seed=42))
    for i, act in enumerate(acts):
        ta, tb = a.step(act), b.step({k: v.copy() for k, v in act.items()})
        same(ta, tb, f"step {i}")
        same(a.state(), b.state(), f"state {i}")
    assert a.agents == b.agents == []  # 300 steps = 60 s: the episode ended exactly


def test_different_seed_different_observations():
    a, b = make(), make()
    oa, _ = a.reset(seed=1)
    ob, _ = b.reset(seed=2)
    assert not np.array_equal(oa["drone_0"], ob["drone_0"])
    act = action_sequence(a, 1, seed=0)[0]
    oa, *_ = a.step(act)
    ob, *_ = b.step(act)
    assert not np.array_equal(np.stack(list(oa.values())), np.stack(list(ob.values())))


def test_reset_with_same_seed_reproduces_episode():
    env = make()
    acts = action_sequence(env, 20, seed=7)
    first = (env.reset(seed=11), run_steps(env, acts))
    second = (env.reset(seed=11), run_steps(env, acts))
    same(first, second)
    # Also in the middle of an episode.
    env.reset(seed=11)
    run_steps(env, acts[:5])
    third = (env.reset(seed=11), run_steps(env, acts))
    same(first, third)


def test_unseeded_reset_after_seeded_reset_gives_new_but_reproducible_episode():
    a, b = make(), make()
    acts = action_sequence(a, 20, seed=9)
    ep1_a = (a.reset(seed=5), run_steps(a, acts))
    ep1_b = (b.reset(seed=5), run_steps(b, acts))
    ep2_a = (a.reset(), run_steps(a, acts))
    ep2_b = (b.reset(), run_steps(b, acts))
    same(ep1_a, ep1_b)
    same(ep2_a, ep2_b)
    assert not np.array_equal(ep1_a[0][0]["drone_0"], ep2_a[0][0]["drone_0"])
    ep3_a = (a.reset(), run_steps(a, acts))
    assert not np.array_equal(ep3_a[0][0]["drone_0"], ep2_a[0][0]["drone_0"])


def test_unseeded_envs_differ():
    a, b = make(), make()
    oa, _ = a.reset()
    ob, _ = b.reset()
    assert not np.array_equal(oa["drone_0"], ob["drone_0"])


# --- truncation and infos -----------------------------------------------------


@pytest.mark.parametrize("scenario", SCENARIOS)
@pytest.mark.parametrize("max_seconds, dt_decision, n_steps",
                         [(2.0, 0.2, 10), (1.5, 0.5, 3), (0.6, 0.2, 3)])
def test_truncation_and_infos(scenario, max_seconds, dt_decision, n_steps):
    env = make(scenario, max_seconds=max_seconds, dt_decision=dt_decision)
    assert env.config.n_steps == n_steps
    rng = np.random.default_rng(0)
    env.reset(seed=0)
    for step in range(1, n_steps + 1):
        assert env.agents == env.possible_agents
        obs, rew, term, trunc, infos = env.step(random_actions(env, rng))
        live = env.possible_agents
        assert set(obs) == set(rew) == set(term) == set(trunc) == set(infos) == set(live)
        assert not any(term.values())
        last = step == n_steps
        assert all(trunc[a] is last for a in live), step
        for a in live:
            info = infos[a]
            missing = set(STEP_METRICS) - set(info)
            assert not missing, missing
            assert isinstance(info["agent_collisions"], int) and info["agent_collisions"] >= 0
            terms = info["reward_terms"]
            assert terms and all(isinstance(v, float) for v in terms.values())
            assert sum(terms.values()) == pytest.approx(rew[a], rel=1e-9, abs=1e-9)
            assert isinstance(rew[a], float) and math.isfinite(rew[a])
            assert info["time"] == pytest.approx(step * dt_decision)
            if last:
                summary = info["episode"]
                missing = set(SUMMARY_METRICS) - set(summary)
                assert not missing, missing
                assert summary["steps"] == n_steps
                assert summary["seconds"] == pytest.approx(n_steps * dt_decision)
            else:
                assert "episode" not in info
    assert env.agents == []
    assert all(infos[a]["episode"] == infos["drone_0"]["episode"] for a in env.possible_agents)


def test_episode_summary_return_mean_matches_rewards():
    env = make(max_seconds=2.0)
    rng = np.random.default_rng(4)
    env.reset(seed=4)
    total = np.zeros(env.max_num_agents)
    while env.agents:
        _, rew, _, _, infos = env.step(random_actions(env, rng))
        total += np.array([rew[a] for a in env.possible_agents])
    summary = infos["drone_0"]["episode"]
    assert summary["return_mean"] == pytest.approx(total.mean(), rel=1e-9, abs=1e-9)


def test_new_episode_after_truncation():
    env = make(max_seconds=0.4)
    env.reset(seed=0)
    env.step({a: np.zeros(2) for a in env.agents})
    env.step({a: np.zeros(2) for a in env.agents})
    assert env.agents == []
    obs, _ = env.reset()
    assert env.agents == env.possible_agents
    _, _, _, trunc, infos = env.step({a: np.zeros(2) for a in env.agents})
    assert not any(trunc.values())
    assert infos["drone_0"]["time"] == pytest.approx(0.2)


# --- bad input ----------------------------------------------------------------


def _valid(env):
    return {a: np.array([0.3, -0.2]) for a in env.agents}


def _with(env, agent, value):
    act = _valid(env)
    act[agent] = value
    return act


BAD_ACTIONS = [
    ("shape-3", lambda e: _with(e, "drone_3", np.zeros(3)), "drone_3"),
    ("shape-1", lambda e: _with(e, "drone_3", np.zeros(1)), "drone_3"),
    ("shape-1x2", lambda e: _with(e, "drone_3", np.zeros((1, 2))), "drone_3"),
    ("scalar", lambda e: _with(e, "drone_3", 0.5), "drone_3"),
    ("nan", lambda e: _with(e, "drone_3", np.array([np.nan, 0.0])), "drone_3"),
    ("inf", lambda e: _with(e, "drone_3", np.array([0.0, np.inf])), "drone_3"),
    ("-inf", lambda e: _with(e, "drone_3", np.array([-np.inf, 0.0])), "drone_3"),
    ("string", lambda e: _with(e, "drone_3", "north"), "drone_3"),
    ("string-list", lambda e: _with(e, "drone_3", ["a", "b"]), "drone_3"),
    ("none", lambda e: _with(e, "drone_3", None), "drone_3"),
    ("unknown-agent", lambda e: {**_valid(e), "drone_99": np.zeros(2)}, "drone_99"),
    ("foreign-key", lambda e: {**_valid(e), "pilot": np.zeros(2)}, "pilot"),
    ("missing-agent", lambda e: {a: v for a, v in _valid(e).items() if a != "drone_4"}, "drone_4"),
    ("empty-dict", lambda e: {}, "drone_0"),
    ("list", lambda e: list(_valid(e).values()), "dict"),
    ("array", lambda e: np.zeros((e.max_num_agents, 2)), "dict"),
]


def twins(**kw):
    a, b = make(**kw), make(**kw)
    same(a.reset(seed=21), b.reset(seed=21))
    return a, b


def assert_twins_agree(a, b, steps=3):
    for _ in range(steps):
        same(a.step(_valid(a)), b.step(_valid(b)))
        same(a.state(), b.state())


@pytest.mark.parametrize("bad, text", [pytest.param(f, t, id=i) for i, f, t in BAD_ACTIONS])
def test_bad_action_raises_and_leaves_env_usable(bad, text):
    a, b = twins()
    same(a.step(_valid(a)), b.step(_valid(b)))  # mid-episode
    with pytest.raises(ValueError, match=re.escape(text)):
        a.step(bad(a))
    assert a.agents == b.agents
    assert_twins_agree(a, b)


def test_bad_action_on_first_step_leaves_env_usable():
    a, b = twins()
    with pytest.raises(ValueError, match="drone_0"):
        a.step(_with(a, "drone_0", np.array([np.nan, np.nan])))
    assert_twins_agree(a, b)


def test_action_error_messages_give_expected_shape():
    env = make()
    env.reset(seed=0)
    with pytest.raises(ValueError, match=r"drone_2.*shape \(2,\)"):
        env.step(_with(env, "drone_2", np.zeros(3)))


def test_step_before_reset():
    a = make()
    with pytest.raises(RuntimeError, match="reset"):
        a.step({f"drone_{i}": np.zeros(2) for i in range(10)})
    b = make()
    same(a.reset(seed=3), b.reset(seed=3))
    assert_twins_agree(a, b)


def test_step_after_episode_end():
    a, b = twins(max_seconds=0.4)
    for _ in range(2):
        same(a.step(_valid(a)), b.step(_valid(b)))
    assert a.agents == []
    act = {f"drone_{i}": np.zeros(2) for i in range(10)}
    with pytest.raises(RuntimeError, match="reset"):
        a.step(act)
    with pytest.raises(RuntimeError, match="reset"):
        a.step({})
    same(a.reset(), b.reset())
    same(a.step(_valid(a)), b.step(_valid(b)))


@pytest.mark.parametrize("agent", ["drone_99", "drone_-1", "pilot", 0, None])
def test_unknown_agent_space_raises(agent):
    a, b = twins()
    with pytest.raises(ValueError, match=re.escape(repr(agent))):
        a.observation_space(agent)
    with pytest.raises(ValueError, match=re.escape(repr(agent))):
        a.action_space(agent)
    assert_twins_agree(a, b, steps=1)


@pytest.mark.parametrize("seed", [-1, 1.5, "0", True, np.float64(2.0)])
def test_bad_seed_raises_and_leaves_env_usable(seed):
    a, b = twins()
    same(a.step(_valid(a)), b.step(_valid(b)))
    with pytest.raises(ValueError, match="seed"):
        a.reset(seed=seed)
    assert a.agents == b.agents
    assert_twins_agree(a, b, steps=2)
    # The bad reset did not advance the episode counter either.
    same(a.reset(), b.reset())
    assert_twins_agree(a, b, steps=1)


def test_bad_seed_before_any_reset():
    a, b = make(), make()
    with pytest.raises(ValueError, match="seed"):
        a.reset(seed=-1)
    with pytest.raises(RuntimeError):
        a.step({f"drone_{i}": np.zeros(2) for i in range(10)})
    same(a.reset(seed=8), b.reset(seed=8))
    assert_twins_agree(a, b, steps=1)


@pytest.mark.parametrize("options, text", [
    ({"positions": np.zeros((3, 2))}, "positions"),
    ({"positions": np.full((10, 2), np.nan)}, "positions"),
    ({"velocities": np.zeros((10, 3))}, "velocities"),
    ([("positions", None)], "options"),
])
def test_bad_reset_options_raise_and_leave_env_usable(options, text):
    a, b = twins()
    same(a.step(_valid(a)), b.step(_valid(b)))
    with pytest.raises(ValueError, match=text):
        a.reset(seed=4, options=options)
    assert_twins_agree(a, b, steps=2)
    same(a.reset(), b.reset())


def test_reset_options_set_start_state():
    env = make(n_agents=4)
    pos = np.array([[0.0, 0.0], [10.0, 0.0], [0.0, 10.0], [10.0, 10.0]])
    vel = np.array([[1.0, 0.0], [0.0, 1.0], [-1.0, 0.0], [0.0, -1.0]])
    env.reset(seed=0, options={"positions": pos, "velocities": vel})
    np.testing.assert_array_equal(env.state(), np.concatenate([pos.ravel(), vel.ravel()]))


def test_numpy_integer_seed_accepted():
    a, b = make(), make()
    same(a.reset(seed=np.int64(17)), b.reset(seed=17))


@pytest.mark.parametrize("mode", ["ansi", "rgb", "RGB_ARRAY"])
def test_unsupported_render_mode(mode):
    with pytest.raises(ValueError, match="render_mode") as err:
        make(render_mode=mode)
    assert mode in str(err.value)
    with pytest.raises(ValueError, match="render_mode"):
        flockenv.env("flocking", render_mode=mode)


# --- action clipping ----------------------------------------------------------


@pytest.mark.parametrize("big, unit", [((10.0, 0.0), (1.0, 0.0)), ((3.0, 4.0), (0.6, 0.8)),
                                       ((0.0, -1e6), (0.0, -1.0))])
def test_actions_with_norm_above_one_are_clipped(big, unit):
    a, b = twins()
    for _ in range(3):
        ta = a.step({ag: np.array(big) for ag in a.agents})
        tb = b.step({ag: np.array(unit) for ag in b.agents})
        same(ta, tb)
        np.testing.assert_array_equal(a.core.state.pos, b.core.state.pos)
        np.testing.assert_array_equal(a.core.state.vel, b.core.state.vel)


def test_clipping_is_per_agent():
    a, b = twins()
    act_a, act_b = _valid(a), _valid(b)
    act_a["drone_1"], act_b["drone_1"] = np.array([0.0, 50.0]), np.array([0.0, 1.0])
    same(a.step(act_a), b.step(act_b))


def test_float32_and_list_actions_are_accepted():
    a, b = twins()
    same(a.step({ag: np.array([0.3, -0.2], dtype=np.float32).astype(np.float64)
                 for ag in a.agents}),
         b.step({ag: [float(np.float32(0.3)), float(np.float32(-0.2))] for ag in b.agents}))
    c, d = twins()
    same(c.step({ag: [0.5, 0.5] for ag in c.agents}),
         d.step({ag: (0.5, 0.5) for ag in d.agents}))


def test_every_interface_shapes_actions_the_same_way():
    """The env, the VecEnv and a rollout fly the same episode under the same over-long
    actions: their actions are shaped in one place (the engine)."""
    from flockenv.rollout import rollout

    cfg = flockenv.make_config("flocking", max_seconds=4.0)
    rng = np.random.default_rng(0)
    actions = rng.uniform(-1.6, 1.6, (cfg.n_steps, cfg.n_agents, 2))

    class Replay:
        k = 0

        def act_batch(self, obs):
            self.k += 1
            return actions[self.k - 1]

    res = rollout(cfg, Replay(), [3], record=True)
    env = flockenv.parallel_env(config=cfg)
    env.reset(seed=3)
    vec = flockenv.make_vec_env(config=cfg, num_envs=1)
    vec.seed(3)
    vec.reset()
    for k in range(cfg.n_steps - 1):  # (the VecEnv resets its flock at the last step)
        env.step({a: actions[k, i] for i, a in enumerate(env.agents)})
        vec.step(actions[k])
        np.testing.assert_array_equal(env.core.state.pos, res.positions[k + 1])
        np.testing.assert_array_equal(vec.core.state.pos, res.positions[k + 1])
