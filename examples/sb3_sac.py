"""stable-baselines3 SAC on flockenv's VecEnv (an off-policy route; the actions are a Box).

The VecEnv's action space is ``Box(-1, 1, (dim,), float32)`` per slot (a desired velocity
over ``v_max``), which is what SAC needs.  Every env step adds ``n_flocks * n_agents``
transitions to the replay buffer; ``TimeLimit.truncated`` in the infos tells SAC that an
episode's end by ``max_seconds`` is a time limit, so it bootstraps past it.

Threads: this script trains with stable-baselines3 itself, so flockenv does not set torch's
threads (``flockenv train`` does); :func:`main` calls ``flockenv.threads.limit_torch()``
(``FLOCKENV_THREADS`` when set, else one thread: torch's default, a thread per core spinning
between operations, is what slows training beside a busy process).

    python examples/sb3_sac.py             # 50k agent-steps
"""

from __future__ import annotations

import sys

from stable_baselines3 import SAC

import flockenv
from flockenv.vector import FlockMonitor


def main(timesteps: int = 50_000, n_flocks: int = 2, n_agents: int = 8,
         max_seconds: float = 40.0, learning_starts: int = 2_000) -> SAC:
    flockenv.threads.limit_torch()   # torch's threads: FLOCKENV_THREADS, else one
    venv = flockenv.make_vec_env("flocking", num_envs=n_flocks, n_agents=n_agents,
                                 max_seconds=max_seconds)
    env = FlockMonitor(venv)
    # train_freq and gradient_steps count env steps, each num_envs transitions.
    model = SAC("MlpPolicy", env, learning_starts=learning_starts, buffer_size=200_000,
                batch_size=256, train_freq=1, gradient_steps=1, seed=0, device="cpu", verbose=1)
    model.learn(total_timesteps=timesteps)
    return model


if __name__ == "__main__":
    main(*(int(a) for a in sys.argv[1:2]))
