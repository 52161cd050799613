"""The ``flockenv`` command line.

    flockenv compare [POLICY ...]            learned vs analytic vs random on identical seeds
    flockenv evaluate POLICY                 episode metrics and whole-task scores of one policy
    flockenv sweep --param comm_delay=0,1,2  policies across a parameter grid
    flockenv train --timesteps 10000000      PPO with parameter sharing (--algo rllib-ppo: on RLlib)
    flockenv convert RUN --trust-pickles     a run folder of pickles into the safe format
    flockenv reproduce all --quick           the paper's figures with the analytic law
    flockenv benchmark pretrained --quick    policies against the analytic laws on the benchmark suite
    flockenv tune vasarhelyi --quick         a law's parameters by CMA-ES on training seeds
    flockenv simulate --gif flock.gif        fly a policy and write an animation / a CSV trace
    flockenv scenarios | flockenv config S  list scenarios, print a validated config

Every output path is checked before the work starts (:mod:`flockenv.app.outputs`);
bad input of any kind ends in one line ``flockenv: error: ...`` and exit status 2.
Modules are imported when a command needs them, so that ``flockenv --help`` is quick.
Over 500 lines because every subcommand's parser and its one handler stand side by
side here; the work itself is in the modules they call.
"""

from __future__ import annotations

import argparse
import ast
import json
import os
import select
import signal
import sys
import threading
import warnings
from pathlib import Path

from flockenv.app.outputs import check_distinct, check_file, check_folder, staged
from flockenv.benchmark.suite import SEED_STRIDE
from flockenv.benchmark.suites import DEFAULT_SUITE, SUITES

#: ``flockenv reproduce``'s experiments (:data:`flockenv.app.reproduce.EXPERIMENTS` has their
#: code; a test checks the two agree, so that this help does not import the simulator).
EXPERIMENT_IDS = ("fig3", "fig5", "fig6", "fig7", "fig8", "gap", "opt2018")
from flockenv.baselines import policy_help  # noqa: E402 (the registry of built-in policy names)
POLICY_HELP = policy_help()
TRUST_HELP = ("allow loading pickled files (stable-baselines3's model.zip and vecnormalize.pkl, "
              "RLlib checkpoints), which can run any code: only for files you trust")
#: The options that size a run, and the values they take (both ends included): ``--size``,
#: a frame's pixels square, from the renderer's smallest, 32, to 2048 (a GIF keeps every
#: frame, one byte a pixel: a minute of flight at 2048 px holds 1.3 GB); ``--episodes``
#: per policy, flown as one batch of flocks; ``--seeds`` per setting of ``reproduce`` and
#: per condition of ``benchmark``, up to the benchmark's block of evaluation seeds per
#: condition, 1,000 (about 200 times as long as a full reproduction's 5 seeds, 60 times as
#: long as the suite's 16).
SIZE_LIMITS = {"size": (32, 2048), "episodes": (1, 10_000), "seeds": (1, SEED_STRIDE)}
SCENARIO_HELP = "a scenario (flockenv scenarios lists them)"


def _range(name: str) -> str:
    """``"1-10000"``: the values :data:`SIZE_LIMITS` allows ``--name``, for its help."""
    low, high = SIZE_LIMITS[name]
    return f"{low}-{high}"


class DefaultsHelp(argparse.HelpFormatter):
    """Help that gives every option's default: ``(default: VALUE)`` follows the help of
    an option whose default is a value (not None, False or empty), or joins the help's
    closing parenthesis, unless the help shows it already with ``%(default)s``."""

    def _get_help_string(self, action):
        text = action.help or ""
        if _shows_a_default(action) and "%(default)" not in text:
            text = (text[:-1] + "; default: %(default)s)" if text.endswith(")")
                    else text + " (default: %(default)s)")
        return text


def _shows_a_default(action) -> bool:
    d = action.default
    return d is not argparse.SUPPRESS and d is not None and d is not False and d != []


def check_sizes(args) -> None:
    """A ValueError naming the option when a value of :data:`SIZE_LIMITS` is out of its range."""
    for name, (low, high) in SIZE_LIMITS.items():
        value = getattr(args, name, None)
        if value is not None and not low <= value <= high:
            raise ValueError(f"--{name} must be from {low:,} to {high:,} (got {value:,})")


def parse_overrides(items: list[str]) -> dict:
    """``["comm_delay=1.0", "arena_shape=ring"]`` -> ``{"comm_delay": 1.0, "arena_shape": "ring"}``."""
    out = {}
    for item in items or []:
        if "=" not in item:
            raise ValueError(f"--set expects key=value (got {item!r})")
        key, text = item.split("=", 1)
        try:
            value = ast.literal_eval(text)
        except (ValueError, SyntaxError, TypeError, MemoryError, RecursionError):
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


def config_from_set(scenario: str, overrides: dict):
    """The scenario's config; a value of the wrong kind is a ValueError naming --set."""
    from flockenv.config import make_config as make

    try:
        return make(scenario, **overrides)
    except TypeError as e:
        culprit = next((f"{k}={v!r}" for k, v in overrides.items() if _type_error(make, scenario, k, v)),
                       "a value")
        raise ValueError(f"--set {culprit} has the wrong type ({e})") from None


def _type_error(make, scenario: str, key: str, value) -> bool:
    try:
        make(scenario, **{key: value})
    except TypeError:
        return True
    except ValueError:
        return False
    return False


def _write_json(path, doc, args) -> None:
    """Write ``doc`` with the command line that made it, so it can be made again."""
    from flockenv.provenance import write_json

    if path:
        write_json(path, {"command": "flockenv " + " ".join(args.argv), **doc}, default=float)


def _compile_notice(work: str = "flight") -> None:
    """The notice of :func:`flockenv.progress.compile_notice`, with the estimate for ``work``."""
    from flockenv.progress import compile_notice

    compile_notice(work)


def _for_policies(policies, overrides: dict) -> dict:
    """``overrides`` and what the learned ones among ``policies`` need to fly (the
    observation contract they were trained under), said in one line."""
    from flockenv.training.policy import flight_overrides

    needed = flight_overrides(policies, overrides)
    if needed:
        print("flying with " + ", ".join(f"{k}={v}" for k, v in needed.items())
              + ": a policy was trained under the observation contract (--set obs_contract=False "
                "refuses it)", file=sys.stderr)
    return {**overrides, **needed}


def _policy_command(args) -> int:
    from flockenv import plots
    from flockenv.evaluation.compare import (compare, errors, format_scores_table, format_table,
                                             sweep)

    plot = getattr(args, "plot", None)
    check_distinct(**{"--json": args.json, "--plot": plot})
    check_file(args.json, "--json", args.force)
    check_file(plot, "--plot", args.force)
    overrides = parse_overrides(args.set)
    policies = [args.policy] if args.command == "evaluate" else (
        args.policies or ["pretrained", "vasarhelyi", "random"])
    overrides = _for_policies(policies, overrides)
    if args.command == "sweep":
        grid = parse_grid(args.param)
        for point in _grid_points(grid):
            config_from_set(args.scenario, {**overrides, **point})
        _compile_notice()
        doc = sweep(policies, args.scenario, grid, args.episodes, args.seed, overrides,
                    backend=args.backend, address=args.address, trust=args.trust_pickles)
        names = list(grid)
        print(_sweep_table(doc))
        _write_json(args.json, doc, args)
        if plot:
            x = grid[names[0]]
            panels = {"Φ": {}, "collision events": {}}
            for row_key in dict.fromkeys((r["policy"],) + tuple(r[n] for n in names[1:])
                                         for r in doc["rows"]):
                rows = [r for r in doc["rows"]
                        if (r["policy"],) + tuple(r[n] for n in names[1:]) == row_key]
                label = row_key[0] + "".join(f", {n}={v}" for n, v in zip(names[1:], row_key[1:]))
                for panel, key in (("Φ", "phi_mean"), ("collision events", "collision_events")):
                    panels[panel][label] = errors([r["metrics"][key] for r in rows])
            plots.sweep_lines(x, panels, xlabel=names[0], path_out=plot,
                              title=f"{args.scenario}: {args.episodes} episodes per point")
        return 0
    cfg = config_from_set(args.scenario, overrides)
    _compile_notice()
    doc = compare(policies, cfg, args.episodes, args.seed, trust=args.trust_pickles,
                  backend=getattr(args, "backend", "local"), address=getattr(args, "address", None))
    print(f"{args.scenario}: {args.episodes} episodes, seeds {args.seed}-{args.seed + args.episodes - 1}"
          f" (mean [95% CI])")
    print(format_table(doc["results"]))
    if any("scores" in r for r in doc["results"]):
        print("\nwhole-task scores (flockenv.scoring):\n" + format_scores_table(doc["results"]))
    _write_json(args.json, doc, args)
    if plot:
        labels = [r["policy"] for r in doc["results"]]
        metrics = {name: errors([r["metrics"][k] for r in doc["results"]])
                   for k, name in (("phi_mean", "Φ"), ("collision_events", "collision events"),
                                   ("nn_std", "nn distance std (m)"), ("return_mean", "return"))}
        plots.compare_bars(labels, metrics, path_out=plot,
                           title=f"{args.scenario}: {args.episodes} episodes (95% CI)")
    return 0


def _grid_points(grid: dict) -> list[dict]:
    import itertools

    names = list(grid)
    return [dict(zip(names, p)) for p in itertools.product(*(grid[n] for n in names))]


def _sweep_table(doc: dict) -> str:
    from flockenv.evaluation.compare import interval

    names = list(doc["grid"])
    lines = ["| " + " | ".join(names) + " | policy | Φ | collisions | nn std (m) |",
             "|" + "---|" * (len(names) + 4)]
    for r in doc["rows"]:
        m = r["metrics"]
        lines.append("| " + " | ".join(str(r[n]) for n in names) + f" | {r['policy']} | "
                     f"{interval(m['phi_mean'])} | {interval(m['collision_events'])} | "
                     f"{interval(m['nn_std'])} |")
    return "\n".join(lines)


def _simulate(args) -> int:
    """``flockenv simulate``: fly one episode of a policy; write an animation and / or a trace."""
    import contextlib

    import flockenv
    from flockenv.progress import Bar
    from flockenv.render import AnimationWriter, Renderer, TraceWriter
    from flockenv.training.policy import load_policy

    if not (args.gif or args.mp4 or args.trace):
        raise ValueError("simulate needs at least one output: --gif FILE, --mp4 FILE or --trace FILE")
    if args.every < 1:
        raise ValueError(f"--every must be >= 1 (got {args.every})")
    check_distinct(**{"--gif": args.gif, "--mp4": args.mp4, "--trace": args.trace})
    for option in ("gif", "mp4", "trace"):
        check_file(getattr(args, option), f"--{option}", args.force)
    for option in ("gif", "mp4"):
        path = getattr(args, option)
        if path and Path(path).suffix.lower() != f".{option}":
            raise ValueError(f"--{option} {path} must end in .{option}")
    overrides = parse_overrides(args.set)
    if args.seconds is not None:
        overrides["max_seconds"] = args.seconds
    cfg = config_from_set(args.scenario, _for_policies([args.policy], overrides))
    policy = load_policy(args.policy, cfg, seed=args.seed, trust=args.trust_pickles)
    _compile_notice()
    env = flockenv.parallel_env(config=cfg)
    fps = 1.0 / (cfg.physics.dt_decision * args.every) if args.fps is None else args.fps  # real time
    with contextlib.ExitStack() as stack:
        # Writers first, so that a missing encoder fails before the flight; each writes
        # to a temporary name, renamed once the flight is complete.
        tmp = {o: stack.enter_context(staged(getattr(args, o), replace=args.force))
               for o in ("gif", "mp4", "trace") if getattr(args, o)}
        movies = [stack.enter_context(AnimationWriter(tmp[o], fps)) for o in ("gif", "mp4")
                  if o in tmp]
        renderer = Renderer(env.core, size=args.size, links=not args.no_links) if movies else None
        trace = stack.enter_context(TraceWriter(tmp["trace"], env.core)) if "trace" in tmp else None

        def record(step: int) -> None:
            if trace is not None:
                trace.add()
            if movies and step % args.every == 0:
                frame = renderer.frame()
                for m in movies:
                    m.append(frame)

        obs, _ = env.reset(seed=args.seed)
        record(0)
        with Bar(total=cfg.n_steps, desc=f"simulate {args.policy}", unit="step") as bar:
            while env.agents:  # to the time limit, or until every copter is lost
                obs, _, _, _, infos = env.step(policy.act({a: obs[a] for a in env.agents}))
                bar.update()
                record(bar.n)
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


def _train(args) -> int:
    from flockenv.training.runfolder import POLICY_FILE
    from flockenv.training.train import TrainArgs, train

    call = dict(timesteps=args.timesteps, seed=args.seed, num_envs=args.num_envs, arch=args.arch,
                resume=args.resume, force=args.force, trust=args.trust_pickles,
                num_env_runners=args.num_env_runners, address=args.address)
    if args.recipe is not None:
        from flockenv.training.common import recipe_args

        if args.scenario is not None or args.algo is not None:
            raise ValueError("--recipe gives the scenario and the algorithm: leave out "
                             "--scenario and --algo")
        train_args = recipe_args(args.recipe, overrides=parse_overrides(args.set),
                                 out=args.out, **call)
    else:
        defaults = TrainArgs()
        call = {k: getattr(defaults, k) if v is None else v for k, v in call.items()
                if k not in ("num_env_runners", "address") or v is not None}
        train_args = TrainArgs(scenario=args.scenario or defaults.scenario,
                               algo=args.algo or defaults.algo,
                               out=args.out or f"runs/{args.algo or defaults.algo}-flocking",
                               overrides=parse_overrides(args.set), **call)
    out = train_args.out
    config_from_set(train_args.scenario, train_args.overrides)
    check_folder(out, "--out")
    names = [POLICY_FILE, "run.json", "progress.csv", "curve.png", "checkpoint"]

    def stamps() -> dict:
        return {n: (Path(out) / n).stat().st_mtime_ns for n in names if (Path(out) / n).exists()}

    before = stamps()
    _compile_notice()
    folder = train(train_args)
    written = [n for n, t in stamps().items() if before.get(n) != t]
    steps = json.loads((Path(folder) / "run.json").read_text())["timesteps"]
    print(f"{folder}/: {steps:,} agent-steps trained; wrote {', '.join(written) or 'nothing'}"
          + ("" if "curve.png" in written else " (curve.png not drawn: no episode has finished yet)"))
    return 0


def _convert(args) -> int:
    from flockenv.training.convert import convert_run
    from flockenv.training.runfolder import POLICY_FILE

    if args.out:
        check_folder(args.out, "--out")
    folder = convert_run(args.run, args.out, trust=args.trust_pickles, force=args.force)
    print(f"{folder}/: wrote {POLICY_FILE} and run.json (the pickles in {args.run} were left as "
          f"they are; the folder no longer needs them)")
    return 0


def _reproduce(args) -> int:
    ids = EXPERIMENT_IDS if "all" in args.experiments or not args.experiments \
        else list(dict.fromkeys(args.experiments))
    unknown = [i for i in ids if i not in EXPERIMENT_IDS]
    if unknown:
        raise ValueError(f"unknown experiment(s) {unknown}; choose from {list(EXPERIMENT_IDS)} or all")
    out = check_folder(args.out, "--out")
    existing = [n for n in ("results.json", "results.md", *(f"{i}.png" for i in ids))
                if (out / n).exists()]
    if existing and not args.force:
        raise ValueError(f"--out {args.out} already holds {', '.join(existing)} "
                         f"(use --force to overwrite)")
    from flockenv.app.reproduce import reproduce

    _compile_notice("reproduce")
    reproduce(list(ids), quick=args.quick, out=out, seeds=args.seeds, backend=args.backend,
              address=args.address)
    print((out / "results.md").read_text(), end="")
    print(f"figures, results.json and results.md in {args.out}/")
    return 0


def _references(text: str | None):
    """The ``--references`` list (None: the suite's own)."""
    if text is None:
        return None
    refs = [r.strip() for r in text.split(",") if r.strip()]
    if not refs:
        raise ValueError(f"--references must name at least one policy (got {text!r})")
    return refs


def _reused(path: str | None):
    """The results document ``--reuse`` names (None: none)."""
    if path is None:
        return None
    from flockenv.training import limits
    from flockenv.training.runfolder import read_json

    doc = read_json(Path(path), "--reuse results document", limits.MAX_RESULTS_BYTES)
    if not isinstance(doc, dict) or "conditions" not in doc:
        raise ValueError(f"--reuse {path}: not a results.json of flockenv benchmark")
    return doc


def _benchmark(args) -> int:
    """``flockenv benchmark``: every policy and the law on the suite's conditions."""
    from flockenv.benchmark.report import check_out

    if args.seconds is not None and not args.seconds > 0:
        raise ValueError(f"--seconds must be > 0 (got {args.seconds})")
    from flockenv.benchmark.report import scorecard, write_outputs
    from flockenv.benchmark.run import run_benchmark, with_references
    from flockenv.provenance import staged_folder

    out = check_folder(args.out, "--out")
    # the folder is this run's from here on; its files appear there together at the end
    with staged_folder(out, "--out", force=args.force) as stage:
        check_out(out, args.force)
        _compile_notice("benchmark")
        doc = run_benchmark(args.policies,
                            suite=with_references(args.suite, _references(args.references)),
                            conditions=args.conditions,
                            quick=args.quick, seeds=args.seeds, seconds=args.seconds,
                            executor=(args.backend, args.address),
                            trust=args.trust_pickles, reuse=_reused(args.reuse))
        write_outputs(doc, stage, command="flockenv " + " ".join(args.argv))
    # v1: the overall row and the conditions; v2: those and every score of every condition
    end = "\n## The scores and their tolerances" if "strongest_reference" in doc else "\n## Scores"
    print(scorecard(doc).split(end)[0].rstrip())
    print(f"\nresults.json, scorecard.md, scorecard.png and profile.png in {args.out}/")
    return 0


def _tune(args) -> int:
    """``flockenv tune``: a scripted law's parameters by CMA-ES on training seeds."""
    from flockenv.tuning import plan_of, tune

    plan = plan_of(args.quick, args.generations, args.popsize)
    out = check_folder(args.out, "--out")
    _compile_notice("benchmark")
    doc = tune(args.policy, out, plan, seed=args.seed, resume=args.resume, force=args.force,
               backend=args.backend, address=args.address)
    best = doc["best"]
    print(f"best fitness {best['fitness']:.4f} (generation {best['generation']} of "
          f"{len(doc['log'])}): " + ", ".join(f"{k}={v:.4g}" for k, v in best["params"].items()))
    print(f"params.json, tune.json and convergence.png in {args.out}/ (fly it: flockenv "
          f"evaluate {args.out})")
    return 0


def _scenarios() -> int:
    from flockenv.scenarios import list_scenarios, scenario_description

    for name in list_scenarios():
        print(f"{name:<12} {scenario_description(name).splitlines()[0]}")
    return 0


def build_parser() -> argparse.ArgumentParser:
    from flockenv import __version__

    parser = argparse.ArgumentParser(prog="flockenv", description="Delayed, noisy quadcopter flocks.")
    parser.add_argument("--version", action="version", version=f"flockenv {__version__}")
    sub = parser.add_subparsers(dest="command", required=True)

    def force(p):
        p.add_argument("--force", action="store_true", help="overwrite existing output files")

    def trust(p):
        p.add_argument("--trust-pickles", action="store_true", help=TRUST_HELP)

    sub.add_parser("scenarios", help="list the scenarios")

    p = sub.add_parser("config", help="print the validated config of a scenario as JSON")
    p.add_argument("scenario", nargs="?", default="flocking", help=SCENARIO_HELP)
    p.add_argument("--set", action="append", metavar="KEY=VALUE", help="override a parameter")

    p = sub.add_parser("simulate", help="fly a policy; write a GIF / MP4 animation and a CSV trace",
                       description="Output files go into existing folders; an existing file is "
                                   "replaced only with --force.")
    p.add_argument("--scenario", default="flocking", help=SCENARIO_HELP)
    p.add_argument("--policy", default="vasarhelyi", help=POLICY_HELP)
    p.add_argument("--seconds", type=float, default=None,
                   help="seconds of flight (default: the scenario's max_seconds)")
    p.add_argument("--seed", type=int, default=0, help="the episode's seed (and a random policy's)")
    p.add_argument("--set", action="append", metavar="KEY=VALUE", help="override a parameter")
    p.add_argument("--gif", metavar="FILE", help="write an animated GIF")
    p.add_argument("--mp4", metavar="FILE", help="write an MP4 (needs imageio-ffmpeg)")
    p.add_argument("--trace", metavar="FILE",
                   help="write every step's true and GPS-measured states as CSV")
    p.add_argument("--every", type=int, default=1, metavar="K", help="draw every K-th step")
    p.add_argument("--fps", type=float, default=None,
                   help="frames per second of the animation (default: real time)")
    p.add_argument("--size", type=int, default=480,
                   help=f"frame width and height in pixels, {_range('size')}")
    p.add_argument("--no-links", action="store_true", help="do not draw the communication links")
    force(p)
    trust(p)

    p = sub.add_parser("train", help="train a shared policy with PPO (needs the train extra; "
                                     "--algo rllib-ppo needs the rllib extra)",
                       description="A run folder that already holds a run is refused unless "
                                   "--resume continues it or --force starts it afresh.")
    p.add_argument("--recipe", default=None, metavar="NAME|FILE",
                   help="train as a recipe says (a JSON file, or the name of one that comes "
                        "with flockenv, e.g. flocking-v1); the options given besides replace "
                        "its values, --set adds to its overrides")
    p.add_argument("--scenario", default=None, help="(default flocking)")
    p.add_argument("--algo", default=None, choices=["ppo", "rllib-ppo"],
                   help="ppo: stable-baselines3; rllib-ppo: RLlib, env runners on Ray (default ppo)")
    p.add_argument("--arch", default=None, choices=["mlp", "deepsets", "attention"],
                   help="ppo: the network; mlp on the flat observation, deepsets or attention "
                        "over the neighbour slots as a set, for any flock size (default mlp)")
    p.add_argument("--timesteps", type=int, default=None,
                   help="agent-steps to train for (default 2000000)")
    p.add_argument("--seed", type=int, default=None,
                   help="the first root seed of the run's flocks (default 0; below 10000)")
    p.add_argument("--out", default=None,
                   help="run folder, created if missing (default runs/ALGO-flocking, or "
                        "runs/RECIPE)")
    p.add_argument("--num-envs", type=int, default=None, help="flocks stepped together (default 16)")
    p.add_argument("--set", action="append", metavar="KEY=VALUE", help="override a parameter")
    p.add_argument("--resume", action="store_true",
                   help="continue the run in --out from its newest snapshot (policy.npz or "
                        "checkpoints/); its recorded settings apply")
    p.add_argument("--force", action="store_true",
                   help="--out holds a run: remove its files and start afresh")
    p.add_argument("--trust-pickles", action="store_true",
                   help="rllib-ppo --resume: restore the RLlib checkpoint, which is pickled "
                        "(can run any code): only for a folder you trust")
    p.add_argument("--num-env-runners", type=int, default=None, metavar="N",
                   help="rllib-ppo only: Ray actors that sample, each with its share of "
                        "--num-envs (0: sample in this process; default 1)")
    p.add_argument("--address", default=None,
                   help="rllib-ppo only: join the Ray cluster at this address, e.g. auto or "
                        "HOST:6379, so that env runners can run on its other machines "
                        "(default: start a local instance)")

    p = sub.add_parser("convert", help="turn a run folder of pickles (stable-baselines3's model.zip "
                                       "and vecnormalize.pkl, or an RLlib checkpoint/) into the "
                                       "safe policy.npz format")
    p.add_argument("run", help="the run folder (with run.json and model.zip or checkpoint/)")
    p.add_argument("--out", default=None, help="write there instead of into RUN (created if missing)")
    p.add_argument("--trust-pickles", action="store_true",
                   help="required: the pickles are loaded once, which can run any code in them")
    force(p)

    def backend_args(p, cell="each (setting, seed) cell"):
        p.add_argument("--backend", default="local", choices=["local", "ray"],
                       help=f"run {cell} here or as a Ray task")
        p.add_argument("--address", default=None,
                       help="with --backend ray: join the Ray cluster at this address "
                            "(default: start a local instance)")

    def policy_run_args(p, many: bool):
        if many:
            p.add_argument("policies", nargs="*", metavar="POLICY",
                           help=f"{POLICY_HELP} (default: pretrained vasarhelyi random)")
        else:
            p.add_argument("policy", help=POLICY_HELP)
        p.add_argument("--scenario", default="flocking", help=SCENARIO_HELP)
        p.add_argument("--episodes", type=int, default=10,
                       help=f"episodes per policy (sweep: per policy and grid point), "
                            f"{_range('episodes')}")
        p.add_argument("--seed", type=int, default=0,
                       help="the first episode's seed: episode e flies seed SEED + e")
        p.add_argument("--set", action="append", metavar="KEY=VALUE", help="override a parameter")
        p.add_argument("--json", metavar="FILE", help="write the results, config and versions")
        force(p)
        trust(p)

    p = sub.add_parser("evaluate", help="episode metrics of one policy")
    policy_run_args(p, many=False)
    p = sub.add_parser("compare", help="several policies on identical seeds, with 95%% CIs")
    policy_run_args(p, many=True)
    p.add_argument("--plot", metavar="FILE", help="bar chart of the comparison (PNG)")
    backend_args(p, "each policy")
    p = sub.add_parser("sweep", help="policies across a grid of one or two parameters")
    policy_run_args(p, many=True)
    p.add_argument("--param", action="append", required=True, metavar="KEY=V1,V2,...",
                   help="a parameter and its values (give one or two)")
    p.add_argument("--plot", metavar="FILE", help="Φ and collisions against the parameter (PNG)")
    backend_args(p)

    p = sub.add_parser("reproduce", help="reproduce the paper's figures with the analytic law",
                       description="Results appear in --out only when the run is complete; an "
                                   "interrupted run leaves the folder as it was.")
    p.add_argument("experiments", nargs="*", metavar="EXPERIMENT",
                   help=f"any of {', '.join(EXPERIMENT_IDS)}, or all (the default)")
    p.add_argument("--quick", action="store_true",
                   help="fewer seeds, shorter runs (all seven: about 10 s on 2 cores)")
    p.add_argument("--out", default="reproduction",
                   help="folder for the figures and results (created if missing)")
    p.add_argument("--seeds", type=int, default=None,
                   help=f"seeds per setting, {_range('seeds')} (default 5, quick 2)")
    force(p)
    backend_args(p)

    p = sub.add_parser("benchmark", help="policies against the analytic laws on a versioned "
                                         "suite of conditions, with the shortcut controls",
                       description="Every policy and the suite's analytic references fly every "
                                   "condition on identical evaluation seeds; a scorecard says "
                                   "per condition who wins against the strongest reference by "
                                   "the suite's written rule, in which scores, and flags "
                                   "shortcut policies and ones that ignore the commanded speed. "
                                   "Outputs appear in --out only when the run is complete.")
    p.add_argument("policies", nargs="+", metavar="POLICY",
                   help=POLICY_HELP)
    p.add_argument("--suite", default=DEFAULT_SUITE,
                   help=f"suite version, one of {', '.join(SUITES)}")
    p.add_argument("--reuse", default=None, metavar="RESULTS_JSON",
                   help="take the cells an earlier run flew the same way (same condition "
                        "config, seeds, policy, a model's files and package versions) from its results.json "
                        "instead of flying them again; the new results list them")
    p.add_argument("--references", default=None, metavar="POLICY[,POLICY...]",
                   help="the analytic references, comma-separated (default: the suite's; "
                        + "; ".join(f"{v}: {','.join(st.references)}" for v, st in SUITES.items())
                        + "); every outcome is against the strongest of them")
    p.add_argument("--conditions", default=None, metavar="PATTERN",
                   help="comma-separated shell patterns of condition names or groups, e.g. "
                        "'delay-*,open-space' (the controls are always flown)")
    p.add_argument("--quick", action="store_true",
                   help="the quick subset: "
                        + "; ".join(f"{v}: {sum(c.quick and not c.control for c in st.conditions)} "
                                    f"conditions" for v, st in SUITES.items())
                        + "; and the controls, 4 seeds, 60 s")
    p.add_argument("--seeds", type=int, default=None,
                   help=f"seeds per condition instead of the suite's, {_range('seeds')} (a "
                        "smoke run, so marked)")
    p.add_argument("--seconds", type=float, default=None,
                   help="episode length instead of the suite's (a smoke run, so marked)")
    p.add_argument("--out", default="benchmark",
                   help="folder for results.json, scorecard.md, scorecard.png, profile.png "
                        "(created if missing)")
    force(p)
    trust(p)
    p.add_argument("--backend", default="local", choices=["local", "ray"],
                   help="run each (condition, policy) cell here or as a Ray task")
    p.add_argument("--address", default=None,
                   help="with --backend ray: join the Ray cluster at this address "
                        "(default: start a local instance)")
    p = sub.add_parser("tune", help="tune a scripted law's parameters by CMA-ES on training seeds "
                                    "(needs the tune extra)",
                       description="CMA-ES over a declared box of the law's parameters; a "
                                   "candidate's fitness is the mean 2018 fitness over a mixture of "
                                   "suite v2 conditions flown on training seeds (below 10,000). A "
                                   "full run (6 conditions, 4 seeds, 90 s, 80 generations of 12) "
                                   "is about half a CPU-hour for the 2014 law (about 1.8 "
                                   "CPU-seconds an evaluation); --quick takes a few minutes. The "
                                   "folder --out loads as a policy wherever one is named.")
    p.add_argument("policy", metavar="POLICY", help="the law: vasarhelyi (2014) or vasarhelyi2018")
    p.add_argument("--out", required=True,
                   help="folder for tune.json (checkpointed every generation), params.json, "
                        "convergence.png")
    p.add_argument("--quick", action="store_true",
                   help="2 conditions, 2 seeds, 30 s flights, 3 generations of 6")
    p.add_argument("--resume", action="store_true",
                   help="continue the run in --out from its last complete generation")
    p.add_argument("--seed", type=int, default=0, help="CMA-ES's seed (the flights' seeds are fixed)")
    p.add_argument("--generations", type=int, default=None,
                   help="generations, at least 1 (default: 80; --quick: 3)")
    p.add_argument("--popsize", type=int, default=None,
                   help="candidates per generation, at least 2 (default: 12; --quick: 6)")
    p.add_argument("--backend", default="local", choices=["local", "ray"],
                   help="evaluate a generation's candidates here or as Ray tasks")
    p.add_argument("--address", default=None,
                   help="with --backend ray: join the Ray cluster at this address "
                        "(default: start a local instance)")
    p.add_argument("--force", action="store_true", help="replace a tune run in --out")
    for command in sub.choices.values():
        command.formatter_class = DefaultsHelp
    return parser


def _one_line_warnings(message, category, filename, lineno, file=None, line=None):
    print(f"flockenv: warning: {message}", file=file or sys.stderr)


#: The exit status of a command whose reader stopped reading: a Unix tool's, killed by SIGPIPE.
SIGPIPE_STATUS = 128 + 13
#: The exit status of a command ended by SIGTERM (``kill``, a job scheduler, ``timeout``).
SIGTERM_STATUS = 128 + 15


class Terminated(KeyboardInterrupt):
    """SIGTERM, raised where the command is, as Ctrl-C is: every clean-up runs (temporary
    files removed, locks released, a training saves ``policy.npz`` to resume from)."""


def _raise_terminated(signum, frame):
    raise Terminated()


def _on_sigterm() -> bool:
    """Turn SIGTERM into :class:`Terminated` while :func:`main` runs, unless a program that
    called it set a handler of its own (or this is not the main thread); whether it did."""
    if (threading.current_thread() is threading.main_thread()
            and signal.getsignal(signal.SIGTERM) is signal.SIG_DFL):
        signal.signal(signal.SIGTERM, _raise_terminated)
        return True
    return False


def main(argv: list[str] | None = None) -> int:
    """Run the command line ``argv``; returns the exit status.

    A reader that stops reading (``flockenv config | head -1``) ends the command as it ends
    a Unix tool, quietly and with status 141 (128 + SIGPIPE).  SIGPIPE is not restored
    to kill the process instead: that would also kill it, without a word or its clean-up,
    when a pipe to a worker process (a vectorised env's, Ray's) breaks.  SIGTERM ends it
    as Ctrl-C does, with every clean-up, and status 143 (128 + SIGTERM)."""
    handled = _on_sigterm()
    try:
        try:
            return _main(argv)
        finally:
            if handled:
                signal.signal(signal.SIGTERM, signal.SIG_DFL)
            sys.stdout.flush()  # what is still buffered: a reader gone shows here, not at exit
    except BrokenPipeError as e:
        gone = [s for s in (sys.stdout, sys.stderr) if _reader_gone(s)]
        for stream in gone:  # so that the interpreter's last flush writes nowhere
            devnull = os.open(os.devnull, os.O_WRONLY)
            os.dup2(devnull, stream.fileno())
            os.close(devnull)
        if gone:
            return SIGPIPE_STATUS
        print(f"flockenv: error: {e}", file=sys.stderr)
        return 1


def _reader_gone(stream) -> bool:
    """Whether ``stream`` is a pipe (or socket) whose reader has closed it."""
    try:
        poll = select.poll()
        poll.register(stream.fileno(), select.POLLOUT)
        return any(events & (select.POLLERR | select.POLLHUP) for _, events in poll.poll(0))
    except (AttributeError, OSError, ValueError):  # no poll (Windows), no file descriptor
        return False


def _main(argv: list[str] | None) -> int:
    args = build_parser().parse_args(argv)
    args.argv = list(sys.argv[1:] if argv is None else argv)
    from flockenv.training.runfolder import PickleWarning

    shown = warnings.showwarning
    try:
        warnings.showwarning = lambda m, c, *a, **k: (
            _one_line_warnings(m, c, *a, **k) if issubclass(c, PickleWarning) else shown(m, c, *a, **k))
        check_sizes(args)
        return _dispatch(args)
    except ValueError as e:
        print(f"flockenv: error: {' '.join(str(e).split())}", file=sys.stderr)
        return 2
    except BrokenPipeError:
        raise  # main's: quiet when it is a reader that has gone
    except OSError as e:
        print(f"flockenv: error: {e}", file=sys.stderr)
        return 1
    except Terminated:
        print("flockenv: terminated", file=sys.stderr)
        return SIGTERM_STATUS
    except KeyboardInterrupt:
        print("flockenv: interrupted", file=sys.stderr)
        return 130
    finally:
        warnings.showwarning = shown


def _dispatch(args) -> int:
    if args.command == "scenarios":
        return _scenarios()
    if args.command == "config":
        cfg = config_from_set(args.scenario, parse_overrides(args.set))
        print(json.dumps(cfg.to_dict(), indent=2))
        return 0
    if args.command == "simulate":
        return _simulate(args)
    if args.command == "train":
        return _train(args)
    if args.command == "convert":
        return _convert(args)
    if args.command in ("evaluate", "compare", "sweep"):
        return _policy_command(args)
    if args.command == "benchmark":
        return _benchmark(args)
    if args.command == "tune":
        return _tune(args)
    return _reproduce(args)


if __name__ == "__main__":
    sys.exit(main())
