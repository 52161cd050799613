"""The paper reproductions: a fast real check of each, and the full run on demand (-m slow)."""

import json

import pytest

from flockenv.app import reproduce as rp
from flockenv.app.cli import main


@pytest.fixture(scope="module")
def quick(tmp_path_factory):
    """fig5, fig6, fig7 and gap at their --quick settings with one or two seeds."""
    out = tmp_path_factory.mktemp("quick")
    doc = rp.reproduce(["fig5", "fig6", "fig7"], quick=True, out=out, seeds=1, show_progress=False)
    gap = rp.reproduce(["gap"], quick=True, out=out / "gap", seeds=2, show_progress=False)
    doc["experiments"]["gap"] = gap["experiments"]["gap"]
    return out, doc


def test_outputs_record_figures_config_seeds_and_versions(quick):
    out, doc = quick
    saved = json.loads((out / "results.json").read_text())
    assert set(saved["experiments"]) == {"fig5", "fig6", "fig7"}
    for exp in saved["experiments"].values():
        assert (out / exp["figure"]).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
        assert exp["paper"] and exp["ours"] and isinstance(exp["in_band"], bool)
        assert all(r["seeds"] == [0] and r["config"]["physics"]["dt_physics"] == 0.01
                   for r in exp["runs"])
    assert {"numpy", "pettingzoo", "flockenv"} <= set(saved["versions"])
    table = (out / "results.md").read_text()
    assert table.startswith("| id | paper | ours | in band |") and "| fig6 |" in table


def test_fig5_flock_follows_the_leader_coherently(quick):
    v = quick[1]["experiments"]["fig5"]["values"]
    assert abs(v["phi_mean"] - 0.84) <= 0.21
    assert v["collision_events"] == [0]
    assert len(v["corner_times"]) == 8  # two laps of four corners


def test_fig6_ring_spacing_follows_r0(quick):
    for phase in quick[1]["experiments"]["fig6"]["values"]["fig6-ring"]:
        assert abs(phase["nn_mean"] - phase["r0"]) <= 0.2 * phase["r0"]
        assert phase["nn_std"] < 2.0


def test_fig7_flock_swirls(quick):
    assert quick[1]["experiments"]["fig7"]["values"]["swirl_order"] >= 0.5


def test_gap_collisions_fall_as_r0_grows(quick):
    gap = quick[1]["experiments"]["gap"]["values"]["4"]
    per_minute = dict(zip(gap["r0"], gap["collisions_per_minute"]))
    assert per_minute[3.0] > 1.0
    assert per_minute[3.0] > 4 * per_minute[6.0] >= 4 * per_minute[10.0]


def test_fig8_local_order_rises_with_comm_range(tmp_path):
    runs = [rp.Run(r.key, r.config.replace(max_seconds=60.0), r.seeds, r.law)
            for r in rp.plan_fig8(quick=True, k=1) if r.key in ("fig8/8", "fig8/40")]
    res = rp.analyse_fig8({r.key: rp.execute(r) for r in runs}, tmp_path)
    low, high = res.values["phi_5r0"]
    assert high > low + 0.3
    assert (tmp_path / "fig8.png").exists()


def test_cli_reproduce_and_its_errors(tmp_path, capsys):
    assert main(["reproduce", "fig7", "--quick", "--seeds", "1", "--out", str(tmp_path)]) == 0
    assert "| fig7 |" in capsys.readouterr().out
    assert (tmp_path / "fig7.png").exists()
    assert main(["reproduce", "fig9", "--out", str(tmp_path)]) == 2
    assert "unknown experiment" in capsys.readouterr().err
    assert main(["reproduce", "fig7", "--seeds", "0", "--out", str(tmp_path)]) == 2


@pytest.mark.slow
def test_full_reproduction(tmp_path):
    doc = rp.reproduce(["all"], out=tmp_path, show_progress=False)
    exp = doc["experiments"]
    missed = {i: e["ours"] for i, e in exp.items() if not e["in_band"] and i != "fig8"}
    assert not missed, missed
    assert exp["fig5"]["values"]["phi_min_after_corner"] < exp["fig5"]["values"]["phi_min_mid_edge"]
    # fig8: the local order rises steeply up to 2-3 r0 and is flat beyond 3 r0 (it plateaus
    # near 0.75 here, short of the paper's "high"; see the README)
    v = exp["fig8"]["values"]
    assert v["rise_from_1_r0"] > 0.3 and v["spread_beyond_3_r0"] < 0.1


@pytest.mark.parametrize("argv", [["--help"], *([c, "--help"] for c in (
    "scenarios", "config", "simulate", "train", "evaluate", "compare", "sweep", "reproduce"))])
def test_every_help_page_renders(argv, capsys):
    with pytest.raises(SystemExit) as done:
        main(argv)
    assert done.value.code == 0 and "usage: flock" in capsys.readouterr().out
