"""Sweeps, comparisons and reproductions on a local Ray instance give the local backend's
numbers."""

import pytest

ray = pytest.importorskip("ray")

from flockenv.app import reproduce as rp  # noqa: E402
from flockenv.evaluation.executor import run_cells  # noqa: E402
from flockenv.app.cli import main  # noqa: E402
from flockenv.evaluation.compare import _sweep_cell, compare, sweep  # noqa: E402
from flockenv.config import make_config  # noqa: E402


@pytest.fixture(scope="module", autouse=True)
def local_ray():
    ray.init(num_cpus=2, include_dashboard=False, log_to_driver=False, configure_logging=False)
    yield
    ray.shutdown()


def test_sweep_on_ray_equals_the_local_sweep():
    kw = dict(policies=["vasarhelyi", "random"], scenario="flocking",
              grid={"comm_delay": [0.0, 1.0]}, episodes=3, seed=4,
              overrides={"max_seconds": 6.0}, progress=False)
    local, remote = sweep(**kw), sweep(**kw, backend="ray")
    assert remote["backend"] == "ray" and len(remote["rows"]) == 4
    for a, b in zip(local["rows"], remote["rows"]):
        assert (a["comm_delay"], a["policy"]) == (b["comm_delay"], b["policy"])
        assert a["per_episode"] == b["per_episode"] and a["metrics"] == b["metrics"]


def test_compare_on_ray_equals_the_local_compare():
    cfg = make_config("flocking", max_seconds=4.0, n_agents=5)
    local = compare(["vasarhelyi", "zero"], cfg, episodes=3, seed=2)
    remote = compare(["vasarhelyi", "zero"], cfg, episodes=3, seed=2, backend="ray")
    for a, b in zip(local["results"], remote["results"], strict=True):
        assert a["policy"] == b["policy"] and a["per_episode"] == b["per_episode"]
        assert a["metrics"] == b["metrics"] and a["scores"] == b["scores"]


def test_reproduction_on_ray_equals_the_local_one(tmp_path):
    local = rp.reproduce(["fig7"], quick=True, seeds=2, out=tmp_path / "a", show_progress=False)
    remote = rp.reproduce(["fig7"], quick=True, seeds=2, out=tmp_path / "b", show_progress=False,
                          backend="ray")
    assert local["experiments"]["fig7"]["values"] == remote["experiments"]["fig7"]["values"]
    assert (tmp_path / "b" / "fig7.png").exists() and remote["backend"] == "ray"


def test_failed_cells_are_reported_never_missing():
    good = ("flocking", {"max_seconds": 2.0}, "zero", [0], 0)
    bad = ("flocking", {"max_seconds": 2.0}, "no-such-policy", [0], 0)
    with pytest.raises(RuntimeError, match=r"1 of 3 cells failed after 0 retries: cell 1 .*no-such-policy"):
        run_cells(_sweep_cell, [good, bad, good], backend="ray", retries=0, progress=False)


def test_cli_sweep_takes_the_ray_backend(tmp_path, capsys):
    out = tmp_path / "s.json"
    assert main(["sweep", "vasarhelyi", "--param", "comm_range=20,80", "--episodes", "2",
                 "--set", "max_seconds=4", "--backend", "ray", "--json", str(out)]) == 0
    assert "| 20 | vasarhelyi |" in capsys.readouterr().out
    assert main(["sweep", "vasarhelyi", "--param", "comm_range=20", "--address", "x:1"]) == 2


def test_unknown_backend_is_an_error():
    with pytest.raises(ValueError, match="backend must be one of"):
        run_cells(_sweep_cell, [], backend="dask")
