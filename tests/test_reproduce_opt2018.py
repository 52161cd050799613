"""``flockenv reproduce opt2018``: the 2018 study's headline, its setting and its criteria."""

import json

import numpy as np
import pytest

from flockenv.app import reproduce as rp
from flockenv.metrics import FitnessTolerances, rational_decay

#: A built-in policy that stands in for the tuned law in these tests.
STAND_IN = "vasarhelyi2018"


@pytest.fixture(scope="module")
def quick(tmp_path_factory):
    """``reproduce opt2018 --quick`` flown by the stand-in policy."""
    out = tmp_path_factory.mktemp("opt2018")
    with pytest.MonkeyPatch.context() as mp:
        mp.setattr(rp, "OPT2018_POLICY", STAND_IN)
        doc = rp.reproduce(["opt2018"], quick=True, out=out, show_progress=False)
    return out, doc


def _row(v_flock=4.0, fitness=0.92, phi_cluster=0.92, collision_ratio=0.0):
    """One speed's result as :func:`flockenv.app.reproduce.analyse_opt2018` has it."""
    return {"v_flock": v_flock, "fitness": fitness, "phi_cluster": phi_cluster,
            "collision_ratio": collision_ratio,
            "paper_fitness": rp.OPT2018_PAPER_FITNESS[v_flock],
            "paper_correlation": rp.OPT2018_PAPER_CORRELATION.get(v_flock)}


def test_quick_run_writes_its_figure_and_records_the_policy_and_setting(quick):
    out, doc = quick
    saved = json.loads((out / "results.json").read_text())
    exp = saved["experiments"]["opt2018"]
    assert (out / exp["figure"]).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert [r["key"] for r in exp["runs"]] == ["opt2018/4", "opt2018/6", "opt2018/8"]
    for run, v in zip(exp["runs"], (4.0, 6.0, 8.0)):
        cfg = run["config"]
        assert run["policy"] == STAND_IN and run["seeds"] == [0]
        assert cfg["n_agents"] == 30 and cfg["max_seconds"] == 60.0
        assert cfg["task"]["v_flock"] == v and cfg["physics"]["v_max"] >= v
    assert "| opt2018 |" in (out / "results.md").read_text()


def test_result_puts_the_papers_numbers_beside_ours(quick):
    exp = quick[1]["experiments"]["opt2018"]
    rows = exp["values"]["speeds"]
    assert [r["v_flock"] for r in rows] == [4.0, 6.0, 8.0]
    assert [r["paper_fitness"] for r in rows] == [0.92, 0.87, 0.80]
    assert [r["paper_correlation"] for r in rows] == [0.92, None, None]
    for r in rows:
        assert 0.0 <= r["fitness"] <= 1.0 and -1.0 <= r["phi_cluster"] <= 1.0
        assert r["collision_ratio"] >= 0.0 and 0.0 <= r["outside"] <= 1.0
        assert r["fitness"] == pytest.approx(np.prod([r[f"fitness_{p}"] for p in (
            "speed", "collisions", "wall", "correlation", "disconnected", "cluster")]))
    assert "4 m/s: fitness 0.92, correlation 0.92" in exp["paper"]
    assert "6 m/s: fitness 0.87" in exp["paper"] and "8 m/s: fitness 0.80" in exp["paper"]
    assert exp["ours"].startswith(f"{STAND_IN}, 30 copters, 60 s: 4 m/s: fitness ")
    assert exp["in_band"] == all(all(r["in_band"].values()) for r in rows)


def test_setting_maps_robotsims_imperfections():
    cfg = rp.opt2018_config(8.0)
    assert (cfg.n_agents, cfg.max_seconds) == (100, 600.0)
    assert (cfg.arena.arena_shape, cfg.arena.arena_size) == ("square", 460.0)
    p, r = cfg.physics, cfg.radio
    assert (p.tau_ctrl, p.a_max, p.ctrl_latency, p.noise_sigma) == (1.0, 6.0, 0.0, 0.2)
    assert (r.comm_range, r.comm_delay, r.comm_jitter, r.packet_loss) == (100.0, 1.0, 0.0, 0.0)
    assert 1.0 / cfg.gps.gps_rate == pytest.approx(0.2) and p.dt_decision == 0.2
    assert cfg.task.v_flock == 8.0 and p.v_max == 8.0


def test_collision_ratio_is_recovered_from_the_fitness_part():
    a = FitnessTolerances().a_tol
    # F3(a, a) = a^2 / (2 a)^2 = 1/4, F3(0, a) = 1, F3(3 a, a) = 1/16
    assert rp.collision_ratio_of([1.0, 0.25, 1 / 16], a) == pytest.approx([0.0, a, 3 * a])
    ratios = np.array([1e-6, 2e-4, 0.01])
    assert rp.collision_ratio_of(rational_decay(ratios, a), a) == pytest.approx(ratios)


def test_criteria_are_the_written_constants():
    assert rp.OPT2018_COLLISION_RATIO == FitnessTolerances().a_tol == 3e-5
    assert (rp.OPT2018_FITNESS_BAND, rp.OPT2018_CORRELATION_BAND) == (0.1, 0.05)
    assert rp.opt2018_in_band(_row()) == {"no_collisions": True, "fitness": True,
                                          "correlation": True}
    # the fitness band: 0.92 - 0.09 is in, 0.92 - 0.11 is out
    assert rp.opt2018_in_band(_row(fitness=0.83))["fitness"]
    assert not rp.opt2018_in_band(_row(fitness=0.81))["fitness"]
    # the correlation band: 0.92 - 0.04 is in, 0.92 - 0.06 is out; none reported at 6 m/s
    assert rp.opt2018_in_band(_row(phi_cluster=0.88))["correlation"]
    assert not rp.opt2018_in_band(_row(phi_cluster=0.86))["correlation"]
    assert "correlation" not in rp.opt2018_in_band(_row(v_flock=6.0, fitness=0.87))
    # no collisions: strictly below a_tol
    assert rp.opt2018_in_band(_row(collision_ratio=2.9e-5))["no_collisions"]
    assert not rp.opt2018_in_band(_row(collision_ratio=3e-5))["no_collisions"]


def test_criteria_follow_the_constants_at_call_time(monkeypatch):
    monkeypatch.setattr(rp, "OPT2018_FITNESS_BAND", 0.05)
    assert not rp.opt2018_in_band(_row(fitness=0.86))["fitness"]
    monkeypatch.setattr(rp, "OPT2018_COLLISION_RATIO", 1e-3)
    assert rp.opt2018_in_band(_row(collision_ratio=5e-4))["no_collisions"]


def test_a_bad_experiment_name_is_refused(tmp_path):
    with pytest.raises(ValueError, match=r"unknown experiment\(s\) \['opt2019'\]"):
        rp.reproduce(["opt2019"], quick=True, out=tmp_path, show_progress=False)
    assert not (tmp_path / "results.json").exists()


def test_a_policy_that_does_not_exist_is_refused_before_anything_flies(tmp_path, monkeypatch):
    def never(run, progress=None):
        raise AssertionError(f"{run.key} was flown")

    monkeypatch.setattr(rp, "OPT2018_POLICY", "no-such-law")
    monkeypatch.setattr(rp, "execute", never)
    with pytest.raises(ValueError, match="no-such-law"):
        rp.reproduce(["opt2018"], quick=True, out=tmp_path, show_progress=False)
    assert not (tmp_path / "results.json").exists()


def test_a_ray_cell_flies_the_runs_own_policy_with_scores():
    cfg = rp.opt2018_config(4.0, quick=True).replace(n_agents=4, max_seconds=2.0)
    run = rp.Run("opt2018/4", cfg, [0, 1], policy=STAND_IN, scores=True)
    part = rp._execute_seed((run, 1))
    assert part.seeds == [1] and set(part.scores["fitness"].shape) == {1}
    whole = rp.execute(run)
    assert part.scores["fitness"][0] == pytest.approx(whole.scores["fitness"][1])
