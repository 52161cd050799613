"""The ``flock`` command line.

    flock scenarios                       list the scenarios
    flock config flocking --set comm_delay=1.0     print a validated config
    flock rollout --scenario flocking --policy vasarhelyi --episodes 3 --seed 0
    flock reproduce all --quick --out reproduction
"""

from __future__ import annotations

import argparse
import ast
import json
import sys
from pathlib import Path

import numpy as np

import flockenv
from flockenv.provenance import versions
from flockenv.rollout import rollout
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


def run_rollout(scenario: str, policy: str, episodes: int, seed: int, overrides: dict) -> dict:
    """Fly ``episodes`` episodes (seeds ``seed, seed + 1, ...``) of a scripted policy."""
    from baselines import make_policy

    if episodes < 1:
        raise ValueError(f"episodes must be >= 1 (got {episodes})")
    cfg = make_config(scenario, **overrides)
    kwargs = {"seed": seed} if policy == "random" else {}
    res = rollout(cfg, make_policy(policy, cfg, **kwargs), range(seed, seed + episodes))
    keys = res.summaries[0].keys()
    return {
        "scenario": scenario, "policy": policy, "seed": seed, "episodes": episodes,
        "config": cfg.to_dict(), "versions": versions(),
        "wall_seconds": res.wall_seconds,
        "real_time_factor": cfg.max_seconds * episodes / res.wall_seconds,
        "episodes_summary": res.summaries,
        "mean": res.summary_mean(),
        "std": {k: float(np.std([s[k] for s in res.summaries])) for k in keys},
    }


def _print_rollout(res: dict) -> None:
    print(f"scenario {res['scenario']}  policy {res['policy']}  episodes {res['episodes']}  "
          f"seed {res['seed']}  ({res['wall_seconds']:.2f} s wall, "
          f"{res['real_time_factor']:.0f}x real time)")
    width = max(map(len, res["mean"]))
    for k, m in res["mean"].items():
        print(f"  {k:<{width}}  {m:12.4f}  ± {res['std'][k]:.4f}")


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="flock", description="Delayed, noisy quadcopter flocks.")
    sub = parser.add_subparsers(dest="command", required=True)

    sub.add_parser("scenarios", help="list the scenarios")

    p = sub.add_parser("config", help="print the validated config of a scenario as JSON")
    p.add_argument("scenario", nargs="?", default="flocking")
    p.add_argument("--set", action="append", metavar="KEY=VALUE", help="override a parameter")

    p = sub.add_parser("rollout", help="fly a scripted policy and print the episode metrics")
    p.add_argument("--scenario", default="flocking", help="one of: " + ", ".join(list_scenarios()))
    p.add_argument("--policy", default="vasarhelyi", choices=["vasarhelyi", "random", "zero"])
    p.add_argument("--episodes", type=int, default=4)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--set", action="append", metavar="KEY=VALUE", help="override a parameter")
    p.add_argument("--json", metavar="FILE", help="also write the results, config and versions")

    from flockenv.reproduce import EXPERIMENTS

    p = sub.add_parser("reproduce", help="reproduce the paper's figures with the analytic law")
    p.add_argument("experiments", nargs="*", metavar="EXPERIMENT",
                   help=f"any of {', '.join(EXPERIMENTS)}, or all (the default)")
    p.add_argument("--quick", action="store_true", help="fewer seeds, shorter runs (about a minute)")
    p.add_argument("--out", default="reproduction", help="folder for the figures and results")
    p.add_argument("--seeds", type=int, default=None, help="seeds per setting (default 5, quick 2)")

    args = parser.parse_args(argv)
    try:
        if args.command == "scenarios":
            for name in list_scenarios():
                print(f"{name:<12} {scenario_description(name).splitlines()[0]}")
        elif args.command == "config":
            cfg = make_config(args.scenario, **parse_overrides(args.set))
            print(json.dumps(cfg.to_dict(), indent=2))
        elif args.command == "rollout":
            res = run_rollout(args.scenario, args.policy, args.episodes, args.seed,
                          parse_overrides(args.set))
            _print_rollout(res)
            if args.json:
                with open(args.json, "w") as f:
                    json.dump(res, f, indent=2)
        elif args.command == "reproduce":
            from flockenv.reproduce import reproduce

            doc = reproduce(args.experiments or ["all"], quick=args.quick, out=args.out,
                            seeds=args.seeds)
            print((Path(args.out) / "results.md").read_text(), end="")
            print(f"figures, results.json and results.md in {args.out}/")
    except ValueError as e:
        print(f"flock: error: {e}", file=sys.stderr)
        return 2
    return 0


if __name__ == "__main__":
    sys.exit(main())
