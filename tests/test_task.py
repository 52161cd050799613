"""The task layer: fields and terms as registered objects, and a scenario's own hooks."""

from __future__ import annotations

import math

import numpy as np
import pytest

import flockenv
from flockenv.config import param
from flockenv.engine import BatchedFlock
from flockenv.observation import obs_fields, obs_layout
from flockenv.rewards import term_names
from flockenv.config import register
from flockenv.scenarios import list_scenarios, task_for
from flockenv.scenarios.predator import START_DISTANCE
from flockenv.task import FlockView, ObsField, RewardTerm, Task, size_of
from flockenv.task.fields import FIELDS
from flockenv.task.terms import TERMS


@pytest.mark.parametrize("name", list_scenarios())
def test_every_scenario_builds_and_its_layout_comes_from_the_fields(name):
    cfg = flockenv.make_config(name)
    layout = obs_layout(cfg)
    fields = obs_fields(cfg)
    assert list(layout) == [f.name for f in fields]
    start = 0
    for f in fields:
        assert layout[f.name] == slice(start, start + size_of(f.size, cfg))
        start = layout[f.name].stop
    assert BatchedFlock(cfg).obs_dim == start


def test_sizes_are_expressions_in_the_dimension_and_the_slots():
    cfg = flockenv.make_config("flocking", dim=3, n_agents=7, n_neighbors=4)
    assert [size_of(s, cfg) for s in ("D", "K*D", "K", "1", 5, "N")] == [3, 12, 4, 1, 5, 7]


def test_built_in_fields_are_enabled_by_the_config():
    names = lambda **kw: set(obs_layout(flockenv.make_config("flocking", **kw)))  # noqa: E731
    assert {"wall", "wall_distance"} <= names()
    assert not {"wall", "obstacle", "r0", "target_mask"} & names(arena_shape="none")
    assert "obstacle" in names(obstacle_circles=(((0.0, 0.0), 5.0),))
    assert "r0" in names(r0_schedule=((10.0, 12.0),))
    assert "target_mask" in set(obs_layout(flockenv.make_config("fig5")))


def test_reward_terms_are_the_registered_ones_and_sum_to_the_reward():
    env = flockenv.parallel_env("predator", max_seconds=4.0)
    obs, _ = env.reset(seed=3)
    assert term_names(env.config) == (*[t.name for t in TERMS], "predator")
    for _ in range(15):
        obs, rew, _, _, info = env.step({a: np.array([1.0, 0.3]) for a in env.agents})
    for a in env.agents:
        assert list(info[a]["reward_terms"]) == list(term_names(env.config))
        assert sum(info[a]["reward_terms"].values()) == pytest.approx(rew[a], abs=1e-12)


# --- a scenario of a test's own, registered from outside the package -----------------


def _fill_beacon(view, out):
    out[:] = (view.task["beacon"][:, None, :] - view.fix_pos) / view.cfg.param("beacon_scale")


def _beacon_value(view):
    return -np.linalg.norm(view.pos - view.task["beacon"][:, None, :], axis=-1)


class BeaconTask(Task):
    """A beacon that starts somewhere random and drifts east one metre a decision."""

    fields = (ObsField("beacon", "D", "beacon minus own fix / `beacon_scale`", fill=_fill_beacon),)
    terms = (RewardTerm("beacon", "w_beacon", "−`w_beacon` × distance", value=_beacon_value),)
    params = {"w_beacon": param(0.5, lo=0.0, doc="weight"),
              "beacon_scale": param(10.0, lo=0.0, lo_open=True, doc="m")}
    metrics = ("beacon_x",)

    def init_state(self, batch_size, cfg):
        return {"beacon": np.zeros((batch_size, cfg.physics.dim))}

    def reset(self, state, flocks, rngs, view):
        for b, g in zip(flocks, rngs):
            state["beacon"][b] = g.uniform(-50, 50, view.pos.shape[2])

    def step(self, state, view):
        state["beacon"][:, 0] += 1.0

    def measure(self, view):
        return {"beacon_x": view.task["beacon"][:, 0].copy()}


register("beacon-test", {"n_agents": 4, "max_seconds": 2.0, "arena_shape": "none"},
         "a test's own scenario", task=BeaconTask)


def test_a_scenario_adds_a_field_a_term_a_parameter_and_a_metric_without_touching_the_core():
    env = flockenv.parallel_env("beacon-test", w_beacon=2.0)
    assert list(env.obs_layout)[-1] == "beacon"
    obs, _ = env.reset(seed=5)
    beacon = env.core.task_state["beacon"][0].copy()
    own = env.core.state.fix_pos[0, :4]
    np.testing.assert_allclose(np.stack([obs[a][env.obs_layout["beacon"]] for a in env.agents]),
                               (beacon - own) / 10.0, rtol=1e-6)
    obs, rew, _, _, info = env.step({a: np.zeros(2) for a in env.agents})
    beacon[0] += 1.0
    np.testing.assert_array_equal(env.core.task_state["beacon"][0], beacon)
    true = env.core.state.pos[0, :4]
    expect = -2.0 * np.linalg.norm(true - beacon, axis=-1)
    got = [info[a]["reward_terms"]["beacon"] for a in env.agents]
    np.testing.assert_allclose(got, expect, rtol=1e-12)
    assert info["drone_0"]["beacon_x"] == beacon[0]
    while env.agents:
        _, _, _, _, info = env.step({a: np.zeros(2) for a in env.agents})
    # the beacon moved 1 m a decision from its start: its mean x over the 10 steps
    assert info["drone_0"]["episode"]["beacon_x_mean"] == pytest.approx(beacon[0] - 1 + 5.5)


def test_a_scenario_parameter_is_checked_like_any_other():
    assert flockenv.make_config("beacon-test").param("w_beacon") == 0.5
    cfg = flockenv.make_config("beacon-test", w_beacon=3)
    assert cfg.param("w_beacon") == 3.0 and cfg.replace(w_beacon=1.0).param("w_beacon") == 1.0
    assert cfg.replace(**cfg.flat()) == cfg
    with pytest.raises(ValueError, match=r"w_beacon must be >= 0\.0"):
        flockenv.make_config("beacon-test", w_beacon=-1.0)
    with pytest.raises(ValueError, match="did you mean w_beacon"):
        flockenv.make_config("beacon-test", w_beacom=1.0)
    with pytest.raises(ValueError, match="unknown config parameter 'w_beacon'"):
        flockenv.make_config("flocking", w_beacon=1.0)  # another scenario's parameter
    with pytest.raises(ValueError, match="clash"):
        register("clash-test", {}, task=type("T", (Task,), {"params": {"r0": param(1.0)}}))


def test_a_scenario_task_is_reset_per_flock_from_its_seed():
    one = BatchedFlock(flockenv.make_config("beacon-test"), batch_size=3)
    one.reset([7, 8, 9])
    alone = BatchedFlock(flockenv.make_config("beacon-test"), batch_size=1)
    alone.reset([8])
    np.testing.assert_array_equal(one.task_state["beacon"][1], alone.task_state["beacon"][0])
    assert not np.array_equal(one.task_state["beacon"][0], one.task_state["beacon"][1])
    before = one.task_state["beacon"].copy()
    one.reset_flocks([2], [8])
    np.testing.assert_array_equal(one.task_state["beacon"][:2], before[:2])
    np.testing.assert_array_equal(one.task_state["beacon"][2], alone.task_state["beacon"][0])


def test_a_task_does_not_change_the_simulated_flight():
    a = BatchedFlock(flockenv.make_config("beacon-test"), batch_size=2)
    b = BatchedFlock(flockenv.make_config("beacon-test").replace(scenario="custom"), batch_size=2)
    for core in (a, b):
        core.reset([1, 2])
        for _ in range(5):
            core.step(np.full((2, 4, 2), 0.4))
    np.testing.assert_array_equal(a.state.pos, b.state.pos)
    assert task_for(b.cfg).active is False


def test_a_task_must_be_a_task():
    with pytest.raises(ValueError, match="subclass of flockenv.task.Task"):
        register("not-a-task", {}, task=object)


# --- the predator scenario -------------------------------------------------------------


def test_predator_starts_away_from_the_flock_and_hunts_the_nearest_copter():
    env = flockenv.parallel_env("predator")
    env.reset(seed=2)
    core = env.core
    pred = core.task_state["position"][0].copy()
    assert np.linalg.norm(pred - core.state.pos[0, :10].mean(0)) == pytest.approx(START_DISTANCE)
    env.step({a: np.zeros(2) for a in env.agents})
    pos = core.state.pos[0, :10]
    nearest = pos[np.argmin(np.linalg.norm(pos - pred, axis=-1))]
    stride = 3.0 * 0.2
    expect = pred + (nearest - pred) / np.linalg.norm(nearest - pred) * stride
    np.testing.assert_allclose(core.task_state["position"][0], expect, rtol=1e-12)


def test_predator_is_seen_only_within_sight_and_penalised_only_within_its_radius():
    env = flockenv.parallel_env("predator", predator_sight=50.0, predator_radius=20.0,
                                w_predator=2.0, gps_sigma=0.0, gps_vel_sigma=0.0)
    obs, _ = env.reset(seed=0)
    core, lay = env.core, env.obs_layout
    core.task_state["position"][0] = core.state.fix_pos[0, 0] + np.array([30.0, 0.0])
    obs = {a: o for a, o in zip(env.agents, core.observe()[0])}
    np.testing.assert_allclose(obs["drone_0"][lay["predator"]], [30.0 / 25.0, 0.0], atol=1e-6)
    assert obs["drone_0"][lay["predator_mask"]][0] == 1.0
    fix = core.state.fix_pos[0, :10]
    far = np.linalg.norm(fix - core.task_state["position"][0], axis=-1) > 50.0
    masks = np.array([o[lay["predator_mask"]][0] for o in obs.values()])
    np.testing.assert_array_equal(masks, ~far)
    _, _, _, _, info = env.step({a: np.zeros(2) for a in env.agents})
    d = np.linalg.norm(core.state.pos[0, :10] - core.task_state["position"][0], axis=-1)
    got = np.array([info[a]["reward_terms"]["predator"] for a in env.agents])
    np.testing.assert_allclose(got, -2.0 * np.maximum(0.0, 1.0 - d / 20.0), rtol=1e-12)
    assert info["drone_0"]["predator_distance"] == pytest.approx(d.min())


def test_predator_rewards_are_deterministic():
    def run(seed):
        env = flockenv.parallel_env("predator", max_seconds=10.0)
        env.reset(seed=seed)
        total = 0.0
        while env.agents:
            _, rew, _, _, _ = env.step({a: np.array([math.cos(1), math.sin(1)]) for a in env.agents})
            total += sum(rew.values())
        return total, env.core.task_state["position"].copy()

    (r1, p1), (r2, p2), (r3, _) = run(4), run(4), run(5)
    assert r1 == r2 and np.array_equal(p1, p2) and r1 != r3


# --- a task's own world entity: the moving obstacle ---------------------------------------


def _obstacle_env(**kw):
    env = flockenv.parallel_env("moving-obstacle", gps_sigma=0.0, gps_vel_sigma=0.0,
                                noise_sigma=0.0, **kw)
    env.reset(seed=1)
    return env


def test_the_moving_obstacle_is_in_the_observation_as_the_arena_s_obstacles_are():
    env = _obstacle_env(obstacle_radius=8.0)
    core, lay = env.core, env.obs_layout
    assert {"obstacle", "obstacle_distance"} <= set(lay) and "obstacle_mask" not in lay
    core.task_state["position"][0] = core.state.fix_pos[0, 0] + np.array([20.0, 0.0])
    o = core.observe()[0]
    # from the copter's own fix: 12 m to the surface, straight along +x
    np.testing.assert_allclose(o[0, lay["obstacle"]], [12.0 / 25.0, 0.0], atol=1e-6)
    assert o[0, lay["obstacle_distance"]][0] == pytest.approx(12.0 / 25.0, abs=1e-6)
    fix, c = core.state.fix_pos[0, :10], core.task_state["position"][0]
    np.testing.assert_allclose(o[:, lay["obstacle_distance"]][:, 0] * 25.0,
                               np.linalg.norm(fix - c, axis=-1) - 8.0, rtol=1e-5)
    # under the contract its mask says there is one, as for a fixed obstacle
    contract = flockenv.parallel_env("moving-obstacle", obs_contract=True)
    obs, _ = contract.reset(seed=1)
    assert all(v[contract.obs_layout["obstacle_mask"]][0] == 1.0 for v in obs.values())


def test_inside_the_moving_obstacle_is_outside_the_flight_area():
    env = _obstacle_env(obstacle_radius=10.0, obstacle_speed=0.0, w_wall=2.0)
    core = env.core
    core.task_state["position"][0] = core.state.pos[0, 3] + np.array([4.0, 0.0])
    _, _, _, _, info = env.step({a: np.zeros(2) for a in env.agents})
    depth = 10.0 - np.linalg.norm(core.state.pos[0, 3] - core.task_state["position"][0])
    assert depth > 0
    assert info["drone_3"]["reward_terms"]["wall"] == pytest.approx(-2.0 * depth / 25.0, rel=1e-9)
    assert info["drone_3"]["n_outside"] >= 1
    assert core.area.outside(core.state.pos[:, :10])[0][0, 3]


def test_the_moving_obstacle_flies_straight_and_bounces_off_the_walls():
    env = _obstacle_env(obstacle_speed=2.0)
    core = env.core
    core.task_state["position"][0] = [99.0, 0.0]      # 1 m from the east wall
    core.task_state["velocity"][0] = [2.0, 1.0]
    env.step({a: np.zeros(2) for a in env.agents})    # 0.2 s: it would reach x = 99.4
    np.testing.assert_allclose(core.task_state["position"][0], [99.4, 0.2])
    for _ in range(2):
        env.step({a: np.zeros(2) for a in env.agents})
    np.testing.assert_allclose(core.task_state["position"][0], [100.0, 0.6])   # at the wall
    np.testing.assert_allclose(core.task_state["velocity"][0], [-2.0, 1.0])    # turned back
    env.step({a: np.zeros(2) for a in env.agents})
    np.testing.assert_allclose(core.task_state["position"][0], [99.6, 0.8])
    # the same seed draws the same start, another seed another
    starts = [flockenv.parallel_env("moving-obstacle") for _ in range(3)]
    for e, seed in zip(starts, (5, 5, 6)):
        e.reset(seed=seed)
    a, b, c = (e.core.task_state["position"][0].copy() for e in starts)
    assert np.array_equal(a, b) and not np.array_equal(a, c)


def test_the_law_sees_the_moving_obstacle():
    """Blinded to the obstacle fields, the law flies into it ten times as often."""
    from flockenv.baselines import make_policy
    from flockenv.rollout import rollout

    cfg = flockenv.make_config("moving-obstacle", obstacle_radius=25.0, obstacle_speed=1.0)
    lay = obs_layout(cfg)

    class Blind:
        def __init__(self, policy):
            self.policy = policy

        def act_batch(self, obs):
            o = obs.copy()
            o[:, lay["obstacle"]], o[:, lay["obstacle_distance"]] = 0.0, 1e3
            return self.policy.act_batch(o)

    seeds = list(range(12))
    seen = rollout(cfg, make_policy("vasarhelyi", cfg), seeds, scores=True).scores
    blind = rollout(cfg, Blind(make_policy("vasarhelyi", cfg)), seeds, scores=True).scores
    assert seen["outside"].mean() < 0.3 * blind["outside"].mean()   # 0.006 against 0.049


def test_flock_view_is_the_true_state():
    core = BatchedFlock(flockenv.make_config("flocking"), batch_size=1)
    core.reset([0])
    view = core.view()
    assert isinstance(view, FlockView)
    np.testing.assert_array_equal(view.pos, core.state.pos[:, :10])
    assert FIELDS[0].name == "own_velocity"


def test_the_readme_tables_are_the_registries():
    import subprocess
    import sys
    from pathlib import Path

    from flockenv import docs

    root = Path(__file__).resolve().parents[1]
    # in a fresh process: this module registers a scenario of its own
    r = subprocess.run([sys.executable, "-m", "flockenv.docs", "README.md", "--check"], cwd=root,
                       capture_output=True, text=True)
    assert r.returncode == 0, r.stdout + r.stderr
    readme = (root / "README.md").read_text()
    for name in [f.name for f in FIELDS] + [t.name for t in TERMS] + ["predator", "fig8"]:
        assert f"| `{name}` |" in readme
    stale = readme.replace("| `own_velocity` | D |", "| `own_velocity` | 3 |")
    assert docs.update(stale) != stale
    assert docs.observation_table() in flockenv.FlockEnv.__doc__.replace("\n    ", "\n")


# --- one observation contract; the episode's frame; the operator's commands ----------

CONTRACT = dict(obs_contract=True, n_agents=9)


def test_under_the_contract_every_scenario_has_the_same_layout():
    from flockenv.scenarios import scenario_task

    layouts = {name: obs_layout(flockenv.make_config(name, **CONTRACT))
               for name in list_scenarios() if not scenario_task(name).fields}
    first = next(iter(layouts.values()))
    assert all(lay == first for lay in layouts.values())
    assert {"target_mask", "wall_mask", "obstacle_mask", "r0", "v_flock", "formation",
            "v_rot"} <= set(first)


@pytest.mark.parametrize("name, overrides, onehot, v_rot", [
    ("flocking", {}, [0, 0, 0], 0.0), ("tracking", {}, [1, 0, 0], 0.0),
    ("fig6-ring", {}, [0, 1, 0], 2.0), ("fig6-line", {}, [0, 0, 1], 0.0),
    ("tracking", {"formation": "ring", "v_rot": 1.5}, [0, 1, 0], 1.5),
    ("tracking", {"formation": "line", "v_rot": 1.5}, [0, 0, 1], 0.0)])
def test_the_contract_observes_the_commanded_formation(name, overrides, onehot, v_rot):
    env = flockenv.parallel_env(name, **CONTRACT, **overrides)
    obs, _ = env.reset(seed=1)
    lay = env.obs_layout
    for o in obs.values():
        assert o[lay["formation"]].tolist() == onehot
        assert o[lay["v_rot"]][0] == pytest.approx(v_rot / env.config.physics.v_max)
    # outside the contract a config's own formation is a constant: not observed
    assert "formation" not in flockenv.parallel_env(name, n_agents=9, **overrides).obs_layout


@pytest.mark.parametrize("name, target, wall", [("flocking", 0, 1), ("tracking", 1, 0),
                                               ("fig5", 1, 0), ("fig7", 0, 1)])
def test_absent_fields_are_zero_with_their_mask_zero(name, target, wall):
    env = flockenv.parallel_env(name, **CONTRACT)
    obs, _ = env.reset(seed=1)
    for _ in range(10):
        obs, *_ = env.step({a: np.zeros(2) for a in env.agents})
    lay = env.obs_layout
    o = np.stack(list(obs.values()))
    assert (o[:, lay["wall_mask"]] == wall).all() and (o[:, lay["obstacle_mask"]] == 0).all()
    assert (o[:, lay["obstacle"]] == 0).all() and (o[:, lay["obstacle_distance"]] == 0).all()
    if not wall:
        assert (o[:, lay["wall"]] == 0).all() and (o[:, lay["wall_distance"]] == 0).all()
    if not target:  # no arena-centre anchor in a self-propelled task
        assert (o[:, lay["target"]] == 0).all() and (o[:, lay["target_mask"]] == 0).all()
    else:
        assert (o[:, lay["target_mask"]] == 1).all()
    cfg = env.config
    np.testing.assert_allclose(o[:, lay["r0"]], cfg.task.r0_at(env.core.time())[0] / 25.0, rtol=1e-6)
    np.testing.assert_allclose(o[:, lay["v_flock"]], cfg.task.v_flock / cfg.physics.v_max, rtol=1e-6)


def test_the_law_flies_the_same_under_the_contract():
    from flockenv.baselines import VasarhelyiPolicy
    from flockenv.rollout import rollout

    for name in ("flocking", "fig5"):
        plain = flockenv.make_config(name, max_seconds=30.0)
        a = rollout(plain, VasarhelyiPolicy(plain), [0, 1], record=True)
        b = rollout(plain.replace(obs_contract=True), VasarhelyiPolicy(plain.replace(obs_contract=True)),
                    [0, 1], record=True)
        # (r0 and v_flock are then read from the float32 observation: rounding only)
        np.testing.assert_allclose(a.positions, b.positions, atol=1e-4)


def test_the_episode_frame_turns_what_is_observed_and_acted_but_not_the_world():
    cfg = flockenv.make_config("flocking", obs_frame="episode")
    world = BatchedFlock(cfg.replace(obs_frame="world"), batch_size=3)
    turned = BatchedFlock(cfg, batch_size=3)
    ow, ot = world.reset([4, 5, 6]), turned.reset([4, 5, 6])
    np.testing.assert_array_equal(world.state.pos, turned.state.pos)  # the same start
    R = turned.episode.frames
    assert (R == R[:, :1]).all()  # one frame a flock
    assert len({round(float(np.arctan2(r[0, 1, 0], r[0, 0, 0])), 6) for r in R}) == 3
    lay = turned.layout
    for name in ("own_velocity", "wall", "neighbor_rel_pos"):
        w = ow[..., lay[name]].reshape(3, 10, -1, 2)
        np.testing.assert_allclose(ot[..., lay[name]].reshape(3, 10, -1, 2),
                                   np.einsum("bnkd,bnde->bnke", w, R), atol=1e-6)
    np.testing.assert_array_equal(ot[..., lay["neighbor_age"]], ow[..., lay["neighbor_age"]])
    # an action given in the frame is the world action turned
    act_world = np.random.default_rng(0).uniform(-0.7, 0.7, (3, 10, 2))
    world.step(act_world)
    turned.step(np.einsum("bnd,bnde->bne", act_world, R))
    np.testing.assert_allclose(world.state.pos, turned.state.pos, atol=1e-9)
    again = BatchedFlock(cfg, batch_size=1)
    again.reset([5])
    np.testing.assert_array_equal(again.episode.frames[0], R[1])  # drawn from the seed


def test_a_world_frame_route_is_of_no_use_in_the_episode_frame():
    from flockenv.rollout import rollout

    class East:
        def act_batch(self, obs):
            return np.tile([1.0, 0.0], (len(obs), 1))

    def resultant(cfg):
        r = rollout(cfg, East(), range(12), record=True)
        v = r.velocities[-1, :, :10].mean(1)
        u = v / np.linalg.norm(v, axis=-1, keepdims=True)
        return np.linalg.norm(u.mean(0))

    cfg = flockenv.make_config("flocking", arena_shape="none", max_seconds=10.0)
    assert resultant(cfg) > 0.99
    assert resultant(cfg.replace(obs_frame="episode")) < 0.6
    # with a frame per agent, such a flock is not even ordered
    r = rollout(cfg.replace(obs_frame="agent"), East(), range(6))
    assert np.mean([s["phi_mean"] for s in r.summaries]) < 0.3
    assert np.mean([s["phi_mean"] for s in rollout(cfg, East(), range(6)).summaries]) > 0.9


def test_a_frame_per_agent_leaves_the_law_as_it_is():
    from flockenv.baselines import VasarhelyiPolicy
    from flockenv.rollout import rollout

    cfg = flockenv.make_config("flocking", max_seconds=20.0)
    a = rollout(cfg, VasarhelyiPolicy(cfg), [0, 1], record=True)
    turned = cfg.replace(obs_frame="agent")
    b = rollout(turned, VasarhelyiPolicy(turned), [0, 1], record=True)
    np.testing.assert_allclose(a.positions, b.positions, atol=1e-3)  # (float32 rounding)


def test_commanded_r0_and_speed_are_drawn_for_each_episode_and_observed():
    from flockenv.baselines import VasarhelyiPolicy
    from flockenv.rollout import rollout

    cfg = flockenv.make_config("flocking", r0_range=(6.0, 14.0), v_flock_range=(1.0, 3.0),
                               max_seconds=60.0)
    core = BatchedFlock(cfg, batch_size=4)
    obs = core.reset(range(4))
    r0, v = core.episode.r0.copy(), core.episode.v_flock.copy()
    assert len(set(r0)) == 4 and (6 <= r0).all() and (r0 <= 14).all() and (1 <= v).all() and (v <= 3).all()
    np.testing.assert_allclose(obs[:, 0, core.layout["r0"]][:, 0], r0 / 25.0, rtol=1e-6)
    np.testing.assert_allclose(obs[:, 0, core.layout["v_flock"]][:, 0], v / 6.0, rtol=1e-6)
    tr = core.step(np.zeros((4, 10, 2)))
    speed = np.linalg.norm(core.state.vel[:, :10], axis=-1)
    np.testing.assert_allclose(tr.terms["speed"], -0.5 * np.abs(speed - v[:, None]) / 6.0, rtol=1e-12)
    res = rollout(cfg, VasarhelyiPolicy(cfg), range(4))
    speeds = np.array([s["mean_speed"] for s in res.summaries])
    one = BatchedFlock(cfg, batch_size=1)
    v_drawn = []
    for s in range(4):
        from flockenv.engine import episode_seed
        one.reset([episode_seed(np.random.SeedSequence(s), 0)])
        v_drawn.append(one.episode.v_flock[0])
    np.testing.assert_allclose(speeds, v_drawn, atol=0.35)  # the law flies the commanded speed
    with pytest.raises(ValueError, match="r0_range"):
        flockenv.make_config("flocking", r0_range=(5.0, 1.0))
    with pytest.raises(ValueError, match="exclude"):
        flockenv.make_config("fig6-ring", r0_range=(5.0, 9.0))
