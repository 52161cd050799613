"""Where one PPO iteration's time goes: ``python benchmarks/profile_training.py [--recipe
NAME] [--iterations N] [--json FILE]``.

Trains a recipe (default ``flocking-v4``; ``default`` is the default setup, an MLP on 16
flocks of 10) through ``flockenv train``'s own code for ``--iterations`` PPO iterations
(each a rollout of every copter slot for ``n_steps`` decisions, then ``n_epochs`` passes
over it in minibatches) and splits the time of the iterations after the first (the first
loads the compiled loops) into:

- ``simulator``: stepping the flocks (the mixture's members, their padding);
- ``heading frame``: turning observations into each copter's heading frame and actions back;
- ``monitor and normalisation``: the episode monitor and the running reward normalisation;
- ``policy, rollout``: the policy acting for every copter slot, each decision;
- ``encoder forward, update`` and ``heads forward, update``: the update's forward passes,
  the set encoder's and the rest of the policy's (action distribution, value);
- ``backward``: ``loss.backward()``;
- ``optimiser``: gradient clipping and Adam's step;
- ``rest``: everything else of ``learn()`` (the rollout buffer and the advantages, the
  minibatches, the loss, callbacks, logging).

Each part is exclusive (a part inside another is counted once, in the inner one).  The
times are wall-clock on this machine, one torch thread (the recipes' ``threads``); run it
on an otherwise idle machine, or read the shares rather than the seconds.
"""

from __future__ import annotations

import argparse
import contextlib
import dataclasses
import functools
import sys
import tempfile
import time
from pathlib import Path

PARTS = ("simulator", "heading frame", "monitor and normalisation", "policy, rollout",
         "encoder forward, update", "heads forward, update", "backward", "optimiser", "rest")


class Clock:
    """Exclusive wall time by part: entering a part pauses the part it is inside."""

    def __init__(self):
        self.spent = dict.fromkeys(PARTS, 0.0)
        self.stack, self.since = [], None
        self.counting = False

    def _switch(self) -> None:
        """Charge the time since the last switch to the part now innermost."""
        now = time.perf_counter()
        if self.stack and self.counting:
            self.spent[self.stack[-1]] += now - self.since
        self.since = now

    @contextlib.contextmanager
    def part(self, name):
        self._switch()
        self.stack.append(name)
        try:
            yield
        finally:
            self._switch()
            self.stack.pop()


def wrap(clock: Clock, owner, method: str, part, when=lambda: True) -> None:
    """Count the calls of ``owner.method`` as ``part`` (a name, or a callable of no
    arguments giving one)."""
    inner = getattr(owner, method)

    @functools.wraps(inner)
    def timed(*args, **kwargs):
        name = part() if callable(part) else part
        with clock.part(name):
            return inner(*args, **kwargs)

    setattr(owner, method, timed)


def profile(recipe: str | None, iterations: int) -> dict:
    import torch
    from stable_baselines3.common.on_policy_algorithm import OnPolicyAlgorithm
    from stable_baselines3.common.policies import ActorCriticPolicy
    from stable_baselines3.common.vec_env import VecNormalize
    from stable_baselines3.common.vec_env.vec_monitor import VecMonitor
    from stable_baselines3.ppo import PPO

    from flockenv.training import extractors, heading
    from flockenv.training.common import TrainArgs, recipe_args
    from flockenv.training.train import train
    from flockenv.vector import FlockVecEnv, MixtureVecEnv

    clock = Clock()
    phase = {"now": "rollout"}
    wrap(clock, FlockVecEnv, "step_wait", "simulator")
    wrap(clock, FlockVecEnv, "step_async", "simulator")
    wrap(clock, MixtureVecEnv, "step_wait", "simulator")
    wrap(clock, heading.HeadingFrameVecEnv, "step_wait", "heading frame")
    wrap(clock, heading.HeadingFrameVecEnv, "step_async", "heading frame")
    wrap(clock, VecNormalize, "step_wait", "monitor and normalisation")
    wrap(clock, VecMonitor, "step_wait", "monitor and normalisation")
    wrap(clock, ActorCriticPolicy, "forward", "policy, rollout")
    wrap(clock, ActorCriticPolicy, "evaluate_actions", "heads forward, update")
    wrap(clock, extractors.SetExtractor, "forward",
         lambda: "encoder forward, update" if phase["now"] == "update" else "policy, rollout")
    wrap(clock, torch.Tensor, "backward", "backward")
    wrap(clock, torch.nn.utils, "clip_grad_norm_", "optimiser")
    wrap(clock, torch.optim.Adam, "step", "optimiser")

    rounds = {"n": 0, "t0": None, "t1": None}
    collect, learn_train = OnPolicyAlgorithm.collect_rollouts, PPO.train

    def collect_rollouts(self, *args, **kwargs):
        rounds["n"] += 1
        clock.counting = rounds["n"] > 1       # the first iteration loads the compiled loops
        if clock.counting and rounds["t0"] is None:
            rounds["t0"] = time.perf_counter()
        phase["now"] = "rollout"
        with clock.part("rest"):
            return collect(self, *args, **kwargs)

    OnPolicyAlgorithm.collect_rollouts = collect_rollouts

    def ppo_train(self, *args, **kwargs):
        phase["now"] = "update"
        with clock.part("rest"):
            out = learn_train(self, *args, **kwargs)
        phase["now"] = "rollout"
        rounds["t1"] = time.perf_counter()       # the last update's end: learn() is done
        return out

    PPO.train = ppo_train
    with tempfile.TemporaryDirectory() as folder:
        out = str(Path(folder) / "run")
        if recipe:
            args = recipe_args(recipe, out=out, progress=False, timesteps=1)
        else:
            args = TrainArgs(out=out, progress=False, timesteps=1)
        per_rollout = args.n_steps * _slots(args)
        train(dataclasses.replace(args, timesteps=per_rollout * iterations))
    wall = rounds["t1"] - rounds["t0"]
    timed = sum(clock.spent.values())
    spent = dict(clock.spent)
    spent["rest"] += max(wall - timed, 0.0)       # the glue between the wrapped calls
    steps = per_rollout * (iterations - 1)
    return {"recipe": recipe or "default", "iterations_timed": iterations - 1,
            "agent_steps": steps, "seconds": wall, "agent_steps_per_s": steps / wall,
            "seconds_per_iteration": wall / (iterations - 1),
            "parts": {k: {"seconds_per_iteration": v / (iterations - 1), "share": v / wall}
                      for k, v in spent.items()}}


def _slots(args) -> int:
    from flockenv.training.domains import member_configs

    return sum(n * c.n_agents for n, c in member_configs(args))


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--recipe", default="flocking-v4",
                        help="a recipe, or 'default' for the default setup")
    parser.add_argument("--iterations", type=int, default=3,
                        help="PPO iterations, the first not timed (>= 2)")
    parser.add_argument("--json", help="write the result as JSON")
    args = parser.parse_args()
    if args.iterations < 2:
        parser.error("--iterations must be >= 2 (the first is not timed)")
    out = profile(None if args.recipe == "default" else args.recipe, args.iterations)
    print(f"{out['recipe']}: {out['agent_steps_per_s']:,.0f} agent-steps/s, "
          f"{out['seconds_per_iteration']:.1f} s per iteration ({out['iterations_timed']} timed)")
    print("| part | s / iteration | share |")
    print("|---|---|---|")
    for name, p in out["parts"].items():
        print(f"| {name} | {p['seconds_per_iteration']:.2f} | {100 * p['share']:.0f} % |")
    if args.json:
        from flockenv.provenance import versions, write_json

        write_json(args.json, {**out, "command": " ".join(sys.argv), "versions": versions()})
    return 0


if __name__ == "__main__":
    sys.exit(main())
