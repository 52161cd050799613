"""The fuzz's short form (benchmarks/fuzz.py): random configs with extreme but valid values
and random actions, every index of every compiled loop checked (NUMBA_BOUNDSCHECK=1); only
clear refusals, and every observation and reward finite."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def test_a_short_fuzz_with_bounds_checking_finds_nothing(tmp_path):
    env = {**os.environ, "NUMBA_BOUNDSCHECK": "1"}
    r = subprocess.run([sys.executable, str(ROOT / "benchmarks" / "fuzz.py"), "--steps", "2500",
                        "--per-trial", "120", "--max-flocks", "3", "--seed", "7", "--json", str(tmp_path / "f.json")],
                       capture_output=True, text=True, env=env, cwd=ROOT, timeout=900)
    assert r.returncode == 0, r.stdout + r.stderr[-3000:]
    doc = json.loads((tmp_path / "f.json").read_text())
    assert doc["boundscheck"] == "1" and doc["steps"] >= 2500 and not doc["failures"]
    assert doc["outcomes"].get("flown", 0) >= 10  # most configs fly; some are refused


def test_the_fuzz_sees_a_failure(tmp_path, monkeypatch):
    sys.path.insert(0, str(ROOT / "benchmarks"))
    try:
        import fuzz
    finally:
        sys.path.pop(0)
    monkeypatch.setattr(fuzz, "_actions", lambda rng, shape: 1 / 0)
    assert fuzz.main(["--steps", "50", "--per-trial", "10", "--json", str(tmp_path / "x.json")]) == 1
    assert "ZeroDivisionError" in json.loads((tmp_path / "x.json").read_text())["failures"][0]["error"]
