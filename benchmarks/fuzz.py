"""Fuzz the environment: random configs (extreme but valid values) and random actions.

    NUMBA_BOUNDSCHECK=1 python benchmarks/fuzz.py --steps 1000000 --json fuzz.json

Each trial draws a config from every field's allowed range (log-uniform near the bounds,
the defaults, the choices; faults, obstacles and ranges sometimes), valid by construction:
the values that depend on others are drawn to fit them (a latency of whole physics steps,
a ring's inner radius inside it, waypoints for a path, no ``r0_schedule`` beside an
``r0_range``).  It builds it (a ``ValueError`` naming a parameter is still an accepted
answer: the memory estimate refuses some combinations), flies it through the PettingZoo
env or the VecEnv under random actions (unit, huge, tiny, zero; a VecEnv of B flocks
counts B env steps a step) and checks that every observation and reward is finite, every
info is well formed, and nothing but a ``ValueError`` or a documented ``RuntimeError`` is
ever raised.  A share of the trials (``--large``) is large enough for the builds of the
compiled loops that run across cores (a batch of ``PARALLEL_BATCH`` flocks, or a flock of
``SPLIT_MIN`` copters, whose copters are shared out in parts: flockenv.sim.kernels.dispatch),
flown for a few decisions only; the output counts the flown trials by build.  With
``NUMBA_BOUNDSCHECK=1`` every compiled loop also checks every index it reads or writes.
A failure prints the config and seed that reproduce it.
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

#: flock sizes of the ordinary trials, and of the flocks of a large batch
_SIZES, _BATCH_SIZES = (1, 2, 3, 7, 12, 40, 130), (1, 2, 3)
#: the kinds of large trial: a batch of many flocks, one flock of many copters
LARGE_KINDS = ("batch", "flock")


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


def draw_overrides(rng, large: str = "") -> tuple[str, dict]:
    """A scenario and overrides to fly, valid by construction; ``large`` (one of
    :data:`LARGE_KINDS`, or ``""``) asks for the flock size of a large trial."""
    from flockenv.config import SECTIONS
    from flockenv.scenarios import list_scenarios
    from flockenv.sim.kernels.dispatch import SPLIT_MIN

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
    sizes = {"": _SIZES, "batch": _BATCH_SIZES}.get(large)
    out["n_agents"] = int(rng.choice(sizes)) if sizes else SPLIT_MIN + int(rng.integers(0, 40))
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
    if rng.random() < 0.1:
        out["fault_lost_fraction"] = 1.0
    _fit(rng, scenario, out)
    return scenario, out


def _fit(rng, scenario: str, out: dict) -> None:
    """Make the values that depend on others fit them (``out`` in place), judged on the
    config the overrides give: the base config's defaults, the scenario's, then ``out``."""
    from flockenv.config import FlockConfig, PhysicsConfig
    from flockenv.scenarios import scenario_defaults

    eff = {**FlockConfig().flat(), **scenario_defaults(scenario), **out}
    dt = eff["dt_physics"]
    latency = next(f.metadata for f in dataclasses.fields(PhysicsConfig)
                   if f.name == "ctrl_latency")
    most = math.floor(latency["hi"] / dt + 1e-9)  # its upper bound, in physics steps
    out["ctrl_latency"] = min(round(eff["ctrl_latency"] / dt), most) * dt
    if eff["arena_shape"] == "ring":
        out["arena_inner_radius"] = float(rng.uniform(0.0, 0.9)) * eff["arena_size"]
    if eff["target_kind"] in ("path", "leader") and len(eff["target_waypoints"]) < 2:
        n = int(rng.integers(2, 6))
        out["target_waypoints"] = tuple(map(tuple, rng.uniform(-50.0, 50.0, (n, 2)).tolist()))
    if eff["r0_range"] is not None and eff["r0_schedule"]:
        out["r0_schedule"] = ()  # (the two exclude each other)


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


def _batch(rng, large: str, max_flocks: int) -> tuple[bool, int]:
    """(whether the trial flies a VecEnv, of how many flocks)."""
    from flockenv.sim.kernels.dispatch import PARALLEL_BATCH

    if large == "batch":
        return True, PARALLEL_BATCH + int(rng.integers(0, 8))
    vec = bool(rng.random() < 0.3)
    if large == "flock":
        return vec, 1
    return vec, int(np.exp(rng.uniform(0.0, np.log(max_flocks + 1.0))))  # log-uniform


def _large_decisions() -> int:
    """Decisions a large trial flies: the probes in which a batch that may run across cores
    times both builds (serial first), then one on the build it chose."""
    from flockenv.sim.kernels.dispatch import BuildChoice

    return 2 * BuildChoice.PROBES + 1


def _build(par: int, split: int, decisions: int) -> str:
    """The builds of the compiled loops a trial ran: serial, or across cores too where its
    dispatch (``par``) allows them (from its second decision on: a batch times both builds
    first, serial first), in parts where a flock's copters are shared out (``split``)."""
    name = "across cores" if par and decisions >= 2 else "serial"
    return name + (", in parts" if split > 1 else "")


def _fly_vec(env, rng, max_steps: int) -> tuple[int, int, int]:
    """Fly a VecEnv for ``max_steps`` env steps: (env steps, agent-steps, decisions)."""
    env.seed(int(rng.integers(0, 10_000)))
    _finite(env.reset(), "observation", "reset")
    steps = agent_steps = decisions = 0
    while steps < max_steps:
        obs, rew, done, infos = env.step(_actions(rng, (env.num_envs, env.dim)))
        _finite(obs, "observation", f"step {steps}")
        _finite(rew, "reward", f"step {steps}")
        steps += env.n_flocks
        agent_steps += env.num_envs
        decisions += 1
    return steps, agent_steps, decisions


def _fly_parallel(env, rng, max_steps: int) -> tuple[int, int, int]:
    """Fly the PettingZoo env for ``max_steps`` steps: (env steps, agent-steps, decisions)."""
    steps = agent_steps = 0
    dim = env.config.physics.dim
    while steps < max_steps:
        obs, _ = env.reset(seed=int(rng.integers(0, 10_000)))
        for o in obs.values():
            _finite(o, "observation", "reset")
        while env.agents and steps < max_steps:
            acts = {a: _actions(rng, (dim,)) for a in env.agents}
            obs, rew, term, trunc, infos = env.step(acts)
            for a in obs:
                _finite(obs[a], "observation", f"step {steps}")
                _finite(rew[a], "reward", f"step {steps}")
                assert isinstance(infos[a], dict)
            steps += 1
            agent_steps += len(acts)
    return steps, agent_steps, steps


def trial(seed: int, decisions: int, budget: int, max_flocks: int = 63,
          large_share: float = 0.0) -> tuple[int, int, str, str]:
    """One config flown for up to ``decisions`` decisions and ``budget`` env steps (a VecEnv
    step of B flocks is B env steps); with probability ``large_share`` a large batch or
    flock, for a few decisions: (env steps, agent-steps, outcome, builds run)."""
    import flockenv

    rng = np.random.default_rng(seed)
    large = str(rng.choice(LARGE_KINDS)) if rng.random() < large_share else ""
    scenario, ov = draw_overrides(rng, large)
    vec, flocks = _batch(rng, large, max_flocks)
    if large:
        decisions = min(decisions, _large_decisions())
    try:
        cfg = flockenv.make_config(scenario, **ov)
        env = flockenv.make_vec_env(config=cfg, num_envs=flocks) if vec \
            else flockenv.parallel_env(config=cfg)
    except ValueError:
        return 0, 0, "refused", ""
    max_steps = min(budget, decisions * (flocks if vec else 1))
    par, split = env.core.par, env.core.sim.split  # (par as dispatched: a batch then times both)
    steps, agent_steps, flown = (_fly_vec if vec else _fly_parallel)(env, rng, max_steps)
    return steps, agent_steps, "flown", _build(par, split, flown)


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--steps", type=int, default=20_000, help="env steps in all (default 20,000)")
    p.add_argument("--per-trial", type=int, default=400, help="decisions per config at most")
    p.add_argument("--max-flocks", type=int, default=63, help="flocks of a VecEnv at most")
    p.add_argument("--large", type=float, default=0.1,
                   help="share of the trials that fly a large batch or flock, for the builds "
                        "that run across cores (default 0.1)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--json", default=None)
    args = p.parse_args(argv)
    if not 0.0 <= args.large <= 1.0:
        p.error(f"--large must be in [0, 1] (got {args.large})")
    t0, done, agents, trials, counts, failures = time.perf_counter(), 0, 0, 0, {}, []
    builds: dict = {}  # flown trials by the builds they ran
    shown = t0

    def record(final: bool) -> dict:
        doc = {"steps": done, "agent_steps": agents, "trials": trials, "outcomes": counts,
               "builds": builds, "failures": failures,
               "seconds": round(time.perf_counter() - t0, 1),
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
            n, k, outcome, build = trial(seed, args.per_trial, args.steps - done,
                                         args.max_flocks, args.large)
        except Exception as e:  # anything but a clear refusal is a finding
            n, k, outcome, build = 0, 0, "FAILED", ""
            failures.append({"seed": seed, "error": f"{type(e).__name__}: {e}",
                             "trace": traceback.format_exc()[-2000:]})
            print(f"FAILED trial seed {seed}: {type(e).__name__}: {e}", file=sys.stderr)
        done += max(n, 1)
        agents += k
        counts[outcome] = counts.get(outcome, 0) + 1
        if build:
            builds[build] = builds.get(build, 0) + 1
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
