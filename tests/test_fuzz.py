"""The fuzz's short form (benchmarks/fuzz.py): random configs with extreme but valid values
and random actions, every index of every compiled loop checked (NUMBA_BOUNDSCHECK=1); no
refusals (the draws are valid by construction), every observation and reward finite, and
the builds of the compiled loops that run across cores and in parts reached too."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def _fuzz_module():
    sys.path.insert(0, str(ROOT / "benchmarks"))
    try:
        import fuzz
    finally:
        sys.path.pop(0)
    return fuzz


def test_a_short_fuzz_with_bounds_checking_finds_nothing(tmp_path):
    # two threads (where the machine has two cores), so that the large trials run the
    # builds across cores; this seed draws a large batch (trial 1) and a large flock (3)
    env = {**os.environ, "NUMBA_BOUNDSCHECK": "1", "FLOCKENV_THREADS": "2"}
    r = subprocess.run([sys.executable, str(ROOT / "benchmarks" / "fuzz.py"), "--steps", "3000",
                        "--per-trial", "30", "--max-flocks", "3", "--large", "0.15", "--seed", "10",
                        "--json", str(tmp_path / "f.json")],
                       capture_output=True, text=True, env=env, cwd=ROOT, timeout=900)
    assert r.returncode == 0, r.stdout + r.stderr[-3000:]
    doc = json.loads((tmp_path / "f.json").read_text())
    assert doc["boundscheck"] == "1" and doc["steps"] >= 3000 and not doc["failures"]
    assert doc["outcomes"].get("flown", 0) >= 20 and "refused" not in doc["outcomes"], doc
    builds = doc["builds"]
    assert any(b.endswith(", in parts") for b in builds), builds  # a flock of SPLIT_MIN copters
    if len(os.sched_getaffinity(0)) > 1:
        assert builds.get("across cores", 0) >= 1, builds  # a batch of PARALLEL_BATCH flocks
        assert builds.get("across cores, in parts", 0) >= 1, builds


def test_the_fuzz_draws_valid_configs():
    import numpy as np

    import flockenv

    fuzz = _fuzz_module()
    for seed in range(400):
        scenario, overrides = fuzz.draw_overrides(np.random.default_rng(seed))
        flockenv.make_config(scenario, **overrides)  # raises if the draw is invalid


def test_the_fuzz_sees_a_failure(tmp_path, monkeypatch):
    fuzz = _fuzz_module()
    monkeypatch.setattr(fuzz, "_actions", lambda rng, shape: 1 / 0)
    assert fuzz.main(["--steps", "50", "--per-trial", "10", "--large", "0",
                      "--json", str(tmp_path / "x.json")]) == 1
    assert "ZeroDivisionError" in json.loads((tmp_path / "x.json").read_text())["failures"][0]["error"]
