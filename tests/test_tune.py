"""flockenv tune: the searched boxes, training seeds only, determinism, resuming a stopped
run, the tuned folder as a policy everywhere one is named, and the registry of built-in
policy names."""

import json
import math

import numpy as np
import pytest

pytest.importorskip("cma")

import flockenv.baselines as baselines  # noqa: E402
from flockenv import tuning  # noqa: E402
from flockenv.tuning import search, space  # noqa: E402
from flockenv.baselines import VasarhelyiPolicy  # noqa: E402
from flockenv.evaluation.fly import fly  # noqa: E402
from flockenv.benchmark.policies import build, contender  # noqa: E402
from flockenv.benchmark.suite import EVAL_SEED_BASE  # noqa: E402
from flockenv.benchmark.suites import V2  # noqa: E402
from flockenv.config import make_config  # noqa: E402
from flockenv.training.policy import load_policy, policy_label, read_tuned  # noqa: E402

#: Tiny runs: two conditions, two seeds, 10 s flights, 4 candidates a generation.
TINY = tuning.Plan(conditions=("nominal", "open-space"), seeds=2, seconds=10.0, popsize=4,
                   generations=4)


def _tiny(generations: int) -> tuning.Plan:
    return tuning.Plan(**{**TINY.__dict__, "generations": generations})


def _candidates(doc) -> list:
    return [g["candidates"] for g in doc["log"]]


@pytest.fixture(scope="module")
def straight(tmp_path_factory):
    """A straight 4-generation run of the 2014 law, seed 0."""
    out = tmp_path_factory.mktemp("straight") / "run"
    return out, tuning.tune("vasarhelyi", out, _tiny(4), seed=0, progress=False)


# ------------------------------------------------------------------------ the box
def test_the_2014_box_holds_the_scouted_values_and_maps_by_its_scale():
    box = tuning.BOXES["vasarhelyi"]
    assert len(box) == 8
    scouted = {"C_frict": 154.0, "r1_frac": 0.87, "r2_frac": 1.47, "dt_pred": 0.5, "tau": 0.36,
               "wall_margin": 13.6}
    for name, value in scouted.items():
        low, high, _ = box[name]
        assert low < value < high, name
    # the middle of the cube: the geometric mean on a log scale, the mean on a linear one
    middle = tuning.to_params("vasarhelyi", [0.5] * 8)
    assert middle["C_frict"] == pytest.approx(math.sqrt(2.0 * 400.0))
    assert middle["D"] == pytest.approx(1.0)
    assert middle["wall_margin"] == pytest.approx(15.0)
    assert tuning.to_unit("vasarhelyi", middle) == pytest.approx([0.5] * 8)
    # the start is the law's defaults: C_frict 20 m^2/s is log(10)/log(200) of the way up
    assert tuning.start("vasarhelyi")[1] == pytest.approx(math.log(10.0) / math.log(200.0))
    assert len(tuning.BOXES["vasarhelyi2018"]) == 11


@pytest.mark.parametrize("law, name, box, why", [
    ("vasarhelyi", "C_fric", (1.0, 10.0, "log"), "no parameter"),
    ("vasarhelyi", "C_frict", (-1.0, 10.0, "linear"), "C_frict must be >= 0"),
    ("vasarhelyi", "tau", (0.0, 3.0, "log"), "low > 0 on a log scale"),
    ("vasarhelyi2018", "C_frict", (0.01, 2.0, "log"), "C_frict"),
    ("vasarhelyi", "D", (2.0, 1.0, "linear"), "low < high"),
])
def test_a_box_the_law_does_not_accept_is_refused(monkeypatch, law, name, box, why):
    monkeypatch.setitem(tuning.BOXES, law, {**tuning.BOXES[law], name: box})
    with pytest.raises(ValueError, match=why):
        space._check_boxes()


# ------------------------------------------------------------------------ the seeds
def test_tuning_flies_training_seeds_only(straight):
    _, doc = straight
    # nominal is condition 0 of suite v2, open-space condition 16
    assert doc["setup"]["seeds"] == {"nominal": [5000, 5001], "open-space": [6600, 6601]}
    evaluation = {s for c in V2.conditions for s in V2.seeds_of(c)}
    tuned = {s for roots in tuning.training_seeds(tuning.FULL).values() for s in roots}
    assert max(tuned) < EVAL_SEED_BASE and not tuned & evaluation
    with pytest.raises(ValueError, match="training seeds only"):
        tuning.evaluate(("vasarhelyi", {}, {"nominal": [EVAL_SEED_BASE]}, 6.0))


def test_a_recorded_fitness_is_the_mean_fitness_of_the_candidates_flights(straight):
    _, doc = straight
    best = doc["best"]
    flights = []
    for name, seeds in doc["setup"]["seeds"].items():
        c = V2.conditions[V2.index(name)]
        cfg = make_config(c.scenario, **V2.overrides_of(c, seconds=TINY.seconds))
        flights.append(fly(cfg, VasarhelyiPolicy(cfg, **best["params"]), seeds,
                           scores="task")["fitness"])
    assert len(set(np.ravel(flights))) == 4   # four different flights, all counted
    assert best["fitness"] == pytest.approx(np.mean(flights), rel=1e-12)


# ------------------------------------------------------------------------ determinism
def test_the_same_seed_gives_the_same_run_and_another_seed_another(straight, tmp_path):
    _, doc = straight
    again = tuning.tune("vasarhelyi", tmp_path / "again", _tiny(2), seed=0, progress=False)
    assert _candidates(again) == _candidates(doc)[:2]
    assert [g["fitnesses"] for g in again["log"]] == [g["fitnesses"] for g in doc["log"][:2]]
    other = tuning.tune("vasarhelyi", tmp_path / "other", _tiny(1), seed=1, progress=False)
    assert _candidates(other)[0] != _candidates(doc)[0]
    best = max((f, g) for g, x in enumerate(doc["log"]) for f in x["fitnesses"])
    assert doc["best"]["fitness"] == best[0] and doc["best"]["generation"] == best[1] + 1


def test_a_stopped_run_resumes_to_the_straight_runs_result(straight, tmp_path, monkeypatch):
    _, doc = straight
    out = tmp_path / "stopped"
    evaluate, calls = search.evaluate, []

    def stopped_in_generation_3(cell):
        if len(calls) == 2 * TINY.popsize:
            raise KeyboardInterrupt   # the run is killed while it flies generation 3
        calls.append(cell)
        return evaluate(cell)

    monkeypatch.setattr(search, "evaluate", stopped_in_generation_3)
    with pytest.raises(KeyboardInterrupt):
        tuning.tune("vasarhelyi", out, _tiny(4), seed=0, progress=False)
    monkeypatch.setattr(search, "evaluate", evaluate)
    assert sorted(p.name for p in out.iterdir()) == ["tune.json"]   # the checkpoint only
    checkpoint = json.loads((out / "tune.json").read_text())
    assert len(checkpoint["log"]) == 2 and checkpoint["complete"] is False
    resumed = tuning.tune("vasarhelyi", out, _tiny(4), seed=0, resume=True, progress=False)
    assert _candidates(resumed) == _candidates(doc)
    assert resumed["best"] == doc["best"] and resumed["complete"] is True
    assert json.loads((out / "params.json").read_text())["params"] == doc["best"]["params"]
    assert (out / "convergence.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


# ------------------------------------------------------------------------ bad input
def test_bad_runs_are_refused_with_the_option_named(straight, tmp_path):
    out, _ = straight
    with pytest.raises(ValueError, match="POLICY must be one of"):
        tuning.tune("random", tmp_path / "x", _tiny(1), progress=False)
    with pytest.raises(ValueError, match="--generations must be >= 1"):
        _tiny(0)
    with pytest.raises(ValueError, match="--address is only used with --backend ray"):
        tuning.tune("vasarhelyi", tmp_path / "x", _tiny(1), address="10.0.0.1:6379",
                    progress=False)
    with pytest.raises(ValueError, match="--seed must be an integer >= 0"):
        tuning.tune("vasarhelyi", tmp_path / "x", _tiny(1), seed=-1, progress=False)
    with pytest.raises(ValueError, match="--popsize must be >= 2"):
        tuning.plan_of(quick=True, popsize=1)
    with pytest.raises(ValueError, match="already holds tune.json"):
        tuning.tune("vasarhelyi", out, _tiny(4), progress=False)
    with pytest.raises(ValueError, match="is not a tune run"):
        tuning.tune("vasarhelyi", tmp_path, _tiny(1), resume=True, progress=False)
    with pytest.raises(ValueError, match="other settings.*popsize"):
        tuning.tune("vasarhelyi", out, tuning.Plan(**{**TINY.__dict__, "popsize": 5}),
                    resume=True, progress=False)
    with pytest.raises(ValueError, match="--generations must be at least the 4"):
        tuning.tune("vasarhelyi", out, _tiny(3), resume=True, progress=False)
    record = json.loads((out / "tune.json").read_text())
    record["log"][1]["candidates"][0][0] += 1e-9   # an edited record
    (tmp_path / "edited").mkdir()
    (tmp_path / "edited" / "tune.json").write_text(json.dumps(record))
    with pytest.raises(ValueError, match="generation 2 of .* does not replay"):
        tuning.tune("vasarhelyi", tmp_path / "edited", _tiny(5), resume=True, progress=False)


def test_the_command_line_names_the_bad_option(tmp_path, capsys):
    from flockenv.app.cli import main

    assert main(["tune", "vasarhelyi", "--out", str(tmp_path / "t"), "--generations", "0"]) == 2
    assert "--generations must be >= 1 (got 0)" in capsys.readouterr().err
    assert not (tmp_path / "t").exists()


# ------------------------------------------------------------------------ the folder as a policy
def test_the_run_folder_flies_wherever_a_policy_is_named(straight):
    out, doc = straight
    cfg = make_config("flocking")
    policy = load_policy(str(out), cfg)
    assert isinstance(policy, VasarhelyiPolicy)
    for name, value in doc["best"]["params"].items():
        assert getattr(policy.params, name) == value
    assert policy_label(str(out)) == "tuned:run"
    c = contender(str(out))
    assert c.label == "tuned:run"
    built, notes = build(c, cfg)
    assert isinstance(built, VasarhelyiPolicy) and built.params == policy.params and notes == []


def _params_file(folder, doc) -> str:
    folder.mkdir()
    (folder / "params.json").write_text(json.dumps(doc))
    return str(folder)


GOOD = {"format": "flockenv-tuned/1", "policy": "vasarhelyi", "params": {"C_frict": 30.0}}


@pytest.mark.parametrize("change, why", [
    ({"params": {"C_frict": -1.0}}, "C_frict must be >= 0"),
    ({"params": {"C_fric": 1.0}}, "'C_fric' is no parameter of vasarhelyi"),
    ({"params": {"tau": "1.0"}}, "parameter tau must be a finite number"),
    ({"params": {"tau": True}}, "parameter tau must be a finite number"),
    ({"policy": "vasarhelyi2018", "params": {"C_frict": 1.5}}, "C_frict"),
    ({"policy": "builtins.eval"}, "policy must be one of"),
    ({"format": "flockenv-tuned/0"}, "its format must be"),
    ({"params": [1.0]}, "params must be an object"),
])
def test_a_bad_params_file_is_refused_naming_the_file_and_parameter(tmp_path, change, why):
    folder = _params_file(tmp_path / "bad", {**GOOD, **change})
    with pytest.raises(ValueError, match=why) as e:
        load_policy(folder, make_config("flocking"))
    assert str(tmp_path / "bad" / "params.json") in str(e.value)


def test_a_params_file_is_read_within_the_records_size_cap(tmp_path, monkeypatch):
    import flockenv.training.runfolder as runfolder

    folder = _params_file(tmp_path / "big", GOOD)
    assert read_tuned(folder) == ("vasarhelyi", {"C_frict": 30.0})
    monkeypatch.setattr(runfolder, "MAX_RECORD_BYTES", 16)
    with pytest.raises(ValueError, match="is larger than"):
        read_tuned(folder)


# ------------------------------------------------------------------------ the registry
def test_a_name_added_to_the_registry_is_known_everywhere(tmp_path, monkeypatch):
    from flockenv.app import cli

    assert cli.POLICY_HELP == baselines.policy_help()
    _params_file(tmp_path / "shipped", GOOD)
    monkeypatch.setitem(baselines.TUNED, "my-tuned", tmp_path / "shipped")
    assert "my-tuned" in baselines.built_in_names()
    assert "my-tuned" in baselines.policy_help()
    cfg = make_config("flocking")
    assert load_policy("my-tuned", cfg).params.C_frict == 30.0
    assert policy_label("my-tuned") == "my-tuned"
    c = contender("my-tuned")
    assert (c.label, c.spec) == ("my-tuned", "my-tuned")
    assert build(c, cfg)[0].params.C_frict == 30.0


def test_a_shipped_tuned_name_is_listed_only_while_its_folder_is_there(tmp_path, monkeypatch):
    monkeypatch.setitem(baselines.TUNED, "vasarhelyi-tuned", tmp_path / "not-there")
    assert "vasarhelyi-tuned" not in baselines.built_in_names()
    with pytest.raises(ValueError, match="neither one of"):
        load_policy("vasarhelyi-tuned", make_config("flocking"))
    _params_file(tmp_path / "not-there", GOOD)
    assert "vasarhelyi-tuned" in baselines.built_in_names()


def test_without_cma_the_command_says_which_extra_to_install(tmp_path, monkeypatch):
    monkeypatch.setitem(__import__("sys").modules, "cma", None)
    with pytest.raises(ValueError, match=r'pip install "flockenv\[tune\]"'):
        tuning.tune("vasarhelyi", tmp_path / "t", _tiny(1), progress=False)
    assert not (tmp_path / "t").exists()


def test_on_ray_the_run_is_the_local_one_and_ray_starts_once(straight, tmp_path, monkeypatch):
    ray = pytest.importorskip("ray")
    from flockenv.evaluation import executor as backends

    started = []
    init = backends._init
    monkeypatch.setattr(backends, "_init", lambda r, a: (started.append(a), init(r, a))[1])
    doc = tuning.tune("vasarhelyi", tmp_path / "ray", _tiny(2), seed=0, backend="ray",
                      progress=False)
    assert started == [None] and not ray.is_initialized()   # once for the run, stopped after
    _, local = straight
    assert _candidates(doc) == _candidates(local)[:2]
    assert [g["fitnesses"] for g in doc["log"]] == [g["fitnesses"] for g in local["log"][:2]]
