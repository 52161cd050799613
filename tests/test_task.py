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
from flockenv.scenarios import list_scenarios, register, task_for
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
