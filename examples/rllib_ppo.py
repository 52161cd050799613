"""RLlib PPO (Ray's new API stack) on flockenv: train, load the policy, compare it with the law.

Needs ``pip install "flockenv[rllib]"`` (ray[rllib] pins its own gymnasium).  The same as
``flockenv train --algo rllib-ppo``: every copter is an agent of
``flockenv.training.rllib.FlockRLlibEnv`` (RLlib's ``ParallelPettingZooEnv`` over
``flockenv.parallel_env``, with distinct seeds per flock and env runner) and all map to
one shared RLModule.  The run folder holds RLlib's ``checkpoint/`` and ``policy.npz``
(plain arrays, loaded without pickle), which ``load_policy`` and ``flockenv compare`` read.
``flockenv.training.rllib.build_config(args, config)`` is the ``PPOConfig`` it trains, to
start from for your own RLlib experiments.

    python examples/rllib_ppo.py           # 200k agent-steps, one remote env runner
"""

from __future__ import annotations

import sys
from pathlib import Path

import ray

import flockenv
from flockenv.evaluation.compare import compare, format_table
from flockenv.training.policy import load_policy
from flockenv.training.train import TrainArgs, train


def main(timesteps: int = 200_000, n_agents: int = 10, max_seconds: float = 60.0,
         num_envs: int = 4, n_steps: int = 128, num_env_runners: int = 1,
         out: str = "runs/rllib-ppo-example", episodes: int = 4) -> dict:
    overrides = {"n_agents": n_agents, "max_seconds": max_seconds}

    # 1. Train: a local Ray instance for two cores, then PPO through the project's route.
    ray.init(num_cpus=2, include_dashboard=False, log_to_driver=False, configure_logging=False)
    try:
        run = train(TrainArgs(algo="rllib-ppo", timesteps=timesteps, num_envs=num_envs,
                              n_steps=n_steps, batch_size=min(4096, num_envs * n_steps * n_agents),
                              overrides=overrides, out=out, num_env_runners=num_env_runners,
                              force=True, progress=False))
    finally:
        ray.shutdown()

    # 2. Load the trained policy (no pickle, no Ray needed) and let it fly one flock.
    config = flockenv.make_config("flocking", **overrides)
    policy = load_policy(str(run), config)
    env = flockenv.parallel_env(config=config)
    obs, _ = env.reset(seed=0)
    while env.agents:
        obs, *_ = env.step(policy.act(obs))

    # 3. Compare it beside Vásárhelyi's law on the same seeded episodes.
    doc = compare([str(run), "vasarhelyi"], config, episodes=episodes, seed=100)
    print(format_table(doc["results"]))
    return doc


if __name__ == "__main__":
    main(*(int(a) for a in sys.argv[1:2]))
