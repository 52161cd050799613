"""stable-baselines3 PPO on flockenv's VecEnv: one policy shared by every copter of B flocks.

``flockenv.make_vec_env(num_envs=B)`` is an SB3 ``VecEnv`` of ``B * n_agents`` slots (slot
``b * N + i`` is copter i of flock b).  Wrap it with ``FlockMonitor`` where SB3's
``VecMonitor`` would go: it counts one episode per copter per flock episode, also when
faults take copters out (``VecMonitor`` would count every step of a lost copter's slot as
an episode).  ``PPO(seed=s)`` seeds flock b with ``s + b``, so a run is reproducible.

Threads: this script trains with stable-baselines3 itself, so flockenv does not set torch's
threads (``flockenv train`` does); :func:`main` calls ``flockenv.threads.limit_torch()``
(``FLOCKENV_THREADS`` when set, else one thread: torch's default, a thread per core spinning
between operations, is what slows training beside a busy process).

    python examples/sb3_ppo.py             # 200k agent-steps, a few minutes on a laptop
"""

from __future__ import annotations

import sys

from stable_baselines3 import PPO
from stable_baselines3.common.evaluation import evaluate_policy
from stable_baselines3.common.vec_env import VecNormalize

import flockenv
from flockenv.vector import FlockMonitor


def main(timesteps: int = 200_000, n_flocks: int = 8, n_agents: int = 10,
         max_seconds: float = 60.0, n_steps: int = 256, eval_episodes: int = 20) -> PPO:
    flockenv.threads.limit_torch()   # torch's threads: FLOCKENV_THREADS, else one
    # 1. The environment: B flocks x N copters; faults take 20 % of each flock out at 20 s.
    venv = flockenv.make_vec_env("flocking", num_envs=n_flocks, n_agents=n_agents,
                                 max_seconds=max_seconds, fault_lost_fraction=0.2,
                                 fault_lost_at=max_seconds / 3)
    env = VecNormalize(FlockMonitor(venv), gamma=0.99)

    # 2. The model and its training; n_steps is per slot, so a rollout is
    #    n_steps * n_flocks * n_agents agent-steps.
    model = PPO("MlpPolicy", env, n_steps=n_steps, batch_size=min(1024, n_steps * env.num_envs),
                seed=0, device="cpu", verbose=1)
    model.learn(total_timesteps=timesteps)

    # 3. Evaluate: evaluate_policy reads the monitor's episodes (one per copter per flight).
    env.training = False
    env.norm_reward = False
    mean, std = evaluate_policy(model, env, n_eval_episodes=eval_episodes)
    print(f"return per copter and episode: {mean:.2f} +- {std:.2f}")
    return model


if __name__ == "__main__":
    main(*(int(a) for a in sys.argv[1:2]))
