"""Train one policy shared by every copter with PPO (stable-baselines3).

    flock train --scenario flocking --timesteps 2000000 --seed 0 --out runs/ppo-flocking

Reads top to bottom: arguments, environment, model, callbacks, learning, saving.
The run folder then holds ``model.zip`` (the policy), ``vecnormalize.pkl`` (the
observation and reward normalisation it was trained with), ``run.json`` (flock
config, arguments, seed, package versions, time), ``progress.csv`` and TensorBoard
logs (the training curve), ``curve.png`` and ``checkpoints/``.  Run the same
command with ``--resume`` to continue from the last save.
"""

from __future__ import annotations

import dataclasses
import json
import time
from dataclasses import dataclass, field
from pathlib import Path

__all__ = ["TrainArgs", "train"]


@dataclass
class TrainArgs:
    """Arguments of a training run; the defaults are the ones the shipped policy used."""

    scenario: str = "flocking"
    algo: str = "ppo"
    timesteps: int = 2_000_000     # agent-steps (one per copter per decision)
    seed: int = 0
    out: str = "runs/ppo-flocking"
    overrides: dict = field(default_factory=dict)  # flat flock config overrides (--set)
    resume: bool = False
    # 16 flocks x 10 copters = 160 parallel slots: enough diverse experience per update,
    # and the batched core steps them all at once.
    num_envs: int = 16
    # 128 decisions (25.6 s of flight) per slot and update: 20,480 samples, long enough to
    # see the consequences of a turn or a near miss, short enough for frequent updates.
    n_steps: int = 128
    batch_size: int = 4096         # 5 minibatches per epoch
    n_epochs: int = 5              # samples are correlated across a flock: few passes
    learning_rate: float = 3e-4
    gamma: float = 0.99            # ~100-step (20 s) horizon: an approach and its recovery
    gae_lambda: float = 0.95
    clip_range: float = 0.2
    ent_coef: float = 0.0
    log_std_init: float = -0.5     # initial action noise std 0.6 of the [-1, 1] action range
    net_arch: tuple = (64, 64)     # small: the shipped model stays a few hundred kB
    normalize: bool = True         # observations and rewards, running statistics
    checkpoint_every: int = 500_000
    threads: int = 1               # torch on 2 cores: one thread is faster
    progress: bool = True

    def __post_init__(self):
        if self.algo != "ppo":
            raise ValueError(f"algo must be 'ppo' (got {self.algo!r})")
        for name in ("timesteps", "num_envs", "n_steps", "batch_size", "n_epochs", "threads"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, int) or v < 1:
                raise ValueError(f"{name} must be an integer >= 1 (got {v!r})")


def train(args: TrainArgs) -> Path:
    import torch
    from stable_baselines3 import PPO
    from stable_baselines3.common.callbacks import CallbackList, CheckpointCallback
    from stable_baselines3.common.logger import configure
    from stable_baselines3.common.vec_env import VecNormalize

    from flockenv.provenance import versions
    from flockenv.scenarios import make_config
    from flockenv.vector import FlockVecEnv
    from training.callbacks import FlockMetricsCallback, ProgressBarCallback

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


def command_line(args: TrainArgs) -> str:
    sets = " ".join(f"--set {k}={v}" for k, v in args.overrides.items())
    return (f"flock train --scenario {args.scenario} --algo {args.algo} --timesteps {args.timesteps} "
            f"--seed {args.seed} --out {args.out} {sets}").strip()


def plot_curve(run_dir) -> Path | None:
    """``curve.png`` from ``progress.csv``: episode return and flock Φ / collisions."""
    import csv

    from flockenv import plots

    path = Path(run_dir) / "progress.csv"
    if not path.exists():
        return None
    with open(path) as f:
        rows = [r for r in csv.DictReader(f) if r.get("rollout/ep_rew_mean")]
    if not rows:
        return None

    def col(name):
        return [float(r[name]) if r.get(name) not in (None, "") else float("nan") for r in rows]

    return plots.training_curve(col("time/total_timesteps"), {
        "episode return per agent": col("rollout/ep_rew_mean"),
        "Φ (episode mean)": col("flock/phi_mean"),
        "collision events per episode": col("flock/collision_events"),
    }, path_out=Path(run_dir) / "curve.png")
