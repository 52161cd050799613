"""Benchmark v2: the whole task scored, win rule v2, the speed control, the references."""

import json
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("rliable")

from flockenv import scoring  # noqa: E402
from flockenv.benchmark import rule, section  # noqa: E402
from flockenv.benchmark.report import scorecard  # noqa: E402
from flockenv.benchmark.run import run_benchmark, versus, with_references  # noqa: E402
from flockenv.benchmark.suites import DEFAULT_SUITE, V1, V2, get_suite  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
PUBLISHED = ROOT / "docs" / "benchmark" / "v2"


# ------------------------------------------------------------------------ the rule
@pytest.mark.parametrize("ci, better, tol, expected", [
    ((0.03, 0.10), +1, 0.02, "better"),     # entirely above +tol
    ((0.01, 0.10), +1, 0.02, "same"),       # reaches into the tolerance
    ((0.02, 0.10), +1, 0.02, "same"),       # on its edge: not beyond it
    ((-0.10, -0.03), +1, 0.02, "worse"),
    ((-0.10, -0.01), +1, 0.02, "same"),
    ((-0.10, -0.03), -1, 0.02, "better"),   # lower is better: a fall is a gain
    ((0.03, 0.10), -1, 0.02, "worse"),
    ((0.001, 0.002), -1, 0.0, "worse"),     # no tolerance: any sure rise of collisions
    ((-0.02, 0.05), +1, 0.0, "same"),       # the CI straddles 0
])
def test_a_score_is_better_or_worse_only_beyond_its_tolerance(ci, better, tol, expected):
    assert rule.verdict(ci, better, tol) == expected


@pytest.mark.parametrize("verdicts, expected", [
    (["better", "same", "same"], "win"),
    (["same", "worse"], "lose"),
    (["better", "worse", "same"], "split"),
    (["same", "same"], "tie"),
    (["better"], "win"),
])
def test_the_outcome_of_a_condition_reads_every_score(verdicts, expected):
    assert rule.outcome_of(verdicts) == expected


def test_the_rule_refuses_what_is_not_an_interval_a_direction_or_a_verdict():
    with pytest.raises(ValueError, match="ci must be an interval"):
        rule.verdict((0.2, 0.1), +1, 0.0)
    with pytest.raises(ValueError, match="better must be"):
        rule.verdict((0.1, 0.2), 0, 0.0)
    with pytest.raises(ValueError, match="tolerance must be >= 0"):
        rule.verdict((0.1, 0.2), 1, -0.1)
    with pytest.raises(ValueError, match="verdicts must be"):
        rule.outcome_of([])
    with pytest.raises(ValueError, match="verdicts must be"):
        rule.outcome_of(["better", "best"])


@pytest.mark.parametrize("ratio, flagged", [(1.16, True), (1.15, False), (1.0, False),
                                            (0.86, False), (0.84, True), (1.75, True),
                                            (None, False)])
def test_the_speed_control_flags_more_than_15_percent_off_the_command(ratio, flagged):
    flags = rule.speed_flags(ratio)
    assert bool(flags) == flagged
    if flagged:
        assert "ignores the commanded speed" in flags[0] and f"{ratio:.2f}×" in flags[0]


def test_versus_pairs_every_deciding_score_with_its_direction_and_tolerance():
    n = 6
    ref = {"phi": [0.5] * n, "speed_error": [0.10] * n, "collisions": [0.0] * n,
           "target_distance": [5.0] * n}
    a = {"phi": [0.8] * n,                    # +0.3: better
         "speed_error": [0.11] * n,           # +0.01 in a lower-is-better score: in the tolerance
         "collisions": [0.0] * n,             # the same
         "target_distance": [8.0] * n}        # +3 m, lower is better: worse
    out = versus(a, ref, ["phi", "speed_error", "collisions"])
    assert out["outcome"] == "win" and out["better"] == ["phi"] and out["worse"] == []
    assert out["scores"]["phi"]["mean"] == pytest.approx(0.3)
    assert out["scores"]["speed_error"]["verdict"] == "same"
    full = versus(a, ref, ["phi", "speed_error", "collisions", "target_distance"])
    assert full["outcome"] == "split" and full["worse"] == ["target_distance"]
    a_fast = {**a, "speed_error": [0.5] * n}
    assert versus(a_fast, ref, ["speed_error"])["outcome"] == "lose"
    with pytest.raises(ValueError, match="one number per seed"):
        versus({"phi": [0.1]}, ref, ["phi"])


# ------------------------------------------------------------------------ the suite
def test_v2_holds_v1s_conditions_in_v1s_seed_blocks_and_appends_the_new_ones():
    assert DEFAULT_SUITE == "v2" and get_suite().version == "v2"
    assert V2.scores == "task" and V1.scores == "v1"
    for k, c in enumerate(V1.conditions):
        c2 = V2.conditions[k]
        assert (c2.name, c2.scenario, c2.overrides, c2.seconds) == (c.name, c.scenario,
                                                                   c.overrides, c.seconds)
        assert V2.seeds_of(c2) == V1.seeds_of(c)
    new = [c.name for c in V2.conditions[len(V1.conditions):]]
    assert new == ["fig6-line", "tracking-fast", "obstacle-field", "predator", "size-1000",
                   "flight-3d"]
    big = V2.conditions[V2.index("size-1000")]
    assert big.overrides["n_agents"] == 1000 and len(V2.seeds_of(big)) == 3
    assert V2.references[0] == "vasarhelyi"


def test_a_suite_of_ones_own_is_one_registration_and_every_command_finds_it():
    from flockenv.benchmark.pin import digests
    from flockenv.benchmark.suite import CONTROL_RADIO, CONTROL_ROUTE, Suite, condition
    from flockenv.benchmark.suites import SUITES, register_suite
    mine = Suite(name="my-suite", version="mine-1", seeds=2, seconds=10.0, quick_seeds=1,
                 quick_seconds=5.0, conditions=(
                     condition("windy", "noise", noise_sigma=1.0, quick=True),
                     condition("deaf", "controls", control=CONTROL_RADIO, comm_range=0.001),
                     condition("route", "controls", control=CONTROL_ROUTE, seeds=4,
                               arena_shape="none")))
    register_suite(mine)
    try:
        assert get_suite("mine-1") is mine and list(SUITES)[:2] == ["v1", "v2"]
        assert [c.name for c in mine.select(quick=True)] == ["windy", "deaf", "route"]
        assert set(digests(mine)) == {"windy", "deaf", "route"}
        with pytest.raises(ValueError, match="already registered"):
            register_suite(mine)
    finally:
        SUITES.pop("mine-1")
    with pytest.raises(ValueError, match="--suite must be one of"):
        get_suite("mine-1")
    with pytest.raises(ValueError, match="must be a flockenv.benchmark.suite.Suite"):
        register_suite({"version": "v3"})


# ------------------------------------------------------------------------ flights
def test_a_law_told_to_fly_faster_is_flagged_and_loses_on_speed(monkeypatch):
    monkeypatch.syspath_prepend(str(ROOT / "examples" / "outside_policy"))
    doc = run_benchmark(["fast_law:make"], suite=with_references("v2", ["vasarhelyi"]),
                        conditions="nominal", seeds=4, seconds=30.0, progress=False)
    fast, law = doc["overall"]["fast_law:make"], doc["overall"]["vasarhelyi"]
    assert fast["ignores_speed"] and any("ignores the commanded speed" in f for f in fast["flags"])
    assert fast["speed_ratio"] > 1.5 and not law["ignores_speed"]
    vs = doc["scores"]["nominal"]["fast_law:make"]["vs"]["vasarhelyi"]
    assert "speed_error" in vs["worse"] and vs["outcome"] in ("lose", "split")
    assert doc["strongest_reference"] == "vasarhelyi"
    md = scorecard(doc)
    assert "ignores the commanded speed" in md and "## Win rule v2" in md
    assert "## The win rule" not in md   # v1's text is not printed on a v2 scorecard


def test_a_model_of_another_dimension_is_reported_unable_and_loses():
    doc = run_benchmark(["pretrained"], suite=with_references("v2", ["vasarhelyi"]),
                        conditions="flight-3d", seeds=2, seconds=2.0, progress=False)
    row = doc["scores"]["flight-3d"]["pretrained"]
    assert "dim=2" in row["unable"] and row["vs"]["vasarhelyi"]["outcome"] == "lose"
    o = doc["overall"]["pretrained"]
    assert o["lose"] == 1 and o["unable"] == ["flight-3d"]
    assert "cannot fly flight-3d" in scorecard(doc)
    # the law flies 3D: a row of scores, in three dimensions
    c = next(c for c in doc["conditions"] if c["name"] == "flight-3d")
    law = c["results"]["vasarhelyi"]["per_seed"]
    assert len(law["heading"][0]) == 3


def test_the_strongest_reference_is_the_one_with_the_highest_fitness():
    doc = run_benchmark(["random"], suite=with_references("v2", ["zero", "vasarhelyi"]),
                        conditions="nominal", seeds=3, seconds=20.0, progress=False)
    fit = {r: doc["overall"][r]["iqm_fitness"]["mean"] for r in ("zero", "vasarhelyi")}
    assert fit["vasarhelyi"] > fit["zero"] and doc["strongest_reference"] == "vasarhelyi"
    assert doc["references"] == ["zero", "vasarhelyi"]
    # every outcome is against the strongest; the results hold those against each
    assert set(doc["scores"]["nominal"]["random"]["vs"]) == {"zero", "vasarhelyi"}
    assert "win" not in doc["overall"]["vasarhelyi"] and "win" in doc["overall"]["zero"]
    md = scorecard(doc)
    assert "The strongest analytic reference is `vasarhelyi`" in md
    for s in scoring.SCORES:   # the table of scores gives every tolerance
        assert f"(`{s.key}`) |" in md
    assert section("Win rule v2").split(".")[1].strip() in md


def test_every_condition_records_the_scores_it_has_and_those_that_decide():
    doc = run_benchmark(["zero"], suite=with_references("v2", ["vasarhelyi"]),
                        conditions="tracking,fig6-ring", seeds=2, seconds=8.0, progress=False)
    c = {x["name"]: x for x in doc["conditions"]}
    assert "target_distance" in c["tracking"]["deciding"] and "speed_error" not in c["tracking"]["applicable"]
    assert "phi" not in c["fig6-ring"]["deciding"] and "ring_error" in c["fig6-ring"]["deciding"]
    per_seed = c["tracking"]["results"]["zero"]["per_seed"]
    assert set(c["tracking"]["applicable"]) <= set(per_seed)


# ------------------------------------------------------------------------ published
def _published():
    path = PUBLISHED / "results.json"
    if not path.is_file():
        pytest.fail(f"{path} is missing: the published v2 run")
    return json.loads(path.read_text(encoding="utf-8"))


def test_the_published_v2_run_flags_the_fast_law_and_not_the_shipped_policy():
    doc = _published()
    assert doc["suite"]["version"] == "v2" and not doc["suite"]["quick"]
    assert doc["suite"]["seeds"] is None and doc["suite"]["seconds"] is None
    shipped = doc["overall"]["pretrained"]
    assert not shipped["ignores_speed"] and not shipped["shortcut"]   # all three controls pass
    assert doc["overall"]["fast_law:make"]["ignores_speed"]
    assert not any(doc["overall"][r]["ignores_speed"] or doc["overall"][r]["shortcut"]
                   for r in doc["references"])


def test_on_the_published_run_the_shipped_policy_beats_the_strongest_reference():
    """Wins at least as many conditions as it loses, with fewer collisions overall."""
    doc = _published()
    ref, shipped = doc["strongest_reference"], doc["overall"]["pretrained"]
    assert ref == "vasarhelyi-tuned"
    assert shipped["win"] >= shipped["lose"]
    assert shipped["collisions"]["mean"] < doc["overall"][ref]["collisions"]["mean"]


def test_on_the_published_run_the_law_still_holds_the_formations_better():
    """The README says it plainly: in the target and formation tasks the shipped policy wins
    none, and is worse than the strongest reference in some of their scores."""
    doc = _published()
    ref = doc["strongest_reference"]
    for name in ("tracking", "tracking-fast", "fig5-grid", "fig6-ring", "fig6-line"):
        vs = doc["scores"][name]["pretrained"]["vs"][ref]
        assert vs["outcome"] != "win", (name, vs)
        assert vs["worse"], name   # and the scorecard says in what


def test_the_published_run_flies_three_training_seeds_of_the_shipped_recipe():
    doc = _published()
    trained = {p["label"]: p["trained"] for p in doc["policies"] if p.get("trained")}
    assert sorted(t["seed"] for t in trained.values()) == [0, 1, 2]
    assert len({(t["recipe"], t["setup"]) for t in trained.values()}) == 1
    assert trained["pretrained"]["seed"] == 0


def test_a_run_reuses_the_cells_an_earlier_run_flew_the_same_way():
    suite = with_references("v2", ["vasarhelyi"])
    first = run_benchmark(["zero"], suite=suite, conditions="nominal", seeds=2, seconds=4.0,
                          progress=False)
    again = run_benchmark(["zero", "random"], suite=suite, conditions="nominal", seeds=2,
                          seconds=4.0, progress=False, reuse=first)
    fresh = run_benchmark(["zero", "random"], suite=suite, conditions="nominal", seeds=2,
                          seconds=4.0, progress=False)
    cells = again["reused"]["cells"]
    assert ["nominal", "zero"] in cells and ["nominal", "vasarhelyi"] in cells
    assert not any(label == "random" for _, label in cells)   # a new policy is flown
    assert again["scores"] == fresh["scores"] and again["overall"] == fresh["overall"]
    # other seeds: only the route control, which flies its own 16 whatever the run asks
    other = run_benchmark(["zero"], suite=suite, conditions="nominal", seeds=3, seconds=4.0,
                          progress=False, reuse=first)
    assert {name for name, _ in other["reused"]["cells"]} == {"shared-route"}
    with pytest.raises(ValueError, match="other package versions"):
        run_benchmark(["zero"], suite=suite, conditions="nominal", seeds=2, seconds=4.0,
                      progress=False, reuse={**first, "versions": {"numpy": "0.0"}})


def test_a_model_s_cells_are_reused_only_while_its_files_are_the_same(tmp_path):
    import shutil

    from flockenv.baselines import PRETRAINED_DIR

    run = tmp_path / "run"
    shutil.copytree(PRETRAINED_DIR / "shortcut-ppo-flocking", run)
    suite = with_references("v2", ["zero"])
    kw = dict(suite=suite, conditions="nominal", seeds=2, seconds=4.0, progress=False)
    first = run_benchmark([str(run)], **kw)
    assert {p["label"]: p["digest"] for p in first["policies"]}["zero"] is None
    again = run_benchmark([str(run)], reuse=first, **kw)
    assert ["nominal", "ppo:run"] in again["reused"]["cells"]
    # the same folder, other weights: flown again, never taken from the earlier run
    with np.load(run / "policy.npz") as z:
        arrays = {k: z[k] for k in z.files}
    key = next(k for k, a in arrays.items() if a.dtype.kind == "f" and a.size)
    arrays[key] = arrays[key] + 1.0
    np.savez(run / "policy.npz", **arrays)
    other = run_benchmark([str(run)], reuse=first, **kw)
    assert not any(label == "ppo:run" for _, label in other["reused"]["cells"])
    assert ["nominal", "zero"] in other["reused"]["cells"]


def test_the_scorecard_sets_the_training_seeds_of_a_recipe_side_by_side(tmp_path):
    import shutil

    from flockenv.baselines import PRETRAINED_DIR

    runs = []
    for seed in (0, 1, 2):
        run = tmp_path / f"seed{seed}"
        shutil.copytree(PRETRAINED_DIR / "shortcut-ppo-flocking", run)
        record = json.loads((run / "run.json").read_text())
        record["args"].update(recipe="my-recipe", seed=seed)
        (run / "run.json").write_text(json.dumps(record))
        runs.append(str(run))
    other = tmp_path / "other"   # the same recipe with another argument: not one of the seeds
    shutil.copytree(runs[0], other)
    record = json.loads((other / "run.json").read_text())
    record["args"]["learning_rate"] = 1.0
    (other / "run.json").write_text(json.dumps(record))
    doc = run_benchmark([*runs, str(other)], suite=with_references("v2", ["zero"]),
                        conditions="nominal", seeds=2, seconds=4.0, progress=False)
    text = scorecard(doc)
    section_ = text[text.index("## Training seeds"):text.index("## Conditions")]
    rows = [line for line in section_.splitlines() if line.startswith("| my-recipe")]
    assert [r.split(" | ")[1] for r in rows] == ["0", "1", "2", "**median of 3**"]
    assert "ppo:other" not in section_
    wins = sorted(doc["overall"][f"ppo:seed{s}"]["win"] for s in (0, 1, 2))
    assert rows[-1].split(" | ")[3] == f"{wins[1]:g}"


def test_the_command_prints_every_score_of_every_condition(tmp_path, capsys):
    from flockenv.app.cli import main

    out = tmp_path / "out"
    assert main(["benchmark", "zero", "--references", "vasarhelyi", "--conditions", "tracking",
                 "--seeds", "2", "--seconds", "4", "--out", str(out)]) == 0
    printed = capsys.readouterr().out
    assert "# Scorecard: flockenv-suite v2" in printed and "**Verdict.**" in printed
    assert "## Scores (mean [95 % CI] over seeds" in printed
    assert "| tracking | zero |" in printed and "## Win rule v2" not in printed
    doc = json.loads((out / "results.json").read_text())
    assert doc["references"] == ["vasarhelyi"] and doc["command"].startswith("flockenv benchmark")
    assert main(["benchmark", "zero", "--references", " , ", "--out", str(tmp_path / "o")]) == 2
    assert "--references must name at least one policy" in capsys.readouterr().err


def test_the_seed_table_gives_the_median_seed_not_the_mean_or_the_best():
    from flockenv.benchmark.report import _seed_rows

    def overall(win, phi):
        return {"win": win, "lose": 1, "tie": 0, "split": 2, "iqm_phi": {"mean": phi},
                "iqm_fitness": {"mean": phi}, "collisions": {"mean": 0.01},
                "speed_ratio": 1.0, "radio_off_phi": 0.0, "route_resultant": 0.2}

    trained = [{"recipe": "r", "seed": s, "setup": "x"} for s in (0, 1, 2)]
    doc = {"references": ["law"],
           "policies": [{"label": f"p{s}", "trained": t} for s, t in enumerate(trained)],
           "overall": {"p0": overall(1, 0.50), "p1": overall(5, 0.90), "p2": overall(2, 0.60)}}
    median = next(line for line in _seed_rows(doc) if "median of 3" in line).split(" | ")
    assert median[3] == "2" and median[7] == "0.60"


def test_the_median_training_seed_wins_as_many_as_it_loses_with_fewer_collisions():
    """The README's claim for the recipe, over its three published training seeds."""
    doc = _published()
    ref = doc["strongest_reference"]
    seeds = [doc["overall"][p["label"]] for p in doc["policies"] if p.get("trained")]
    assert len(seeds) == 3
    median = {k: float(np.median([o[k] for o in seeds])) for k in ("win", "lose")}
    collisions = float(np.median([o["collisions"]["mean"] for o in seeds]))
    assert median["win"] >= median["lose"]
    assert (median["win"], median["lose"]) == (23, 4)   # as the README says
    assert collisions < doc["overall"][ref]["collisions"]["mean"]
    speed = float(np.median([o["speed_ratio"] for o in seeds]))
    assert abs(speed - 1.0) < 0.15                      # and keeps the commanded speed


def test_reuse_reads_the_published_results_and_refuses_a_document_over_its_cap(tmp_path,
                                                                             monkeypatch):
    from flockenv.app.cli import _reused
    from flockenv.training import limits

    path = PUBLISHED / "results.json"
    assert path.stat().st_size > limits.MAX_RECORD_BYTES   # bigger than a run record may be
    assert _reused(str(path))["suite"]["version"] == "v2"
    monkeypatch.setattr(limits, "MAX_RESULTS_BYTES", 1024)
    with pytest.raises(ValueError, match="larger than"):
        _reused(str(path))
