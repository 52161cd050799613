"""SuperSuit's route from a PettingZoo env to stable-baselines3, its two known bugs, and the
way around them: flockenv's own VecEnv.

The route many PettingZoo tutorials take is ``pettingzoo_env_to_vec_env_v1`` (every agent
a slot of a vector env) then ``concat_vec_envs_v1(..., base_class="stable_baselines3")``
(several copies side by side, as an SB3 ``VecEnv``).  It trains, but (SuperSuit 3.11):

1. ``PPO(seed=s)`` breaks: SB3 seeds the env through ``VecEnv.seed``, which SuperSuit's
   ``ConcatVecEnv`` lacks (``AttributeError: 'ConcatVecEnv' object has no attribute
   'seed'``, with stable-baselines3 2.9), and ``reset(seed=)`` goes the same way.  Without
   a seed for the env, each run flies other episodes, even with torch and numpy seeded.
2. ``TimeLimit.truncated`` is dropped: an episode cut by ``max_seconds`` comes back as a
   plain ``done``, so SB3 treats the time limit as a real end and does not bootstrap past
   it (a biased value target in a task that is all time limits).

It also cannot run flocks that lose copters to faults (``black_death=True`` would be
needed).  ``flockenv.make_vec_env`` has none of these problems: ``seed(s)`` seeds flock b
with ``s + b``, time limits carry ``TimeLimit.truncated``, lost copters end their
episodes as true terminations.

Threads: stable-baselines3 here is this script's, not ``flockenv train``'s, so flockenv does
not set torch's threads, whose default is a thread per core, spinning between operations;
:func:`main` calls ``flockenv.threads.limit_torch()`` (``FLOCKENV_THREADS`` when set, else
one thread).  In a script of your own, call it too, or start with ``OMP_NUM_THREADS=1``
(torch reads it at import; the simulator's loops then take one thread too).

    python examples/supersuit_sb3.py
"""

from __future__ import annotations

import numpy as np
import supersuit as ss
from stable_baselines3 import PPO
from stable_baselines3.common.utils import set_random_seed

import flockenv
from flockenv.vector import FlockMonitor


def supersuit_vec_env(n_flocks: int, **config):
    """The SuperSuit route: ``n_flocks`` copies of the parallel env as one SB3 VecEnv."""
    vec = ss.pettingzoo_env_to_vec_env_v1(flockenv.parallel_env(**config))
    return ss.concat_vec_envs_v1(vec, n_flocks, num_cpus=0, base_class="stable_baselines3")


def first_rollout(env, n_steps: int, seed: int | None) -> np.ndarray:
    """The observations of the first rollout of ``PPO(seed=seed)`` on ``env``."""
    model = PPO("MlpPolicy", env, n_steps=n_steps, batch_size=n_steps * env.num_envs,
                n_epochs=1, seed=seed, device="cpu")
    model.learn(total_timesteps=n_steps * env.num_envs)
    return model.rollout_buffer.observations.copy()


def reproducible(make, n_steps: int) -> tuple[bool, str]:
    """Do two runs of PPO(seed=0) see the same first rollout?  Where ``PPO(seed=0)``
    raises, seed torch, numpy and random by hand (all but the env) and try again."""
    try:
        runs = [first_rollout(make(), n_steps, seed=0) for _ in range(2)]
        how = "PPO(seed=0)"
    except AttributeError as e:
        how = f"PPO(seed=0) raised AttributeError ({e}); seeded by hand"
        runs = []
        for _ in range(2):
            set_random_seed(0)
            runs.append(first_rollout(make(), n_steps, seed=None))
    return np.array_equal(*runs), how


def time_limit_infos(env, decisions: int) -> list:
    """The infos of the step at which the first episode reaches its time limit."""
    env.reset()
    for _ in range(decisions):
        _, _, dones, infos = env.step(np.zeros((env.num_envs, *env.action_space.shape),
                                               np.float32))
    assert dones.all(), "the episodes should end at their time limit here"
    return infos


def main(n_flocks: int = 2, n_agents: int = 6, max_seconds: float = 4.0, n_steps: int = 16) -> dict:
    flockenv.threads.limit_torch()   # torch's threads: FLOCKENV_THREADS, else one
    config = dict(n_agents=n_agents, max_seconds=max_seconds)
    decisions = flockenv.make_config("flocking", **config).n_steps
    routes = {
        "supersuit": lambda: supersuit_vec_env(n_flocks, **config),
        "flockenv": lambda: FlockMonitor(flockenv.make_vec_env(num_envs=n_flocks, **config)),
    }
    found = {}
    for name, make in routes.items():
        same, how = reproducible(make, n_steps)
        infos = time_limit_infos(make(), decisions)
        flagged = all(info.get("TimeLimit.truncated", False) for info in infos)
        found[name] = {"reproducible": same, "time_limit_flagged": flagged, "seeding": how}
        print(f"{name}: {how}: the same rollout twice: {same}; "
              f"time limits flagged TimeLimit.truncated: {flagged}")
    return found


if __name__ == "__main__":
    main()
