"""PPO with stable-baselines3: one policy shared by every copter of every flock.

Reads top to bottom: arguments, environment, model, callbacks, learning, saving.
"""

from __future__ import annotations

import dataclasses
import json
import time
from pathlib import Path

from flockenv.training.common import TrainArgs, command_line, plot_curve

__all__ = ["train_sb3"]


def train_sb3(args: TrainArgs) -> Path:
    import torch
    from stable_baselines3 import PPO
    from stable_baselines3.common.callbacks import CallbackList, CheckpointCallback
    from stable_baselines3.common.logger import configure
    from stable_baselines3.common.vec_env import VecNormalize

    from flockenv.provenance import versions
    from flockenv.scenarios import make_config
    from flockenv.vector import FlockVecEnv
    from flockenv.training.callbacks import FlockMetricsCallback, ProgressBarCallback

    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    torch.set_num_threads(args.threads)

    # 1. The environment: B flocks x N copters, all slots feed one policy.
    config = make_config(args.scenario, **args.overrides)
    env = FlockVecEnv(config, args.num_envs)
    resuming = args.resume and (out / "model.zip").exists()
    if resuming:
        env = VecNormalize.load(str(out / "vecnormalize.pkl"), env)
    elif args.normalize:
        env = VecNormalize(env, norm_obs=True, norm_reward=True, gamma=args.gamma)

    # 2. The model: new, or the last save of this run folder.
    if resuming:
        model = PPO.load(out / "model.zip", env=env, device="cpu")
    else:
        model = PPO(
            "MlpPolicy", env, n_steps=args.n_steps, batch_size=args.batch_size,
            n_epochs=args.n_epochs, learning_rate=args.learning_rate, gamma=args.gamma,
            gae_lambda=args.gae_lambda, clip_range=args.clip_range, ent_coef=args.ent_coef,
            policy_kwargs={"net_arch": list(args.net_arch), "log_std_init": args.log_std_init},
            seed=args.seed, device="cpu", verbose=0)
    model.set_logger(configure(str(out), ["csv", "tensorboard"]))

    # 3. Callbacks: a progress bar with time left, flock metrics in the log, checkpoints.
    slots = env.num_envs
    remaining = args.timesteps - (model.num_timesteps if resuming else 0)
    callbacks = CallbackList([
        ProgressBarCallback(remaining, disable=not args.progress),
        FlockMetricsCallback(),
        CheckpointCallback(save_freq=max(1, args.checkpoint_every // slots),
                           save_path=str(out / "checkpoints"), name_prefix="model",
                           save_vecnormalize=isinstance(env, VecNormalize)),
    ])

    # 4. Learn.
    t0 = time.perf_counter()
    if remaining > 0:
        model.learn(total_timesteps=remaining, callback=callbacks, reset_num_timesteps=not resuming)
    wall = time.perf_counter() - t0

    # 5. Save the policy, its normalisation, and what made it.
    model.save(out / "model.zip")
    if isinstance(env, VecNormalize):
        env.save(str(out / "vecnormalize.pkl"))
    previous = json.loads((out / "run.json").read_text()) if resuming else {}
    run = {
        "args": dataclasses.asdict(args), "config": config.to_dict(),
        "scenario": args.scenario, "seed": args.seed, "timesteps": int(model.num_timesteps),
        "wall_seconds": previous.get("wall_seconds", 0.0) + wall, "versions": versions(),
        "command": command_line(args),
    }
    (out / "run.json").write_text(json.dumps(run, indent=2))
    plot_curve(out)
    return out
