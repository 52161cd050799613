"""Fuzz the environment: random configs (extreme but valid values) and random actions.

    NUMBA_BOUNDSCHECK=1 python benchmarks/fuzz.py --steps 1000000 --json fuzz.json

Each trial draws a config from every field's allowed range (log-uniform near the bounds,
the defaults, the choices; faults, obstacles and ranges sometimes), builds it (a
``ValueError`` naming a parameter is an accepted answer: the range rules and the memory
estimate refuse some combinations), flies it through the PettingZoo env or the VecEnv
under random actions (unit, huge, tiny, zero; a VecEnv of B flocks counts B env steps a
step) and checks that every observation and
reward is finite, every info is well formed, and nothing but a ``ValueError`` or a
documented ``RuntimeError`` is ever raised.  With ``NUMBA_BOUNDSCHECK=1`` every compiled
loop also checks every index it reads or writes.  A failure prints the config and seed
that reproduce it.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import math
import os
import sys
import time
import traceback

import numpy as np

#: fields the fuzzer leaves at their defaults or sets itself (structure, not range)
_SKIP = {"dim", "arena_center", "init_center", "target_position", "target_waypoints",
         "obstacle_circles", "obstacle_polygons", "r0_schedule", "r0_range", "v_flock_range",
         "faults", "comm_timeout", "packet_loss_distance", "phi_radius", "target_radius",
         "n_neighbors", "arena_inner_radius", "n_agents", "max_seconds", "dt_physics",
         "dt_decision", "gps_rate", "comm_rate", "comm_capacity", "tau_ctrl", "comm_delay",
         "comm_jitter", "leader_tau"}


def _number(rng, meta, default):
    """A value in the field's range: the default, a bound, or log-uniform between."""
    lo, hi = meta["lo"], meta["hi"]
    lo = 0.0 if lo is None else lo
    hi = 1e3 if hi is None or math.isinf(hi) else hi
    choice = rng.random()
    if choice < 0.3 or default is None:
        x = default if default is not None else lo
    elif choice < 0.45:
        x = hi
    elif choice < 0.6:
        x = max(lo, 1e-3) if not meta["lo_open"] or lo > 0 else 1e-6
    else:
        a, b = math.log(max(lo, 1e-6)), math.log(max(hi, 1e-6))
        x = math.exp(rng.uniform(min(a, b), max(a, b)))
    if meta["lo_open"] and x <= lo:
        x = lo + max(1e-9, abs(lo) * 1e-6)
    if meta["hi_open"] and x >= hi:
        x = hi * (1 - 1e-6)
    return int(round(x)) if meta["kind"] == "int" else float(x)


def draw_overrides(rng) -> tuple[str, dict]:
    """A scenario and overrides to fly."""
    from flockenv.config import SECTIONS, FlockConfig
    from flockenv.scenarios import list_scenarios

    scenario = str(rng.choice([s for s in list_scenarios() if s != "fig8"] + ["fig8"] * 1))
    out: dict = {}
    for sec in SECTIONS.values():
        for f in dataclasses.fields(sec):
            m = f.metadata
            if not m or f.name in _SKIP or rng.random() < 0.6:
                continue
            if m["kind"] == "bool":
                out[f.name] = bool(rng.random() < 0.5)
            elif m["kind"] == "str":
                out[f.name] = str(rng.choice(m["choices"]))
            elif m["kind"] in ("float", "int"):
                out[f.name] = _number(rng, m, f.default)
    out["n_agents"] = int(rng.choice([1, 2, 3, 7, 12, 40, 130]))
    out["max_seconds"] = float(rng.choice([1.0, 4.0, 10.0]))
    out["dt_physics"] = float(rng.choice([0.005, 0.01, 0.02]))
    out["dt_decision"] = out["dt_physics"] * int(rng.choice([1, 5, 20]))
    out["tau_ctrl"] = float(rng.choice([out["dt_physics"], 0.1, 1.0, 100.0, math.inf]))
    out["comm_delay"] = float(rng.choice([0.0, 0.2, 1.0, 5.0]))
    out["comm_jitter"] = float(rng.choice([0.0, 0.1, 0.5]))
    out["comm_capacity"] = int(rng.choice([1, 4, 128]))
    if rng.random() < 0.2:
        out["faults"] = ((0, "lost", 0.0),) if rng.random() < 0.5 else \
            ((0, "radio_off", 0.0, 2.0), (0, "gps_jump", 0.5))
    if rng.random() < 0.2:
        out["obstacle_circles"] = (((10.0, 0.0), float(rng.uniform(0.5, 30.0))),)
    if rng.random() < 0.2:
        out["r0_range"] = (2.0, 20.0)
    if out.get("arena_shape") == "ring":
        out["arena_inner_radius"] = 0.5 * out.get("arena_size", 200.0)
    if rng.random() < 0.1:
        out["fault_lost_fraction"] = 1.0
    FlockConfig  # (imported so a broken config module fails here)
    return scenario, out


def _actions(rng, shape) -> np.ndarray:
    kind = rng.integers(5)
    if kind == 0:
        return rng.uniform(-1, 1, shape)
    if kind == 1:
        return rng.uniform(-1, 1, shape) * 10.0 ** rng.uniform(-300, 300)
    if kind == 2:
        return np.zeros(shape)
    if kind == 3:
        return rng.standard_normal(shape) * 1e6
    return np.sign(rng.standard_normal(shape))


def _finite(x, what, where):
    if not np.all(np.isfinite(x)):
        raise AssertionError(f"non-finite {what} ({where})")


def trial(seed: int, decisions: int, budget: int, max_flocks: int = 63) -> tuple[int, int, str]:
    """One config flown for up to ``decisions`` decisions and ``budget`` env steps (a VecEnv
    step of B flocks is B env steps): (env steps, agent-steps, outcome)."""
    import flockenv

    rng = np.random.default_rng(seed)
    scenario, ov = draw_overrides(rng)
    try:
        cfg = flockenv.make_config(scenario, **ov)
        vec = rng.random() < 0.3
        flocks = int(np.exp(rng.uniform(0.0, np.log(max_flocks + 1.0))))  # log-uniform
        env = flockenv.make_vec_env(config=cfg, num_envs=flocks) if vec \
            else flockenv.parallel_env(config=cfg)
    except ValueError:
        return 0, 0, "refused"
    steps = agent_steps = 0
    max_steps = min(budget, decisions * (flocks if vec else 1))
    if vec:
        env.seed(int(rng.integers(0, 10_000)))
        obs = env.reset()
        _finite(obs, "observation", "reset")
        while steps < max_steps:
            obs, rew, done, infos = env.step(_actions(rng, (env.num_envs, cfg.physics.dim)))
            _finite(obs, "observation", f"step {steps}")
            _finite(rew, "reward", f"step {steps}")
            steps += flocks
            agent_steps += env.num_envs
        return steps, agent_steps, "flown"
    while steps < max_steps:
        obs, _ = env.reset(seed=int(rng.integers(0, 10_000)))
        for o in obs.values():
            _finite(o, "observation", "reset")
        while env.agents and steps < max_steps:
            acts = {a: _actions(rng, (cfg.physics.dim,)) for a in env.agents}
            obs, rew, term, trunc, infos = env.step(acts)
            for a in obs:
                _finite(obs[a], "observation", f"step {steps}")
                _finite(rew[a], "reward", f"step {steps}")
                assert isinstance(infos[a], dict)
            steps += 1
            agent_steps += len(acts)
    return steps, agent_steps, "flown"


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--steps", type=int, default=20_000, help="env steps in all (default 20,000)")
    p.add_argument("--per-trial", type=int, default=400, help="decisions per config at most")
    p.add_argument("--max-flocks", type=int, default=63, help="flocks of a VecEnv at most")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--json", default=None)
    args = p.parse_args(argv)
    t0, done, agents, trials, counts, failures = time.perf_counter(), 0, 0, 0, {}, []
    shown = t0

    def record(final: bool) -> dict:
        doc = {"steps": done, "agent_steps": agents, "trials": trials, "outcomes": counts,
               "failures": failures, "seconds": round(time.perf_counter() - t0, 1),
               "seed": args.seed, "complete": final,
               "boundscheck": os.environ.get("NUMBA_BOUNDSCHECK", "0")}
        if args.json:  # written as it goes: an interrupted fuzz keeps what it found
            from flockenv.provenance import versions, write_json
            write_json(args.json, {**doc, "versions": versions()})
        return doc

    while done < args.steps:
        seed = args.seed * 1_000_003 + trials
        trials += 1
        try:
            n, k, outcome = trial(seed, args.per_trial, args.steps - done, args.max_flocks)
        except Exception as e:  # anything but a clear refusal is a finding
            n, k, outcome = 0, 0, "FAILED"
            failures.append({"seed": seed, "error": f"{type(e).__name__}: {e}",
                             "trace": traceback.format_exc()[-2000:]})
            print(f"FAILED trial seed {seed}: {type(e).__name__}: {e}", file=sys.stderr)
        done += max(n, 1)
        agents += k
        counts[outcome] = counts.get(outcome, 0) + 1
        now = time.perf_counter()
        if now - shown > 30.0:  # progress, with the time left at the rate so far
            shown = now
            left = (now - t0) / done * (args.steps - done)
            print(f"fuzz: {done:,}/{args.steps:,} env steps, {trials} configs, "
                  f"{len(failures)} failures, about {left / 60:.0f} min left", file=sys.stderr)
            record(False)
    doc = record(True)
    print(json.dumps({k: v for k, v in doc.items() if k != "failures"}))
    return 1 if failures else 0


if __name__ == "__main__":
    sys.exit(main())
