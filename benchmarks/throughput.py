"""Environment throughput, one table: ``python benchmarks/throughput.py [--quick]``.

Rows (random actions unless stated; medians of ``--repeats`` runs, each case in a
fresh process so its peak memory is its own; within a run, the median time per step).
The runs go in rounds, one run of every case a round, so each case's runs spread over
the whole invocation and the cases compared (ours beside a peer, N = 1,000 beside
10,000) are measured side by side; each ratio printed is the median of its per-round
ratios:

1. the PettingZoo env, one flock of 10, default scenario (noise, GPS and delay on);
2. the SB3 VecEnv, flocks of 10, B = 1, 32, 1024;
3. a scripted rollout, the Vásárhelyi law flying the env: N = 10 (default) and
   N = 100 (fig8 settings), as a real-time factor;
4. large flocks, one env, N = 1,000 and 10,000, radio range-limited (and the growth
   of the time per step between them), once every slot of the radio ring has been used;
5. the share of PPO training wall time spent stepping the environment, and training
   throughput: ``flockenv train`` in the default setup (an MLP on 16 flocks of 10) and
   with the recipes ``flocking-v7`` (the shipped policy's: attention over the 16 nearest
   heard neighbours, 31 flocks of 3 to 100 copters and the formation tasks), ``flocking-v4``
   and ``flocking-v3`` (attention over every heard neighbour, 26 flocks), each the rate of
   its own ``learn()``, two PPO iterations, one torch thread each, side by side in the rounds;
6. equal cores and a busy machine: the VecEnv at B = 1024 on one thread (beside the
   peers, which run on one thread), and the VecEnv and the 1,000-copter env beside a
   process that keeps one core busy, on every core and on one thread;
7. side by side: the VecEnv and VMAS at B = 1024, one thread each, in alternating blocks
   in one process (the median of the per-block ratios: on a shared machine whose load
   drifts, the one ratio that holds from run to run).

Our cases run on every core unless named "one thread" (``FLOCKENV_THREADS``, see
``flockenv.threads``).

Peers (VMAS, PettingZoo MPE2) run beside ours when they are importable; they are
never dependencies.  To measure them, install them into a separate environment::

    python -m venv /tmp/peers && . /tmp/peers/bin/activate
    pip install torch==2.13.0 && pip install -e . vmas mpe2 && python benchmarks/throughput.py
"""

from __future__ import annotations

import argparse
import json
import multiprocessing as mp
import resource
import statistics
import sys
import time

import numpy as np
from tqdm import tqdm


def _peak_mib() -> float:
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0


#: Warm-up steps of the batched cases (ours and the peers alike): by then every slot of
#: our radio ring (5 decisions' worth in the default scenario) has been written once.
STEADY = 6


def _timed(step, n: int, warmup: int = 2) -> float:
    """Wall time of ``n`` calls of ``step``, after ``warmup`` untimed ones (the first call
    loads the compiled loops from numba's disk cache): ``n`` times the median call, so a
    stray pause of this shared machine does not count as the environment's."""
    for _ in range(warmup):
        step()
    times = []
    for _ in range(n):
        t0 = time.perf_counter()
        step()
        times.append(time.perf_counter() - t0)
    return n * statistics.median(times)


def case_pettingzoo(n_steps: int) -> dict:
    import flockenv

    env = flockenv.parallel_env("flocking", max_seconds=1e6)
    env.reset(seed=0)
    rng = np.random.default_rng(0)
    acts = [{a: rng.uniform(-1, 1, 2) for a in env.possible_agents} for _ in range(64)]
    k = iter(range(10**9))
    wall = _timed(lambda: env.step(acts[next(k) % 64]), n_steps)
    return {"agent_steps": 10 * n_steps, "sim_agent_seconds": 10 * n_steps * 0.2, "wall": wall}


def _vecenv_step(flocks: int):
    """The SB3 VecEnv of ``flocks`` flocks of 10 under random actions: (one step, agents)."""
    import flockenv

    venv = flockenv.make_vec_env("flocking", num_envs=flocks, max_seconds=1e6)
    venv.seed(0)
    venv.reset()
    actions = np.random.default_rng(0).uniform(-1, 1, (8, venv.num_envs, 2))
    k = iter(range(10**9))
    return (lambda: venv.step(actions[next(k) % 8])), venv.num_envs


def _vmas_step(envs: int):
    """VMAS flocking, ``envs`` envs of 10 agents on one torch thread: (one step, agents)."""
    import torch
    import vmas

    torch.set_num_threads(1)
    env = vmas.make_env("flocking", num_envs=envs, device="cpu", continuous_actions=True,
                        n_agents=10)
    env.reset()
    acts = [torch.rand(envs, 2) * 2 - 1 for _ in range(10)]
    return (lambda: env.step(acts)), 10 * envs


def case_vecenv(n_steps: int, flocks: int) -> dict:
    step, agents = _vecenv_step(flocks)
    wall = _timed(step, n_steps, warmup=STEADY)
    return {"agent_steps": agents * n_steps, "sim_agent_seconds": agents * n_steps * 0.2,
            "wall": wall}


def case_scripted(n_steps: int, scenario: str) -> dict:
    import flockenv.baselines as baselines
    import flockenv
    from flockenv.engine import BatchedFlock

    cfg = flockenv.make_config(scenario, max_seconds=1e6)
    core = BatchedFlock(cfg)
    obs = core.reset([0])
    policy = baselines.VasarhelyiPolicy(cfg)
    n = cfg.n_agents

    def step():
        nonlocal obs
        obs = core.step(policy.act_batch(obs[0])[None]).obs

    wall = _timed(step, n_steps)
    return {"agent_steps": n * n_steps, "sim_agent_seconds": n * n_steps * 0.2, "wall": wall,
            "real_time_factor": n_steps * cfg.physics.dt_decision / wall}


def case_large(n_steps: int, n_agents: int) -> dict:
    import flockenv
    from flockenv.engine import BatchedFlock

    cfg = flockenv.make_config("flocking", n_agents=n_agents, max_seconds=1e6, comm_range=40.0,
                               n_neighbors=16, arena_size=10.0 * np.sqrt(n_agents) * 2,
                               init_spacing=10.0)
    core = BatchedFlock(cfg)
    core.reset([0])
    zero = np.zeros((1, n_agents, 2))
    # steady state: the first decisions also write the radio ring's memory for the first time
    wall = _timed(lambda: core.step(zero), n_steps, warmup=core.sim.ring_slots // 2 + 1)
    return {"agent_steps": n_agents * n_steps, "sim_agent_seconds": n_agents * n_steps * 0.2,
            "wall": wall, "ms_per_step": 1e3 * wall / n_steps}


def case_ppo_share(timesteps: int) -> dict:
    import torch
    from stable_baselines3 import PPO
    from stable_baselines3.common.vec_env import VecNormalize

    import flockenv
    from flockenv.training.train import TrainArgs

    torch.set_num_threads(1)
    a = TrainArgs()
    venv = flockenv.make_vec_env("flocking", num_envs=a.num_envs)
    venv.reset()  # load the compiled loops from the disk cache before the clock starts
    venv.step(np.zeros((venv.num_envs, 2), np.float32))
    spent = [0.0]
    inner = venv.step_wait

    def timed_step_wait():
        t0 = time.perf_counter()
        out = inner()
        spent[0] += time.perf_counter() - t0
        return out

    venv.step_wait = timed_step_wait
    env = VecNormalize(venv, gamma=a.gamma)
    model = PPO("MlpPolicy", env, n_steps=a.n_steps, batch_size=a.batch_size, n_epochs=a.n_epochs,
                learning_rate=a.learning_rate, gamma=a.gamma, gae_lambda=a.gae_lambda,
                policy_kwargs={"net_arch": list(a.net_arch), "log_std_init": a.log_std_init},
                seed=0, device="cpu")
    t0 = time.perf_counter()
    model.learn(timesteps)
    wall = time.perf_counter() - t0
    return {"agent_steps": timesteps, "sim_agent_seconds": timesteps * 0.2, "wall": wall,
            "env_share": spent[0] / wall}


def case_train(timesteps: int, recipe: str | None = None) -> dict:
    """``flockenv train``: the default setup (``TrainArgs()``: an MLP on 16 flocks of 10)
    or a recipe, for ``timesteps`` agent-steps (rounded up to whole rollouts) into a
    temporary folder, on the thread counts they train with (torch: the run's
    ``threads``, 1 for both).  The time is the run's own (``run.json``'s
    ``wall_seconds``: ``learn()``, without the imports and the set-up)."""
    import tempfile
    from pathlib import Path

    from flockenv.training.common import TrainArgs, recipe_args
    from flockenv.training.train import train

    with tempfile.TemporaryDirectory() as folder:
        out = str(Path(folder) / "run")
        args = (recipe_args(recipe, timesteps=timesteps, out=out, progress=False) if recipe
                else TrainArgs(timesteps=timesteps, out=out, progress=False))
        train(args)
        record = json.loads((Path(out) / "run.json").read_text())
    steps = record["timesteps"]
    return {"agent_steps": steps, "sim_agent_seconds": steps * 0.2,
            "wall": record["wall_seconds"]}


def case_vmas(n_steps: int, envs: int) -> dict:
    step, agents = _vmas_step(envs)
    wall = _timed(step, n_steps, warmup=STEADY)
    return {"agent_steps": agents * n_steps, "sim_agent_seconds": agents * n_steps * 0.1,
            "wall": wall}


def case_side_by_side(blocks: int, flocks: int) -> dict:
    """Ours (the VecEnv) and VMAS flocking at ``flocks`` flocks of 10 in one process, one
    thread each, in alternating blocks of about equal time (16 of our steps, one of
    VMAS's; ours first, the order kept): a busy neighbour's load falls on both alike, so
    the median of the per-block ratios holds on a shared machine, where runs in turn drift
    with the load between them."""
    step, agents = _vecenv_step(flocks)
    peer_step, peer_agents = _vmas_step(flocks)
    for _ in range(STEADY):
        step()
        peer_step()
    ours, peer = [], []
    for _ in range(blocks):
        t0 = time.perf_counter()
        for _ in range(16):
            step()
        ours.append(16 * agents / (time.perf_counter() - t0))
        t0 = time.perf_counter()
        peer_step()
        peer.append(peer_agents / (time.perf_counter() - t0))
    ratios = [a / b for a, b in zip(ours, peer)]
    agent_steps = 16 * blocks * agents
    return {"agent_steps": agent_steps, "sim_agent_seconds": agent_steps * 0.2,
            "wall": agent_steps / statistics.median(ours),
            "peer_rate": statistics.median(peer), "ratio": statistics.median(ratios),
            "ratio_quartiles": [float(np.quantile(ratios, 0.25)), float(np.quantile(ratios, 0.75))]}


def case_mpe2(n_steps: int) -> dict:
    from mpe2 import simple_spread_v3

    env = simple_spread_v3.parallel_env(N=10, max_cycles=10**9, continuous_actions=True)
    env.reset(seed=0)
    wall = _timed(lambda: env.step({a: env.action_space(a).sample() for a in env.agents}), n_steps)
    return {"agent_steps": 10 * n_steps, "sim_agent_seconds": 10 * n_steps * 0.1, "wall": wall}


CASES = {
    "pettingzoo N=10": (case_pettingzoo, dict(n_steps=2000)),
    "vecenv N=10 B=1": (case_vecenv, dict(n_steps=2000, flocks=1)),
    "vecenv N=10 B=32": (case_vecenv, dict(n_steps=300, flocks=32)),
    "vecenv N=10 B=1024": (case_vecenv, dict(n_steps=30, flocks=1024)),
    "scripted N=10": (case_scripted, dict(n_steps=1000, scenario="flocking")),
    "scripted N=100 (fig8)": (case_scripted, dict(n_steps=200, scenario="fig8")),
    "vecenv N=10 B=1024 one thread": (case_vecenv, dict(n_steps=30, flocks=1024, threads=1)),
    "vecenv N=10 B=1024 loaded": (case_vecenv, dict(n_steps=30, flocks=1024, load=True)),
    "vecenv N=10 B=1024 one thread loaded": (case_vecenv, dict(n_steps=30, flocks=1024, threads=1,
                                                               load=True)),
    "one env N=1,000": (case_large, dict(n_steps=40, n_agents=1000)),
    "one env N=1,000 loaded": (case_large, dict(n_steps=40, n_agents=1000, load=True)),
    "one env N=1,000 one thread loaded": (case_large, dict(n_steps=40, n_agents=1000, threads=1,
                                                           load=True)),
    "one env N=10,000": (case_large, dict(n_steps=10, n_agents=10_000)),
    "PPO training, default setup": (case_ppo_share, dict(timesteps=61_440)),
    "flockenv train, default setup": (case_train, dict(timesteps=204_800)),
    "flockenv train --recipe flocking-v7": (case_train, dict(timesteps=108_032,
                                                             recipe="flocking-v7")),
    "flockenv train --recipe flocking-v4": (case_train, dict(timesteps=95_488,
                                                             recipe="flocking-v4")),
    "flockenv train --recipe flocking-v3": (case_train, dict(timesteps=95_488,
                                                             recipe="flocking-v3")),
    "peer: VMAS flocking B=1": (case_vmas, dict(n_steps=300, envs=1)),
    "peer: VMAS flocking B=32": (case_vmas, dict(n_steps=100, envs=32)),
    "peer: VMAS flocking B=1024": (case_vmas, dict(n_steps=30, envs=1024)),
    "peer: MPE2 simple_spread N=10": (case_mpe2, dict(n_steps=2000)),
    "side by side: VecEnv and VMAS B=1024 one thread": (case_side_by_side,
                                                        dict(blocks=40, flocks=1024, threads=1)),
}

#: The ratios printed: (label, case, case it is divided by, field of the runs).
RATIOS = [
    ("N = 1,000 -> 10,000, time per step", "one env N=10,000", "one env N=1,000", "ms_per_step"),
    ("VecEnv B = 1 / VMAS B = 1, agent-steps/s", "vecenv N=10 B=1", "peer: VMAS flocking B=1",
     "rate"),
    ("VecEnv B = 32 / VMAS B = 32, agent-steps/s", "vecenv N=10 B=32", "peer: VMAS flocking B=32",
     "rate"),
    ("VecEnv B = 1024 / VMAS B = 1024, agent-steps/s", "vecenv N=10 B=1024",
     "peer: VMAS flocking B=1024", "rate"),
    ("VecEnv B = 1024 / VMAS B = 1024 at equal cores (one thread each), agent-steps/s",
     "vecenv N=10 B=1024 one thread", "peer: VMAS flocking B=1024", "rate"),
    ("VecEnv B = 1024, all cores beside a busy process / one thread idle (>= 0.5)",
     "vecenv N=10 B=1024 loaded", "vecenv N=10 B=1024 one thread", "rate"),
    ("VecEnv B = 1024 beside a busy process, all cores / one thread (>= 1)",
     "vecenv N=10 B=1024 loaded", "vecenv N=10 B=1024 one thread loaded", "rate"),
    ("one env N = 1,000 beside a busy process, one thread / all cores, time per step (>= 1)",
     "one env N=1,000 one thread loaded", "one env N=1,000 loaded", "ms_per_step"),
    ("flockenv train: recipe flocking-v7 (the shipped policy's) over the default setup, "
     "agent-steps per second (>= 0.10)",
     "flockenv train --recipe flocking-v7", "flockenv train, default setup", "rate"),
    ("flockenv train: recipe flocking-v4 over the default setup, agent-steps per second",
     "flockenv train --recipe flocking-v4", "flockenv train, default setup", "rate"),
    ("flockenv train: recipe flocking-v3 over the default setup, agent-steps per second",
     "flockenv train --recipe flocking-v3", "flockenv train, default setup", "rate"),
    ("PettingZoo env / MPE2, agent-steps/s", "pettingzoo N=10", "peer: MPE2 simple_spread N=10",
     "rate"),
]


def _worker(name: str, kwargs: dict, queue) -> None:
    try:
        fn, _ = CASES[name]
        out = fn(**kwargs)
        out["peak_mib"] = _peak_mib()
        out["rate"] = out["agent_steps"] / out["wall"]
        queue.put(out)
    except ImportError as e:
        queue.put({"skipped": f"not installed ({e.name})"})
    except Exception as e:  # report and carry on with the other rows
        queue.put({"skipped": f"{type(e).__name__}: {e}"})


def _spin() -> None:
    """A busy neighbour: one core's worth of pure computation, until terminated."""
    x = 0
    while True:
        x = (x * 1103515245 + 12345) % 2147483648


def run_case(name: str, kwargs: dict) -> dict:
    """One run of case ``name`` in a fresh process: with ``threads`` (default: every
    core, as a user's own process gets them) and, with ``load``, beside a busy process."""
    import os

    kwargs = dict(kwargs)
    threads, load = kwargs.pop("threads", os.cpu_count()), kwargs.pop("load", False)
    ctx = mp.get_context("spawn")
    queue = ctx.Queue()
    busy = ctx.Process(target=_spin, daemon=True) if load else None
    if busy is not None:
        busy.start()
        time.sleep(0.5)
    before = os.environ.get("FLOCKENV_THREADS")
    os.environ["FLOCKENV_THREADS"] = str(threads)  # a spawned child reads it at start
    try:
        proc = ctx.Process(target=_worker, args=(name, kwargs, queue))
        proc.start()
    finally:
        os.environ.pop("FLOCKENV_THREADS")
        if before is not None:
            os.environ["FLOCKENV_THREADS"] = before
    out = queue.get()
    proc.join()
    if busy is not None:
        busy.terminate()
        busy.join()
    return out


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--quick", action="store_true", help="one repeat, fewer steps")
    parser.add_argument("--only", nargs="*", help="run only the cases whose name contains these")
    parser.add_argument("--json", help="write the table as JSON")
    args = parser.parse_args()
    repeats = 1 if args.quick else args.repeats
    todo = {}
    for name, (_, kwargs) in CASES.items():
        if args.only and not any(s in name for s in args.only):
            continue
        if args.quick:
            counts = ("n_steps", "timesteps", "blocks")
            kwargs = {k: max(1, v // 4) if k in counts and isinstance(v, int) else v
                      for k, v in kwargs.items()}
        todo[name] = kwargs
    runs = {name: [] for name in todo}
    with tqdm(total=repeats * len(todo), desc="benchmark runs", file=sys.stderr) as bar:
        for _ in range(repeats):  # a round: one run of every case
            for name, kwargs in todo.items():
                if runs[name] and "skipped" in runs[name][0]:
                    continue
                bar.set_postfix_str(name)
                runs[name].append(run_case(name, kwargs))
                bar.update()
    rows = {}
    for name, rs in runs.items():
        if "skipped" in rs[0]:
            rows[name] = {"skipped": rs[0]["skipped"]}
        else:
            med = lambda key: statistics.median(r[key] for r in rs if key in r)  # noqa: E731
            rows[name] = {"agent_steps_per_s": statistics.median(r["agent_steps"] / r["wall"] for r in rs),
                          "sim_agent_s_per_s": statistics.median(r["sim_agent_seconds"] / r["wall"]
                                                                 for r in rs),
                          "peak_mib": med("peak_mib")}
            for extra in ("real_time_factor", "ms_per_step", "env_share", "peer_rate", "ratio"):
                if extra in rs[0]:
                    rows[name][extra] = med(extra)
        print(f"  {name}: {rows[name]}", file=sys.stderr)
    print("| case | agent-steps/s | sim agent-s / s | other | peak MiB |")
    print("|---|---|---|---|---|")
    for name, r in rows.items():
        if "skipped" in r:
            print(f"| {name} | – | – | skipped: {r['skipped']} | – |")
            continue
        other = []
        if "real_time_factor" in r:
            other.append(f"{r['real_time_factor']:.0f}x real time")
        if "ms_per_step" in r:
            other.append(f"{r['ms_per_step']:.0f} ms / step")
        if "env_share" in r:
            other.append(f"env {100 * r['env_share']:.0f} % of training time")
        if "ratio" in r:
            other.append(f"VMAS {r['peer_rate']:,.0f} agent-steps/s; {r['ratio']:.1f}x VMAS")
        print(f"| {name} | {r['agent_steps_per_s']:,.0f} | {r['sim_agent_s_per_s']:,.0f} | "
              f"{', '.join(other)} | {r['peak_mib']:.0f} |")
    ratios = {}
    for label, num, den, key in RATIOS:
        pairs = [(a[key], b[key]) for a, b in zip(runs.get(num, []), runs.get(den, []))
                 if key in a and key in b]
        if pairs:
            ratios[label] = statistics.median(a / b for a, b in pairs)
            print(f"\n{label}: {ratios[label]:.3g}x (median of {len(pairs)} per-round ratios)", end="")
    for name, rs in runs.items():
        if "ratio" in rows[name]:
            label = f"{name}, ours / VMAS (median of per-block ratios in one process)"
            ratios[label] = rows[name]["ratio"]
            quartiles = ", ".join(f"[{r['ratio_quartiles'][0]:.1f}, {r['ratio_quartiles'][1]:.1f}]"
                                  for r in rs)
            print(f"\n{label}: {ratios[label]:.1f}x (median of {len(rs)} run(s); each run's "
                  f"quartiles {quartiles})", end="")
    print(f"\n\n(medians of {repeats} run(s) per case, each in a fresh process)")
    if args.json:
        from flockenv.provenance import versions

        with open(args.json, "w") as f:
            json.dump({"rows": rows, "ratios": ratios, "repeats": repeats, "versions": versions()},
                      f, indent=2)
    return 0


if __name__ == "__main__":
    sys.exit(main())
