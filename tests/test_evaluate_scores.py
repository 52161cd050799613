"""The whole-task scores in ``flockenv evaluate`` / ``compare``, in :func:`rollout` and in
the training logs: the same numbers as the benchmark's :func:`fly` on the same episodes."""

import json

import numpy as np
import pytest

import flockenv
from flockenv.app.cli import main
from flockenv.evaluation.compare import compare, evaluate, format_scores_table
from flockenv.evaluation.fly import fly
from flockenv.rollout import Rollout, rollout
from flockenv.scoring import applicable
from flockenv.training.policy import load_policy

PARTS = ("fitness_speed", "fitness_collisions", "fitness_wall", "fitness_correlation",
         "fitness_disconnected", "fitness_cluster")


def tiny(scenario="flocking", **kw):
    return flockenv.make_config(scenario, **{"n_agents": 5, "max_seconds": 10.0, **kw})


@pytest.mark.parametrize("scenario", ["flocking", "fig6-ring"])
def test_evaluate_reports_the_scores_of_fly_on_the_same_episodes(scenario):
    cfg = tiny(scenario)
    r = evaluate("vasarhelyi", cfg, episodes=3, seed=4)
    flown = fly(cfg, load_policy("vasarhelyi", cfg, seed=4), [4, 5, 6], scores="task")
    keys = set(applicable(cfg)) | set(PARTS)
    assert set(r["scores"]) == set(r["per_episode_scores"]) == keys
    for k in keys:
        assert r["per_episode_scores"][k] == flown[k], k
        assert r["scores"][k]["mean"] == pytest.approx(np.mean(flown[k]), rel=1e-12, abs=1e-15)
    # the scores and the summaries come from the same flights
    assert r["per_episode"]["phi_mean"] == r["per_episode_scores"]["phi"]


def test_the_task_keys_follow_the_scenario():
    flocking = evaluate("vasarhelyi", tiny(), episodes=1)["scores"]
    ring = evaluate("vasarhelyi", tiny("fig6-ring"), episodes=1)["scores"]
    assert {"speed_ratio", "speed_error", "at_speed", "outside"} <= set(flocking)
    assert not {"target_distance", "nn_error", "ring_error"} & set(flocking)
    assert {"target_distance", "nn_error", "nn_spread", "ring_error"} <= set(ring)
    assert not {"speed_ratio", "line_error"} & set(ring)


def test_the_fitness_is_the_product_of_its_parts():
    s = evaluate("vasarhelyi", tiny(), episodes=2, seed=1)["per_episode_scores"]
    assert all(0.0 <= f <= 1.0 for f in s["fitness"])
    product = np.prod([s[p] for p in PARTS], axis=0)
    np.testing.assert_allclose(s["fitness"], product, rtol=1e-12)


def test_collisions_are_events_per_copter_minute():
    cfg = tiny(r_collision=8.0)
    r = evaluate("random", cfg, episodes=2, seed=4)
    events = np.array(r["per_episode"]["collision_events"])
    assert events.sum() > 0
    np.testing.assert_allclose(r["per_episode_scores"]["collisions"], events / (5 * 10 / 60))


def test_evaluate_and_compare_are_deterministic_and_fly_identical_seeds():
    cfg = tiny()
    a, b = evaluate("vasarhelyi", cfg, episodes=2, seed=7), evaluate("vasarhelyi", cfg, 2, 7)
    assert a["per_episode_scores"] == b["per_episode_scores"] and a["scores"] == b["scores"]
    doc = compare(["vasarhelyi", "random"], cfg, episodes=2, seed=7)
    assert doc["results"][0]["per_episode_scores"] == a["per_episode_scores"]
    assert doc["results"][1]["scores"]["phi"]["mean"] < a["scores"]["phi"]["mean"]


def test_rollout_keeps_the_scores_only_when_asked_and_changes_nothing_else():
    cfg = tiny()
    plain = rollout(cfg, load_policy("vasarhelyi", cfg), [3, 4])
    kept = rollout(cfg, load_policy("vasarhelyi", cfg), [3, 4], scores=True)
    assert plain.scores is None and set(kept.scores) == set(applicable(cfg)) | set(PARTS)
    assert all(v.shape == (2,) for v in kept.scores.values())
    assert plain.summaries == kept.summaries
    assert all(np.array_equal(plain.metrics[k], kept.metrics[k]) for k in plain.metrics)


def test_a_rollout_in_parts_joins_the_scores_in_seed_order():
    cfg = tiny()
    whole = rollout(cfg, load_policy("vasarhelyi", cfg), [3, 4, 5], scores=True)
    parts = Rollout.join([rollout(cfg, load_policy("vasarhelyi", cfg), s, scores=True)
                          for s in ([3], [4, 5])])
    assert parts.seeds == [3, 4, 5] and set(parts.scores) == set(whole.scores)
    for k, v in whole.scores.items():
        np.testing.assert_array_equal(parts.scores[k], v, err_msg=k)


def test_a_flight_shorter_than_one_sample_is_scored_at_its_end(capsys):
    cfg = tiny(max_seconds=0.4)     # dt_decision 0.2 s: 2 steps, a sample every 5
    r = evaluate("zero", cfg, episodes=1)
    assert "phi_mean" in r["metrics"] and r["scores"]["phi"]["mean"] == r["metrics"]["phi_mean"]["mean"]
    assert np.isfinite(r["scores"]["fitness"]["mean"])
    assert main(["evaluate", "zero", "--episodes", "1", "--set", "max_seconds=0.4"]) == 0
    assert "whole-task scores" in capsys.readouterr().out


def test_the_cli_prints_and_saves_the_scores(tmp_path, capsys):
    js = tmp_path / "e.json"
    assert main(["compare", "vasarhelyi", "zero", "--episodes", "2", "--set", "max_seconds=4",
                 "--set", "n_agents=5", "--json", str(js)]) == 0
    out = capsys.readouterr().out
    scores_table = out[out.index("whole-task scores"):].splitlines()[1:]
    assert len(scores_table) == 4      # heading, rule, one row per policy
    assert scores_table[0].startswith("| policy | Φ | Φ in clusters | speed / command |")
    assert "collisions (/copter-min)" in scores_table[0] and "2018 fitness" in scores_table[0]
    saved = json.loads(js.read_text())["results"]
    assert [r["policy"] for r in saved] == ["vasarhelyi", "zero"]
    mean = saved[0]["scores"]["fitness"]["mean"]
    fit = saved[0]["scores"]["fitness"]
    assert f"{mean:.3f} [{fit['lo']:.3f}, {fit['hi']:.3f}] |" in scores_table[2]
    assert format_scores_table(saved) == "\n".join(scores_table)


def test_the_training_logs_take_only_the_scores_a_summary_gives_exactly():
    callbacks = pytest.importorskip("flockenv.training.callbacks")
    summary = {"phi_mean": 0.5, "collision_events": 3, "seconds": 30.0, "mean_speed": 1.5}
    cfg = tiny(n_agents=4)                                  # v_flock 2 m/s, nobody lost
    assert callbacks.episode_scores(summary, cfg) == {
        "phi": 0.5, "collisions": 1.5, "speed_ratio": 0.75, "speed_error": 0.25}
    lost = callbacks.episode_scores(summary, cfg.replace(faults=[(0, "lost", 5.0)]))
    assert "collisions" not in lost and lost["phi"] == 0.5
    assert "collisions" not in callbacks.episode_scores(summary, cfg.replace(fault_rate_lost=0.01))
    assert "collisions" not in callbacks.episode_scores(
        summary, cfg.replace(fault_lost_fraction=0.2))
    drawn = callbacks.episode_scores(summary, cfg.replace(v_flock_range=(1.0, 3.0)))
    hover = callbacks.episode_scores(summary, tiny("fig6-ring", n_agents=4))
    assert "speed_ratio" not in drawn and "speed_ratio" not in hover and "collisions" in drawn


def test_the_training_logs_agree_with_the_scores_of_the_same_flights():
    callbacks = pytest.importorskip("flockenv.training.callbacks")
    cfg = tiny(r_collision=8.0)
    flown = rollout(cfg, load_policy("random", cfg, seed=4), [4, 5, 6], scores=True)
    logged = [callbacks.episode_scores(s, cfg) for s in flown.summaries]
    assert [d["phi"] for d in logged] == list(flown.scores["phi"])
    np.testing.assert_allclose([d["collisions"] for d in logged], flown.scores["collisions"],
                               rtol=1e-12)
    assert flown.scores["collisions"].sum() > 0
    # the speed ratio of every step, where the flight's score samples once a second
    every_step = flown.metrics["mean_speed"].mean(0) / cfg.task.v_flock
    np.testing.assert_allclose([d["speed_ratio"] for d in logged], every_step, rtol=1e-12)


class _Logger:
    def __init__(self):
        self.records = {}

    def record(self, key, value):
        self.records[key] = value


class _Env:
    def __init__(self, configs):
        self.configs = configs

    def get_attr(self, name, indices=None):
        assert name == "config"
        return self.configs


class _Model:
    num_timesteps = 0

    def __init__(self, env):
        self.env, self.logger = env, _Logger()

    def get_env(self):
        return self.env


def test_the_metrics_callback_logs_one_set_of_scores_per_flock():
    callbacks = pytest.importorskip("flockenv.training.callbacks")
    keep, lose = tiny(n_agents=2), tiny(n_agents=2, faults=[(1, "lost", 5.0)])
    first = {"phi_mean": 0.4, "collision_events": 1, "collision_ratio": 0.0, "nn_mean": 5.0,
             "outside_fraction": 0.0, "mean_speed": 1.0, "seconds": 30.0}
    second = {**first, "phi_mean": 0.8, "mean_speed": 3.0, "collision_events": 5}
    model = _Model(_Env([keep, keep, lose, lose]))
    cb = callbacks.FlockMetricsCallback()
    cb.init_callback(model)
    cb.on_training_start({}, {})
    # slots 0-1 are one flock, 2-3 another (its lost copter's slot carries no summary)
    cb.locals = {"infos": [{"flock": first}, {"flock": first}, {"flock": second}, {"lost": True}]}
    cb.on_step()
    cb.on_rollout_end()
    r = model.logger.records
    assert r["task/phi"] == pytest.approx(0.6) and r["flock/phi_mean"] == pytest.approx(0.6)
    assert r["task/collisions"] == pytest.approx(1.0)   # 1 / (2 copters x 0.5 min); not 5's
    assert r["flock/collision_events"] == pytest.approx(3.0)
    assert r["task/speed_ratio"] == pytest.approx(1.0)         # (0.5 + 1.5) / 2
    assert r["task/speed_error"] == pytest.approx(0.5)         # (0.5 + 0.5) / 2
    assert cb.scores == {}


def test_a_training_logs_the_task_scores_next_to_the_summaries(tmp_path):
    pytest.importorskip("stable_baselines3")
    import csv

    from flockenv.training.train import TrainArgs, train

    out = tmp_path / "run"
    train(TrainArgs(timesteps=640, num_envs=2, n_steps=64, batch_size=640, n_epochs=1,
                    out=str(out), overrides={"max_seconds": 10.0, "n_agents": 5},
                    progress=False, checkpoint_every=640))
    with open(out / "progress.csv") as f:
        rows = [r for r in csv.DictReader(f) if r["flock/phi_mean"]]
    assert rows
    for r in rows:
        assert float(r["task/phi"]) == float(r["flock/phi_mean"])
        assert float(r["task/speed_ratio"]) == pytest.approx(float(r["flock/mean_speed"]) / 2.0)
        assert float(r["task/collisions"]) >= 0.0
