"""Two source trees side by side: the time per step of the same cases, run in turn.

``python benchmarks/revisions.py OLD_TREE NEW_TREE [--rounds 5] [--json FILE]``

Each tree is a folder holding the ``flockenv`` package (a clone or ``git archive`` of a
revision; the repository's ``baselines/`` and ``training/`` folders are found through
symbolic links ``flockenv/baselines`` and ``flockenv/training`` when the tree has them).
Every case runs in a fresh process on one thread (``FLOCKENV_THREADS=1``, numba's and
BLAS's threads 1), the two trees one after the other within each round, so a load that
drifts on a shared machine meets both alike; the first round compiles each tree's loops
into its own cache and is not counted.  Printed per case: each tree's median time per
step over the rounds (``--clock cpu``: the process's CPU time, which a wait for a busy
core does not count) and the median of the per-round ratios new / old (below 1: the new
tree is faster).
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import time
from pathlib import Path

#: name -> (scenario, batch (0: the PettingZoo env), overrides, steps)
CASES = {
    "PettingZoo env, N = 10": ("flocking", 0, {}, 300),
    "VecEnv, B = 32": ("flocking", 32, {}, 300),
    "VecEnv, B = 1024": ("flocking", 1024, {}, 40),
    "VecEnv, B = 256, contract": ("flocking", 256, {"obs_contract": True,
                                                    "obs_frame": "agent"}, 60),
    "VecEnv, B = 32, fig6-ring": ("fig6-ring", 32, {"obs_contract": True}, 200),
    "one env, N = 1,000": ("flocking", 1, {"n_agents": 1000, "arena_size": 600.0,
                                           "comm_range": 80.0}, 30),
}

_CHILD = r"""
import json, sys, time
import numpy as np
import flockenv
scenario, batch, overrides, steps = json.loads(sys.argv[1])
clock = time.process_time if sys.argv[2] == "cpu" else time.perf_counter
warm = 6
if batch == 0:
    env = flockenv.parallel_env(scenario, **overrides)
    env.reset(seed=0)
    g = np.random.default_rng(0)
    times = []
    for k in range(warm + steps):
        if not env.agents:
            env.reset(seed=k)
        a = {n: g.uniform(-1, 1, 2) for n in env.agents}
        t0 = clock()
        env.step(a)
        times.append(clock() - t0)
else:
    cfg = flockenv.make_config(scenario, **overrides)
    venv = flockenv.make_vec_env(scenario, num_envs=batch, config=cfg)
    venv.seed(0)
    venv.reset()
    g = np.random.default_rng(0)
    times = []
    for k in range(warm + steps):
        a = g.uniform(-1, 1, (venv.num_envs, venv.action_space.shape[0])).astype(np.float32)
        t0 = clock()
        venv.step(a)
        times.append(clock() - t0)
times = sorted(times[warm:])
print(json.dumps({"step": times[len(times) // 2], "file": flockenv.__file__}))
"""


def _run(tree: Path, case: tuple, clock: str = "wall") -> dict:
    env = {**os.environ, "PYTHONPATH": str(tree), "FLOCKENV_THREADS": "1",
           "NUMBA_NUM_THREADS": "1", "OMP_NUM_THREADS": "1", "OPENBLAS_NUM_THREADS": "1",
           "MKL_NUM_THREADS": "1"}
    r = subprocess.run([sys.executable, "-c", _CHILD, json.dumps(case), clock], env=env, cwd=tree,
                       capture_output=True, text=True, timeout=1800)
    if r.returncode != 0:
        raise RuntimeError(f"{tree}: {r.stderr[-2000:]}")
    out = json.loads(r.stdout.strip().splitlines()[-1])
    if not out["file"].startswith(str(tree.resolve())):
        raise RuntimeError(f"{tree}: flockenv was imported from {out['file']}, not the tree")
    return out


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("old", type=Path)
    p.add_argument("new", type=Path)
    p.add_argument("--rounds", type=int, default=5, help="counted rounds (default 5)")
    p.add_argument("--only", nargs="*", help="cases whose name contains these")
    p.add_argument("--clock", choices=("wall", "cpu"), default="wall",
                   help="time each step by the wall clock, or by the process's CPU time "
                        "(steadier beside other tenants: a step's wait for a core is not counted)")
    p.add_argument("--json", type=Path, help="write every run and the table as JSON")
    args = p.parse_args(argv)
    cases = {k: v for k, v in CASES.items()
             if not args.only or any(s in k for s in args.only)}
    runs = {k: {"old": [], "new": []} for k in cases}
    t0 = first = time.perf_counter()
    for r in range(args.rounds + 1):
        for name, case in cases.items():
            for side in (("old", "new") if r % 2 == 0 else ("new", "old")):
                step = _run(getattr(args, side), case, args.clock)["step"]
                if r > 0:          # round 0 compiles each tree's loops: not counted
                    runs[name][side].append(step)
        now = time.perf_counter()
        if r == 0:        # (compiling: the rounds after it are the pace)
            first = now
            print(f"round 0 (compiling) done, {now - t0:.0f} s", file=sys.stderr)
        else:
            print(f"round {r} of {args.rounds} done, {now - t0:.0f} s; about "
                  f"{(now - first) / r * (args.rounds - r):.0f} s left", file=sys.stderr)
    table = {}
    print("| case | old (ms/step) | new (ms/step) | new / old, median of rounds |")
    print("|---|---|---|---|")
    for name, sides in runs.items():
        ratios = [n / o for o, n in zip(sides["old"], sides["new"])]
        row = {"old_ms": 1e3 * statistics.median(sides["old"]),
               "new_ms": 1e3 * statistics.median(sides["new"]),
               "ratio": statistics.median(ratios), "ratios": ratios, **sides}
        table[name] = row
        print(f"| {name} | {row['old_ms']:.3f} | {row['new_ms']:.3f} | {row['ratio']:.3f} |")
    if args.json:
        import platform

        doc = {"command": " ".join(["python", "benchmarks/revisions.py", *(argv or sys.argv[1:])]),
               "old": str(args.old), "new": str(args.new), "rounds": args.rounds,
               "clock": args.clock,
               "python": platform.python_version(), "machine": platform.platform(),
               "cases": table}
        tmp = args.json.with_suffix(args.json.suffix + ".tmp")
        tmp.write_text(json.dumps(doc, indent=1) + "\n")
        tmp.replace(args.json)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
