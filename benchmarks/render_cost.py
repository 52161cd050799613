"""What drawing a frame costs beside a step: ``python benchmarks/render_cost.py --json FILE``.

The PettingZoo env of the default scenario (10 copters) with ``render_mode="rgb_array"``
under random actions: every round times one ``env.step`` and one ``env.render()`` (a
480 x 480 frame) in turn, so both are measured side by side under the same load; the
figures are the medians over the rounds, in milliseconds, and their ratio, by the wall clock
and by the process's CPU time (which a busy neighbour's share of the cores does not
inflate: a frame lasts longer than a scheduler's slice far more often than a step does).
"""

from __future__ import annotations

import argparse
import shlex
import statistics
import sys
import time

import numpy as np


def measure(rounds: int, seed: int = 0) -> dict:
    """Median wall time of a step and of a frame over ``rounds`` alternating rounds."""
    import flockenv

    env = flockenv.parallel_env("flocking", render_mode="rgb_array", max_seconds=1e6)
    env.reset(seed=seed)
    rng = np.random.default_rng(seed)
    actions = [{a: rng.uniform(-1, 1, 2) for a in env.possible_agents} for _ in range(64)]
    for k in range(5):                      # the first calls load the compiled loops
        env.step(actions[k])
        env.render()
    clocks = {"wall": time.perf_counter, "cpu": time.process_time}
    took = {(clock, part): [] for clock in clocks for part in ("step", "render")}
    for k in range(rounds):
        marks = [{c: f() for c, f in clocks.items()}]
        env.step(actions[k % 64])
        marks.append({c: f() for c, f in clocks.items()})
        frame = env.render()
        marks.append({c: f() for c, f in clocks.items()})
        for clock in clocks:
            took[clock, "step"].append(marks[1][clock] - marks[0][clock])
            took[clock, "render"].append(marks[2][clock] - marks[1][clock])
    from flockenv import threads

    doc = {"n_agents": len(env.possible_agents), "threads": threads.describe(),
           "frame_shape": list(frame.shape), "rounds": rounds}
    for clock in clocks:
        step, render = (1e3 * statistics.median(took[clock, p]) for p in ("step", "render"))
        doc[clock] = {"step_ms": step, "render_ms": render, "render_over_step": render / step}
    return doc


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--rounds", type=int, default=2000, help="step-and-frame rounds (default 2000)")
    parser.add_argument("--json", help="write the figures, the command and the versions as JSON")
    args = parser.parse_args(argv)
    if args.rounds < 10:
        raise SystemExit(f"render_cost.py: error: --rounds must be at least 10 (got {args.rounds})")
    doc = measure(args.rounds)
    for clock in ("cpu", "wall"):
        d = doc[clock]
        print(f"{clock}: step {d['step_ms']:.2f} ms, frame {d['render_ms']:.2f} ms "
              f"({d['render_over_step']:.1f} x a step), {args.rounds} rounds")
    if args.json:
        from flockenv.provenance import versions, write_json

        command = shlex.join(["python", "benchmarks/render_cost.py"] + sys.argv[1:])
        write_json(args.json, {"command": command, **doc, "versions": versions()})


if __name__ == "__main__":
    main()
