"""The memory check counts what a run takes: the simulator, and the observations, spaces
and step dicts of the interface that steps it (benchmarks/memory.py prints the table)."""

from __future__ import annotations

import sys
from pathlib import Path

import pytest

import flockenv
from flockenv.engine import BatchedFlock

ROOT = Path(__file__).resolve().parents[1]


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="reads /proc/self (Linux)")
def test_the_estimate_is_within_a_fifth_of_the_peak_memory_of_a_run():
    # a PettingZoo env of 1,500 copters hearing all others: about 0.4 GiB at its peak, of
    # which the simulator's state is less than half
    sys.path.insert(0, str(ROOT / "benchmarks"))
    try:
        import memory as bench
    finally:
        sys.path.remove(str(ROOT / "benchmarks"))
    row = bench.measure_apart(1500, 1500, 1)
    ratio = row["estimate"] / row["measured"]
    assert 0.8 <= ratio <= 1.2, row


def test_observations_that_do_not_fit_are_refused_before_reset(monkeypatch):
    # 60,000 copters, 4,096 messages each: 20 GiB of radio state, and 11 GiB more of
    # observations (4,096 neighbour slots each, the last one held while the next is built)
    monkeypatch.setenv("FLOCKENV_MAX_MEMORY", "23.5")
    cfg = flockenv.make_config("flocking", n_agents=60000, comm_capacity=4096)
    with pytest.raises(ValueError, match=r"needs about 31\.\d GiB, more than the 23\.5 GiB"):
        BatchedFlock(cfg, 1)


def test_a_pettingzoo_env_counts_the_spaces_and_dicts_of_its_agents(monkeypatch):
    # the engine of this config fits in 0.35 GiB; the PettingZoo env's 1,500 observation
    # spaces of 9,003 floats each take it past
    monkeypatch.setenv("FLOCKENV_MAX_MEMORY", "0.35")
    BatchedFlock(flockenv.make_config("flocking", n_agents=1500, comm_capacity=1500), 1)
    with pytest.raises(ValueError, match=r"needs about 0\.4 GiB.*observation spaces.*n_neighbors"):
        flockenv.parallel_env("flocking", n_agents=1500, comm_capacity=1500)


def test_the_revisions_benchmark_refuses_a_tree_without_the_package(tmp_path):
    """benchmarks/revisions.py times each tree's own code: a folder that does not hold the
    package would fly the installed one, and its figures would compare a tree with itself."""
    import importlib.util

    spec = importlib.util.spec_from_file_location(
        "revisions", Path(__file__).resolve().parents[1] / "benchmarks" / "revisions.py")
    revisions = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(revisions)
    with pytest.raises(RuntimeError, match="not the tree"):
        revisions._run(tmp_path, ("flocking", 0, {"max_seconds": 2.0}, 5))
