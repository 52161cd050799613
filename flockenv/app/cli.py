"""The ``flock`` command line.

    flock compare [POLICY ...]            learned vs analytic vs random on identical seeds
    flock evaluate POLICY                 episode metrics of one policy
    flock sweep --param comm_delay=0,1,2  policies across a parameter grid
    flock train --timesteps 10000000      PPO with parameter sharing (--algo rllib-ppo: on RLlib)
    flock reproduce all --quick           the paper's figures with the analytic law
    flock simulate --gif flock.gif        fly a policy and write an animation / a CSV trace
    flock scenarios | flock config S      list scenarios, print a validated config
"""

from __future__ import annotations

import argparse
import ast
import json
import sys
from pathlib import Path

import numpy as np

import flockenv
from flockenv.scenarios import list_scenarios, make_config, scenario_description

def parse_overrides(items: list[str]) -> dict:
    """``["comm_delay=1.0", "arena_shape=ring"]`` -> ``{"comm_delay": 1.0, "arena_shape": "ring"}``."""
    out = {}
    for item in items or []:
        if "=" not in item:
            raise ValueError(f"--set expects key=value (got {item!r})")
        key, text = item.split("=", 1)
        try:
            value = ast.literal_eval(text)
        except (ValueError, SyntaxError):
            value = text  # a bare word such as ring
        out[key.strip()] = value
    return out


def parse_grid(items: list[str]) -> dict:
    """``["comm_delay=0,0.5,1"]`` -> ``{"comm_delay": [0, 0.5, 1]}``."""
    grid = {}
    for item in items:
        key, _, text = item.partition("=")
        if not text:
            raise ValueError(f"--param expects KEY=V1,V2,... (got {item!r})")
        grid[key.strip()] = [parse_overrides([f"v={v}"])["v"] for v in text.split(",")]
    return grid


def _write_json(path, doc, args) -> None:
    """Write ``doc`` with the command line that made it, so it can be made again."""
    if path:
        doc = {"command": "flock " + " ".join(args.argv), **doc}
        with open(path, "w") as f:
            json.dump(doc, f, indent=2, default=float)


def _policy_command(args) -> int:
    from flockenv import plots
    from flockenv.app.evaluate import compare, format_table, sweep

    overrides = parse_overrides(args.set)
    if args.command == "sweep":
        policies = args.policies or ["pretrained", "vasarhelyi", "random"]
        grid = parse_grid(args.param)
        doc = sweep(policies, args.scenario, grid, args.episodes, args.seed, overrides,
                    backend=args.backend, address=args.address)
        names = list(grid)
        print(_sweep_table(doc))
        _write_json(args.json, doc, args)
        if args.plot:
            x = grid[names[0]]
            panels = {"Φ": {}, "collision events": {}}
            for row_key in dict.fromkeys((r["policy"],) + tuple(r[n] for n in names[1:])
                                         for r in doc["rows"]):
                rows = [r for r in doc["rows"]
                        if (r["policy"],) + tuple(r[n] for n in names[1:]) == row_key]
                label = row_key[0] + "".join(f", {n}={v}" for n, v in zip(names[1:], row_key[1:]))
                for panel, key in (("Φ", "phi_mean"), ("collision events", "collision_events")):
                    panels[panel][label] = (np.array([r["metrics"][key]["mean"] for r in rows]),
                                            np.array([r["metrics"][key]["ci95"] for r in rows]))
            plots.sweep_lines(x, panels, xlabel=names[0], path_out=args.plot,
                              title=f"{args.scenario}: {args.episodes} episodes per point")
        return 0
    cfg = make_config(args.scenario, **overrides)
    policies = [args.policy] if args.command == "evaluate" else (
        args.policies or ["pretrained", "vasarhelyi", "random"])
    doc = compare(policies, cfg, args.episodes, args.seed)
    print(f"{args.scenario}: {args.episodes} episodes, seeds {args.seed}-{args.seed + args.episodes - 1}"
          f" (mean ± 95% CI)")
    print(format_table(doc["results"]))
    _write_json(args.json, doc, args)
    if getattr(args, "plot", None):
        labels = [r["policy"] for r in doc["results"]]
        metrics = {name: (np.array([r["metrics"][k]["mean"] for r in doc["results"]]),
                          np.array([r["metrics"][k]["ci95"] for r in doc["results"]]))
                   for k, name in (("phi_mean", "Φ"), ("collision_events", "collision events"),
                                   ("nn_std", "nn distance std (m)"), ("return_mean", "return"))}
        plots.compare_bars(labels, metrics, path_out=args.plot,
                           title=f"{args.scenario}: {args.episodes} episodes (95% CI)")
    return 0


def _sweep_table(doc: dict) -> str:
    names = list(doc["grid"])
    lines = ["| " + " | ".join(names) + " | policy | Φ | collisions | nn std (m) |",
             "|" + "---|" * (len(names) + 4)]
    for r in doc["rows"]:
        m = r["metrics"]
        lines.append("| " + " | ".join(str(r[n]) for n in names) + f" | {r['policy']} | "
                     f"{m['phi_mean']['mean']:.3f} ± {m['phi_mean']['ci95']:.3f} | "
                     f"{m['collision_events']['mean']:.1f} ± {m['collision_events']['ci95']:.1f} | "
                     f"{m['nn_std']['mean']:.1f} ± {m['nn_std']['ci95']:.1f} |")
    return "\n".join(lines)


def _simulate(args) -> int:
    """``flock simulate``: fly one episode of a policy; write an animation and / or a trace."""
    from tqdm import tqdm

    from flockenv.render import AnimationWriter, Renderer, TraceWriter
    from flockenv.training.policy import load_policy

    if not (args.gif or args.mp4 or args.trace):
        raise ValueError("simulate needs at least one output: --gif FILE, --mp4 FILE or --trace FILE")
    if args.every < 1:
        raise ValueError(f"--every must be >= 1 (got {args.every})")
    overrides = parse_overrides(args.set)
    if args.seconds is not None:
        overrides["max_seconds"] = args.seconds
    cfg = make_config(args.scenario, **overrides)
    env = flockenv.parallel_env(config=cfg)
    policy = load_policy(args.policy, cfg, seed=args.seed)
    fps = 1.0 / (cfg.physics.dt_decision * args.every) if args.fps is None else args.fps  # real time
    # Writers first, so that a missing encoder fails before the flight.
    movies = [AnimationWriter(path, fps) for path in (args.gif, args.mp4) if path]
    renderer = Renderer(env.core, size=args.size, links=not args.no_links) if movies else None
    trace = TraceWriter(args.trace, env.core) if args.trace else None

    def record(step: int) -> None:
        if trace is not None:
            trace.add()
        if movies and step % args.every == 0:
            frame = renderer.frame()
            for m in movies:
                m.append(frame)

    obs, _ = env.reset(seed=args.seed)
    record(0)
    with tqdm(total=cfg.n_steps, desc=f"simulate {args.policy}", unit="step") as bar:
        while env.agents:  # to the time limit, or until every copter is lost
            obs, _, _, _, infos = env.step(policy.act({a: obs[a] for a in env.agents}))
            bar.update()
            record(bar.n)
    for out in [*movies, *([trace] if trace else [])]:
        out.close()
    ep = next((info["episode"] for info in infos.values() if "episode" in info), None)
    if ep is not None:
        print(f"{args.scenario}, {args.policy}, seed {args.seed}, {ep['seconds']:g} s: "
              f"Φ {ep['phi_mean']:.3f}, collisions {ep['collision_events']}")
    for path in (args.gif, args.mp4):
        if path:
            frames = bar.n // args.every + 1
            print(f"{path}: {frames} frames at {fps:g} fps "
                  f"({fps * cfg.physics.dt_decision * args.every:g}x real time)")
    if trace is not None:
        print(f"{args.trace}: {trace.rows} rows")
    return 0


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="flock", description="Delayed, noisy quadcopter flocks.")
    sub = parser.add_subparsers(dest="command", required=True)

    sub.add_parser("scenarios", help="list the scenarios")

    p = sub.add_parser("config", help="print the validated config of a scenario as JSON")
    p.add_argument("scenario", nargs="?", default="flocking")
    p.add_argument("--set", action="append", metavar="KEY=VALUE", help="override a parameter")

    p = sub.add_parser("simulate", help="fly a policy; write a GIF / MP4 animation and a CSV trace")
    p.add_argument("--scenario", default="flocking", help="one of: " + ", ".join(list_scenarios()))
    p.add_argument("--policy", default="vasarhelyi",
                   help="vasarhelyi, random, zero, pretrained, or a run folder")
    p.add_argument("--seconds", type=float, default=None,
                   help="seconds of flight (default: the scenario's max_seconds)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--set", action="append", metavar="KEY=VALUE", help="override a parameter")
    p.add_argument("--gif", metavar="FILE", help="write an animated GIF")
    p.add_argument("--mp4", metavar="FILE", help="write an MP4 (needs imageio-ffmpeg)")
    p.add_argument("--trace", metavar="FILE",
                   help="write every step's true and GPS-measured states as CSV")
    p.add_argument("--every", type=int, default=1, metavar="K", help="draw every K-th step")
    p.add_argument("--fps", type=float, default=None,
                   help="frames per second of the animation (default: real time)")
    p.add_argument("--size", type=int, default=480, help="frame width and height in pixels")
    p.add_argument("--no-links", action="store_true", help="do not draw the communication links")

    p = sub.add_parser("train", help="train a shared policy with PPO (needs the train extra; "
                                     "--algo rllib-ppo needs the rllib extra)")
    p.add_argument("--scenario", default="flocking")
    p.add_argument("--algo", default="ppo", choices=["ppo", "rllib-ppo"],
                   help="ppo: stable-baselines3; rllib-ppo: RLlib, env runners on Ray (default ppo)")
    p.add_argument("--timesteps", type=int, default=2_000_000, help="agent-steps to train for")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--out", default=None, help="run folder (default runs/ALGO-flocking)")
    p.add_argument("--num-envs", type=int, default=16, help="flocks stepped together")
    p.add_argument("--set", action="append", metavar="KEY=VALUE", help="override a parameter")
    p.add_argument("--resume", action="store_true", help="continue the run in --out")
    p.add_argument("--num-env-runners", type=int, default=None, metavar="N",
                   help="rllib-ppo only: Ray actors that sample, each with its share of "
                        "--num-envs (0: sample in this process; default 1)")
    p.add_argument("--address", default=None,
                   help="rllib-ppo only: join the Ray cluster at this address, e.g. auto or "
                        "HOST:6379, so that env runners can run on its other machines "
                        "(default: start a local instance)")

    def backend_args(p):
        p.add_argument("--backend", default="local", choices=["local", "ray"],
                       help="run each (setting, seed) cell here or as a Ray task")
        p.add_argument("--address", default=None,
                       help="with --backend ray: join the Ray cluster at this address "
                            "(default: start a local instance)")

    def policy_run_args(p, many: bool):
        if many:
            p.add_argument("policies", nargs="*", metavar="POLICY",
                           help="vasarhelyi, random, zero, pretrained, or a run folder "
                                "(default: pretrained vasarhelyi random)")
        else:
            p.add_argument("policy", help="vasarhelyi, random, zero, pretrained, or a run folder")
        p.add_argument("--scenario", default="flocking")
        p.add_argument("--episodes", type=int, default=10)
        p.add_argument("--seed", type=int, default=0)
        p.add_argument("--set", action="append", metavar="KEY=VALUE", help="override a parameter")
        p.add_argument("--json", metavar="FILE", help="write the results, config and versions")

    p = sub.add_parser("evaluate", help="episode metrics of one policy")
    policy_run_args(p, many=False)
    p = sub.add_parser("compare", help="several policies on identical seeds, with 95%% CIs")
    policy_run_args(p, many=True)
    p.add_argument("--plot", metavar="FILE", help="bar chart of the comparison (PNG)")
    p = sub.add_parser("sweep", help="policies across a grid of one or two parameters")
    policy_run_args(p, many=True)
    p.add_argument("--param", action="append", required=True, metavar="KEY=V1,V2,...",
                   help="a parameter and its values (give one or two)")
    p.add_argument("--plot", metavar="FILE", help="Φ and collisions against the parameter (PNG)")
    backend_args(p)

    from flockenv.app.reproduce import EXPERIMENTS

    p = sub.add_parser("reproduce", help="reproduce the paper's figures with the analytic law")
    p.add_argument("experiments", nargs="*", metavar="EXPERIMENT",
                   help=f"any of {', '.join(EXPERIMENTS)}, or all (the default)")
    p.add_argument("--quick", action="store_true", help="fewer seeds, shorter runs (about a minute)")
    p.add_argument("--out", default="reproduction", help="folder for the figures and results")
    p.add_argument("--seeds", type=int, default=None, help="seeds per setting (default 5, quick 2)")
    backend_args(p)

    args = parser.parse_args(argv)
    args.argv = list(sys.argv[1:] if argv is None else argv)
    try:
        if args.command == "scenarios":
            for name in list_scenarios():
                print(f"{name:<12} {scenario_description(name).splitlines()[0]}")
        elif args.command == "config":
            cfg = make_config(args.scenario, **parse_overrides(args.set))
            print(json.dumps(cfg.to_dict(), indent=2))
        elif args.command == "simulate":
            return _simulate(args)
        elif args.command == "train":
            from flockenv.training.train import TrainArgs, train

            out = train(TrainArgs(scenario=args.scenario, algo=args.algo, timesteps=args.timesteps,
                                  seed=args.seed, out=args.out or f"runs/{args.algo}-flocking",
                                  num_envs=args.num_envs, overrides=parse_overrides(args.set),
                                  resume=args.resume, num_env_runners=args.num_env_runners,
                                  address=args.address))
            saved = "checkpoint" if args.algo == "rllib-ppo" else "model, normalisation"
            print(f"{saved}, run.json and curve.png in {out}/")
        elif args.command in ("evaluate", "compare", "sweep"):
            return _policy_command(args)
        elif args.command == "reproduce":
            from flockenv.app.reproduce import reproduce

            reproduce(args.experiments or ["all"], quick=args.quick, out=args.out,
                            seeds=args.seeds, backend=args.backend, address=args.address)
            print((Path(args.out) / "results.md").read_text(), end="")
            print(f"figures, results.json and results.md in {args.out}/")
    except ValueError as e:
        print(f"flock: error: {e}", file=sys.stderr)
        return 2
    return 0


if __name__ == "__main__":
    sys.exit(main())
