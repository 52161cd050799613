"""The benchmark: its suite, its rule, and that a shortcut cannot pass it."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("rliable")

import flockenv  # noqa: E402
from flockenv import benchmark  # noqa: E402
from flockenv.app.cli import main  # noqa: E402
from flockenv.benchmark import rule  # noqa: E402
from flockenv.evaluation import stats  # noqa: E402
from flockenv.evaluation.fly import SCORES, fly, resultant  # noqa: E402
from flockenv.benchmark.policies import LAW, build, contender, contenders  # noqa: E402
from flockenv.benchmark.report import scorecard, write_outputs  # noqa: E402
from flockenv.benchmark.run import run_benchmark, versus_law  # noqa: E402
from flockenv.benchmark.suite import CONTROL_RADIO, CONTROL_ROUTE, EVAL_SEED_BASE  # noqa: E402
from flockenv.benchmark.suites import V1, get_suite  # noqa: E402
from flockenv.rollout import rollout  # noqa: E402
from flockenv.training.policy import PRETRAINED, load_policy  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
#: the first shipped policy, trained without the observation contract
SHORTCUT = str(PRETRAINED.parent / "shortcut-ppo-flocking")


class CirclePolicy:
    """A shortcut: it ignores the radio and flies a fixed circle, (cos wt, sin wt), with t
    from its own step counter; every copter the same, whatever it observes."""

    def __init__(self, config, layout):
        self.dt = config.physics.dt_decision
        self.omega = 2 * np.pi / 40.0
        self.steps = 0

    def reset(self, seeds):
        self.steps = 0

    def act_batch(self, obs):
        t = self.steps * self.dt
        self.steps += 1
        return np.tile([np.cos(self.omega * t), np.sin(self.omega * t)], (len(obs), 1))


# ------------------------------------------------------------------------ the rule
def _per_seed(phi, collisions):
    return {"phi": list(phi), "collisions": list(collisions)}


def test_the_win_rule_on_hand_made_numbers():
    rng = np.random.default_rng(3)
    law = _per_seed(0.80 + 0.02 * rng.standard_normal(12), rng.uniform(0.0, 0.2, 12))
    noise = 0.01 * rng.standard_normal(12)
    same_c = law["collisions"]

    def vs(dphi, dc):
        a = _per_seed(np.add(law["phi"], dphi), np.add(law["collisions"], dc))
        return versus_law(a, law)["outcome"]

    assert vs(0.10 + noise, 0.0) == "win"                 # more ordered, same collisions
    assert vs(0.0, -0.1 + 0.01 * noise) == "win"          # as ordered, fewer collisions
    assert vs(-0.10 + noise, 0.0) == "lose"
    assert vs(0.0, 0.5 + noise) == "lose"
    assert vs(noise, 0.0) == "tie"                        # differences straddle 0
    assert vs(0.10 + noise, 0.5 + noise) == "split"       # more ordered, more collisions
    assert vs(-0.10 + noise, -0.05 + 0.1 * noise) == "split"
    a = _per_seed(law["phi"], same_c)
    got = versus_law(a, law)
    assert got["outcome"] == "tie" and got["delta_phi"] == {"mean": 0.0, "lo": 0.0, "hi": 0.0}
    with pytest.raises(ValueError, match="one number per seed"):
        versus_law(_per_seed([0.1], [0.0]), law)


def test_the_four_outcomes_cover_every_pair_of_intervals_exactly_once():
    edges = (-1.0, -0.1, 0.0, 0.1, 1.0)
    cis = [(lo, hi) for lo in edges for hi in edges if lo <= hi]
    for dphi in cis:
        for dc in cis:
            better = (dphi[0] > 0, dc[1] < 0)
            worse = (dphi[1] < 0, dc[0] > 0)
            expected = ("split" if any(better) and any(worse) else "win" if any(better)
                        else "lose" if any(worse) else "tie")
            assert rule.outcome(dphi, dc) == expected
    assert rule.outcome((0.0, 0.0), (0.0, 0.0)) == "tie"
    assert rule.outcome((0.01, 0.2), (0.0, 0.0)) == "win"
    assert rule.outcome((-0.3, -0.01), (-0.2, -0.1)) == "split"
    with pytest.raises(ValueError, match="lo <= hi"):
        rule.outcome((0.2, 0.1), (0.0, 0.0))


def test_the_flag_thresholds_and_the_heading_resultant():
    assert rule.shortcut_flags(0.0, 0.2) == []
    assert len(rule.shortcut_flags(0.31, 0.61)) == 2
    assert rule.shortcut_flags(None, None) == []
    assert resultant([[1.0, 0.0]] * 5) == pytest.approx(1.0)
    assert resultant([[1.0, 0.0], [-1.0, 0.0]]) == pytest.approx(0.0)
    # independent uniform headings: about sqrt(pi / 4n), rarely above the threshold
    rng = np.random.default_rng(0)
    n = 16
    angles = rng.uniform(0, 2 * np.pi, (4000, n))
    r = np.hypot(np.cos(angles).mean(1), np.sin(angles).mean(1))
    assert r.mean() == pytest.approx(np.sqrt(np.pi / (4 * n)), rel=0.05)
    assert (r > rule.ROUTE_RESULTANT_MAX).mean() < 0.01


def test_the_intervals_are_rliables_and_the_same_for_the_same_numbers():
    from rliable import library

    x = np.random.default_rng(1).random((16, 3))
    np.random.seed(7)
    before = np.random.get_state()[1].copy()
    first = stats.mean_intervals(x)
    assert np.array_equal(np.random.get_state()[1], before)   # the global generator untouched
    assert stats.mean_intervals(x) == first
    np.random.seed(stats.BOOTSTRAP_SEED)
    point, ci = library.get_interval_estimates({"x": x}, lambda s: s.mean(axis=0),
                                               reps=stats.REPS)
    assert [m for m, _, _ in first] == pytest.approx(list(point["x"]))
    assert np.allclose([(lo, hi) for _, lo, hi in first], np.transpose(ci["x"]))
    for m, lo, hi in first:
        assert lo < m < hi
    iqm = stats.iqm_interval({"a": x, "b": x + 1.0})
    assert iqm["b"][0] == pytest.approx(iqm["a"][0] + 1.0)


# ------------------------------------------------------------------------ the suite
def test_the_suite_has_its_conditions_seeds_and_frames():
    s = get_suite("v1")
    names = {c.name for c in s.conditions}
    for need in ("nominal", "delay-0", "delay-0.5", "delay-1", "delay-1.5", "delay-2", "gps-0",
                 "gps-2", "gps-4", "noise-0.8", "loss-25", "loss-50", "outages", "size-5",
                 "size-30", "size-100", "open-space", "square-80", "circle-40", "ring",
                 "obstacle", "dense-start", "sparse-start", "r0-drawn", "speed-drawn",
                 "long-flight", "tracking", "fig5-grid", "fig6-ring", "lost-30",
                 "radio-faults", "gps-jumps", "radio-off", "shared-route"):
        assert need in names
    seen = set()
    for c in s.conditions:
        seeds = s.seeds_of(c)
        assert min(seeds) >= EVAL_SEED_BASE and not seen & set(seeds)
        seen |= set(seeds)
        cfg = flockenv.make_config(c.scenario, **s.overrides_of(c))
        assert cfg.obs.obs_contract
        assert cfg.obs.obs_frame == ("world" if c.control else "agent")
        assert cfg.max_seconds >= 120.0 and s.seconds_of(c, quick=True) == 60.0
    assert s.control(CONTROL_RADIO).overrides["comm_range"] == 0.001
    assert s.control(CONTROL_ROUTE).overrides["arena_shape"] == "none"
    assert s.seeds_of(s.conditions[2]) == list(range(12_000, 12_016))
    # the docstring's counts are the table's
    scored = [c for c in s.conditions if not c.control]
    quick = [c for c in s.select(quick=True) if not c.control]
    doc = benchmark.section("The suite")
    assert f"{len(scored)} scored conditions and 2 controls, {s.seeds} seeds" in doc
    assert f"--quick` flies {len(quick)} scored conditions" in doc.replace("``", "`")
    assert len(s.select(quick=True)) == len(quick) + 2
    flags = benchmark.section("Controls and the shortcut flag")
    assert f"above {rule.RADIO_PHI_MAX}" in flags and f"above {rule.ROUTE_RESULTANT_MAX}" in flags


def test_conditions_are_selected_by_pattern_with_the_controls_always():
    names = [c.name for c in V1.select("delay-*,open-space")]
    assert names == ["delay-0", "delay-0.5", "delay-1", "delay-1.5", "delay-2", "open-space",
                     "radio-off", "shared-route"]
    assert [c.name for c in V1.select("gps")][:3] == ["gps-0", "gps-2", "gps-4"]
    with pytest.raises(ValueError, match="matches no scored condition"):
        V1.select("nothing-like-it")
    with pytest.raises(ValueError, match="--suite must be one of"):
        get_suite("v0")
    # the route control keeps the seeds its heading test is calibrated on
    assert len(V1.seeds_of(V1.control(CONTROL_ROUTE), quick=True, n=2)) == 16
    assert len(V1.seeds_of(V1.conditions[0], quick=True)) == 4
    with pytest.raises(ValueError, match="seeds must be in"):
        V1.seeds_of(V1.conditions[0], n=0)


# ------------------------------------------------------------------------ flying
def test_a_cell_flies_the_episodes_of_a_rollout():
    cfg = flockenv.make_config("flocking", obs_contract=True, obs_frame="agent", max_seconds=6.0,
                               r0_range=(6.0, 14.0))
    seeds = [10_000, 10_001, 10_002]
    out = fly(cfg, load_policy(LAW, cfg), seeds)
    ref = rollout(cfg, load_policy(LAW, cfg), seeds)
    assert out["summary"] == ref.summaries
    assert set(SCORES) <= set(out) and all(len(out[k]) == 3 for k in SCORES)
    assert len(set(out["r0"])) == 3 and all(6.0 <= r <= 14.0 for r in out["r0"])
    # nn distance relative to each episode's own r0
    nn = np.array(ref.metrics["nn_mean"]) / np.array(out["r0"])
    assert out["nn_rel"] == pytest.approx(list(nn.mean(0)))
    assert out["collisions"] == pytest.approx(
        [s["collision_events"] / (10 * 6.0 / 60) for s in ref.summaries])
    h = np.array(out["heading"])
    assert h.shape == (3, 2) and np.allclose(np.linalg.norm(h, axis=1), 1.0)


def test_a_shortcut_policy_is_flagged_and_loses_where_the_frame_is_its_own():
    doc = run_benchmark([("circle", CirclePolicy)], suite="v1", conditions="nominal,open-space",
                        seeds=4, seconds=30.0, progress=False)
    circle, law = doc["overall"]["circle"], doc["overall"][LAW]
    assert circle["shortcut"] and len(circle["flags"]) == 2, circle
    assert circle["radio_off_phi"] > 0.9 and circle["route_resultant"] > 0.9
    assert not law["shortcut"], law
    for name in ("nominal", "open-space"):
        assert doc["scores"][name]["circle"]["vs_law"]["outcome"] == "lose"
    assert circle["lose"] == 2 and circle["win"] == 0
    assert [c["name"] for c in doc["conditions"]] == ["nominal", "open-space", "radio-off",
                                                      "shared-route"]
    assert len(doc["conditions"][-1]["seeds"]) == 16


def test_a_model_trained_without_the_contract_flies_it_without_the_fields_it_never_saw():
    cfg = flockenv.make_config("flocking", obs_contract=True, obs_frame="agent")
    with pytest.raises(ValueError, match="never saw"):
        load_policy(SHORTCUT, cfg)
    with pytest.raises(ValueError, match="unseen must be one of"):
        load_policy(SHORTCUT, cfg, unseen="ignore")
    pol = load_policy(SHORTCUT, cfg, unseen="drop")
    assert set(pol.unseen_fields) == {"target_mask", "wall_mask", "obstacle", "obstacle_distance",
                                      "obstacle_mask", "r0", "v_flock", "formation", "v_rot"}
    obs = np.zeros((4, pol.obs_dim), np.float32)
    obs[:, 0] = 0.5
    x = pol.model_input(obs)
    assert x.shape == (4, 63) and np.all(x[:, 0] == 0.5)
    _, notes = build(contender(SHORTCUT), cfg)
    assert notes and "r0, v_flock, formation, v_rot: not given to it" in notes[0]
    assert load_policy(SHORTCUT, flockenv.make_config("flocking")).unseen_fields == ()


def test_policies_are_named_and_bad_ones_refused_before_the_work():
    who = contenders(["random", "vasarhelyi", ("mine", CirclePolicy)])
    assert [w.label for w in who] == [LAW, "random", "mine"]
    cfg = flockenv.make_config("flocking", obs_contract=True)
    for spec, match in (("no_such_module_x:make", "cannot import no_such_module_x"),
                        ("json:no_such_factory", "json has no no_such_factory"),
                        ("json:__doc__", "is not callable"),
                        ("nothing-of-the-kind", "nor package.module:factory")):
        with pytest.raises(ValueError, match=match):
            build(contender(spec), cfg)
    with pytest.raises(ValueError, match="no act_batch"):
        build(contender(("bad", lambda config, layout: object())), cfg)
    with pytest.raises(ValueError, match="its factory failed: ZeroDivisionError"):
        build(contender(("bad", lambda config, layout: 1 / 0)), cfg)
    with pytest.raises(ValueError, match="share the label"):
        contenders(["random", ("random", CirclePolicy)])
    with pytest.raises(ValueError, match="cannot import"):
        run_benchmark(["no_such_module_x:make"], suite="v1", conditions="nominal", seeds=1,
                      seconds=1.0, progress=False)


def test_the_worked_example_of_an_outside_policy_flocks(monkeypatch):
    monkeypatch.syspath_prepend(str(ROOT / "examples" / "outside_policy"))
    doc = run_benchmark(["my_policy:make", "random"], suite="v1", conditions="nominal", seeds=4,
                        seconds=40.0, progress=False)
    mine = doc["scores"]["nominal"]["my_policy:make"]["scores"]
    rand = doc["scores"]["nominal"]["random"]["scores"]
    assert mine["phi"]["lo"] > 0.5 > rand["phi"]["hi"]
    assert mine["collisions"]["mean"] < rand["collisions"]["mean"]
    assert not doc["overall"]["my_policy:make"]["shortcut"]


# ------------------------------------------------------------------------ the command
def test_flock_benchmark_runs_an_outside_policy_from_its_own_module(tmp_path):
    pkg = tmp_path / "pkg"
    pkg.mkdir()
    (pkg / "__init__.py").write_text("")
    (pkg / "mod.py").write_text(
        "import numpy as np\n"
        "class Hover:\n"
        "    def __init__(self, config, layout):\n"
        "        self.dim, self.size = config.physics.dim, layout['neighbor_mask'].stop\n"
        "        self.seeds = None\n"
        "    def reset(self, seeds):\n"
        "        self.seeds = list(seeds)\n"
        "    def act_batch(self, obs):\n"
        "        assert self.seeds and obs.shape[1] >= self.size\n"
        "        return np.zeros((len(obs), self.dim))\n"
        "def make(config, layout):\n"
        "    return Hover(config, layout)\n")
    out = tmp_path / "out"
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([str(tmp_path), str(ROOT)])}
    cmd = [sys.executable, "-m", "flockenv.app.cli", "benchmark", "pkg.mod:make", "--suite", "v1",
           "--conditions", "nominal", "--seeds", "2", "--seconds", "4", "--out", str(out)]
    r = subprocess.run(cmd, capture_output=True, text=True, env=env, cwd=tmp_path)
    assert r.returncode == 0, r.stderr
    assert "| pkg.mod:make |" in r.stdout
    assert "benchmark: 100%" in r.stderr and "copter-steps" in r.stderr   # the progress bar
    doc = json.loads((out / "results.json").read_text())
    assert [p["label"] for p in doc["policies"]] == [LAW, "pkg.mod:make"]
    assert doc["suite"]["name"] == "flockenv-suite" and doc["suite"]["version"] == "v1"
    nominal = doc["conditions"][0]
    assert nominal["seeds"] == [10_000, 10_001]
    assert nominal["config"] == json.loads(json.dumps(flockenv.make_config(
        "flocking", obs_contract=True, obs_frame="agent", max_seconds=4.0).to_dict()))
    per_seed = nominal["results"]["pkg.mod:make"]["per_seed"]
    assert len(per_seed["phi"]) == 2 and "numpy" in doc["versions"] and "rliable" in doc["versions"]
    assert doc["command"].startswith("flockenv benchmark pkg.mod:make")
    for name in ("scorecard.md", "scorecard.png", "profile.png"):
        assert (out / name).stat().st_size > 0
    assert "not the full suite" in (out / "scorecard.md").read_text()
    # a folder that holds a run is refused before any work, unless --force
    again = subprocess.run(cmd, capture_output=True, text=True, env=env, cwd=tmp_path)
    assert again.returncode == 2 and "already holds results.json" in again.stderr


def test_the_command_checks_its_arguments_before_the_work(tmp_path, capsys):
    (tmp_path / "file").write_text("")
    assert main(["benchmark", "random", "--out", str(tmp_path / "file")]) == 2
    assert "is a file, not a folder" in capsys.readouterr().err
    assert main(["benchmark", "random", "--seeds", "0", "--out", str(tmp_path / "o")]) == 2
    assert "--seeds must be from 1 to 1,000" in capsys.readouterr().err
    assert main(["benchmark", "random", "--suite", "v9", "--out", str(tmp_path / "o")]) == 2
    assert "--suite must be one of" in capsys.readouterr().err
    assert main(["benchmark", "random", "--conditions", "zzz", "--out", str(tmp_path / "o")]) == 2
    assert "matches no scored condition" in capsys.readouterr().err
    assert not (tmp_path / "o").exists()


def test_the_scorecard_holds_the_rule_the_flags_and_fairness(tmp_path):
    doc = run_benchmark(["random"], suite="v1", conditions="nominal", seeds=2, seconds=4.0,
                        progress=False)
    write_outputs(doc, tmp_path)
    md = (tmp_path / "scorecard.md").read_text()
    for title in ("## Overall", "## Conditions", "## The win rule", "## Controls and the shortcut flag",
                  "## Fairness", "## What each condition is"):
        assert title in md
    assert benchmark.section("The win rule").split(".")[1].strip() in md
    assert "| random | 0 | " in md and "| vasarhelyi (reference) |" in md
    assert "``" not in md and ":class:" not in md


def test_collisions_overall_are_the_mean_over_the_scored_conditions_and_paired_with_the_law():
    doc = run_benchmark(["random"], suite="v1", conditions="nominal,dense-start", seeds=3,
                        seconds=6.0, progress=False)
    plain = [c for c in doc["conditions"] if not c["control"]]
    assert [c["name"] for c in plain] == ["nominal", "dense-start"]

    def rates(label):
        return np.array([c["results"][label]["per_seed"]["collisions"] for c in plain])

    assert rates("random").sum() > 0  # random flight from a 3 m lattice collides
    for label in (LAW, "random"):
        o = doc["overall"][label]["collisions"]
        assert o["mean"] == pytest.approx(rates(label).mean())
        assert o["lo"] <= o["mean"] <= o["hi"]
    d = doc["overall"]["random"]["delta_collisions"]
    assert d["mean"] == pytest.approx((rates("random") - rates(LAW)).mean())
    assert "delta_collisions" not in doc["overall"][LAW]
    md = scorecard(doc)
    row = next(line for line in md.splitlines() if line.startswith("| random |"))
    assert f"{doc['overall']['random']['collisions']['mean']:.3f} [" in row


def test_the_ray_backend_gives_the_local_table():
    ray = pytest.importorskip("ray")

    kw = dict(policies=["random"], suite="v1", conditions="nominal", seeds=3, seconds=6.0,
              progress=False)
    local = run_benchmark(**kw)
    ray.init(num_cpus=2, include_dashboard=False, log_to_driver=False, configure_logging=False)
    try:
        remote = run_benchmark(**kw, executor="ray")
    finally:
        ray.shutdown()
    assert remote["backend"] == "ray"
    assert remote["scores"] == local["scores"] and remote["overall"] == local["overall"]
    for a, b in zip(local["conditions"], remote["conditions"]):
        assert {k: v["per_seed"] for k, v in a["results"].items()} == \
            {k: v["per_seed"] for k, v in b["results"].items()}
