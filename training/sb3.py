"""PPO with stable-baselines3: one policy shared by every copter of every flock.

Reads top to bottom: the starting point, environment, model, logs and callbacks,
learning, saving.  The run folder is data (:mod:`flockenv.training.runfolder`):
``policy.npz`` (weights, Adam state, normalisation), ``run.json`` (arguments, config,
the network's architecture), ``checkpoints/``, ``progress.csv``.  ``--resume`` starts
from the snapshot with the most agent-steps, drops the rows of ``progress.csv``
logged after it, and appends; its flocks fly root seeds of their own, after those of
the earlier segments (:func:`flockenv.training.domains.root_seed`: every training seed
stays below the benchmark's).  An interrupt (Ctrl-C) saves
``policy.npz`` and ``run.json`` (status ``interrupted``) before it stops the run.
"""

from __future__ import annotations

import csv
import dataclasses
import sys
import time
from pathlib import Path

from flockenv.training.common import TrainArgs, command_line, plot_curve, whole_rollouts
from flockenv.training.runfolder import (CHECKPOINTS, POLICY_FILE, PROGRESS, RUN_JSON,
                                         checkpoint_path, latest_snapshot, truncate_progress,
                                         write_snapshot)

__all__ = ["train_sb3"]


def train_sb3(args: TrainArgs, record: dict | None = None) -> Path:
    """Train as ``args`` says into ``args.out`` (made ready by
    :func:`~flockenv.training.common.prepare_run_folder`; ``record`` is the run.json
    of the run being resumed)."""
    from stable_baselines3 import PPO
    from stable_baselines3.common.callbacks import CallbackList
    from stable_baselines3.common.logger import Logger, TensorBoardOutputFormat
    from stable_baselines3.common.vec_env import VecNormalize

    from flockenv.provenance import versions, write_json
    from flockenv.config import make_config
    from flockenv.threads import limit_torch
    from flockenv.training import sb3_files as files
    from flockenv.training.callbacks import (FlockMetricsCallback, ProgressBarCallback,
                                             SnapshotCallback)
    from flockenv.training.domains import member_configs, root_seed, training_env
    from flockenv.training.heading import HeadingFrame, HeadingFrameVecEnv, vector_fields
    from flockenv.vector import FlockMonitor

    out = Path(args.out)
    limit_torch(args.threads)

    # 1. Where to start: nothing, or the newest snapshot of the run being resumed.
    snapshot = _resume_point(out) if args.resume else None
    start = snapshot.timesteps if snapshot else 0

    # 2. The environment: B flocks x N copters (or a mixture of configs), all slots feed one
    #    policy; the monitor counts one episode per copter per flock episode (ep_rew_mean,
    #    ep_len_mean).  A set architecture sees the observation on its own scales (per-input
    #    statistics would tie it to one K); rewards are normalised either way.
    previous = record or {}
    segments = list(previous.get("segments", []))
    config = make_config(args.scenario, **args.overrides)
    venv = training_env(args)
    roots = root_seed(args.seed, args.num_envs, len(segments) if snapshot else 0)
    frame = None
    if args.policy_frame == "heading":
        frame = {"kind": "heading", "vectors": list(vector_fields(member_configs(args)[0][1]))}
        venv = HeadingFrameVecEnv(venv, HeadingFrame(venv.obs_layout, frame["vectors"], venv.dim))
    env = FlockMonitor(venv)
    if snapshot is not None and args.normalize:
        env = files.load_normalize_group(VecNormalize, env, snapshot.group("normalize"),
                                         snapshot.path)
    elif args.normalize:
        env = VecNormalize(env, norm_obs=args.arch == "mlp", norm_reward=True, gamma=args.gamma)

    # 3. The model: new, then filled with the snapshot's weights and optimiser state.
    policy_kwargs = {"net_arch": list(args.net_arch), "log_std_init": args.log_std_init}
    if args.arch != "mlp":
        policy_kwargs.update(extractor_kwargs(args, venv))
    model = PPO(
        "MlpPolicy", env, n_steps=args.n_steps, batch_size=args.batch_size,
        n_epochs=args.n_epochs, learning_rate=args.learning_rate, gamma=args.gamma,
        gae_lambda=args.gae_lambda, clip_range=args.clip_range, ent_coef=args.ent_coef,
        policy_kwargs=policy_kwargs, seed=args.seed + start, device="cpu", verbose=0)
    env.seed(roots)   # the flocks' root seeds (PPO seeded them with its own seed)
    if snapshot is not None:
        files.load_policy_group(model.policy, snapshot.group("policy"), snapshot.path)
        files.load_optimizer_group(model.policy.optimizer, snapshot.group("optimizer"),
                                   snapshot.path)
        model.num_timesteps = start
        model._n_updates = int(snapshot.group("train")["n_updates"])
        truncate_progress(out / PROGRESS, start)

    def groups() -> dict:
        g = {"policy": files.policy_group(model.policy),
             "optimizer": files.optimizer_group(model.policy.optimizer),
             "train": {"n_updates": model._n_updates}}
        if isinstance(env, VecNormalize):
            g["normalize"] = files.normalize_group(env)
        return g

    def save_record(status: str, timesteps: int, wall: float) -> None:
        seg = [{"from": start, "to": timesteps, "wall_seconds": wall, "status": status}]
        write_json(out / RUN_JSON, {
            "args": dataclasses.asdict(args), "config": config.to_dict(),
            "mixture": [{**m, "config": c.to_dict()} for m, (_, c) in
                        zip(args.mixture, member_configs(args))] if args.mixture else None,
            "scenario": args.scenario, "seed": args.seed, "timesteps": timesteps,
            "wall_seconds": previous.get("wall_seconds", 0.0) + wall, "versions": versions(),
            "command": command_line(args), "status": status,
            "policy": {**files.architecture(model.policy), "normalize": args.normalize,
                       **({"frame": frame} if frame else {})},
            "segments": segments + seg,
        })

    def save_checkpoint(steps: int) -> None:
        (out / CHECKPOINTS).mkdir(exist_ok=True)
        write_snapshot(checkpoint_path(out, steps), timesteps=steps, **groups())

    # A record from the start, so that a run stopped hard can be resumed from its checkpoints.
    save_record("training", previous.get("timesteps", 0), 0.0)

    # 4. Logs (progress.csv appended on resume, TensorBoard) and callbacks.
    model.set_logger(Logger(str(out), [AppendingCSV(out / PROGRESS),
                                       TensorBoardOutputFormat(str(out))]))
    remaining = args.timesteps - start
    rollout = args.n_steps * env.num_envs
    planned = whole_rollouts(remaining, rollout)   # what learn() trains: whole rollouts
    if args.progress and planned != max(remaining, 0):
        print(f"training {planned:,} agent-steps, to {start + planned:,} in all: PPO learns "
              f"from whole rollouts of {rollout:,} ({env.num_envs} copter slots x "
              f"{args.n_steps} steps), so --timesteps {args.timesteps:,} is rounded up",
              file=sys.stderr)
    callbacks = CallbackList([
        ProgressBarCallback(planned, disable=not args.progress),
        FlockMetricsCallback(),
        SnapshotCallback(args.checkpoint_every, save_checkpoint),
    ])

    # 5. Learn; an interrupt keeps what was learnt.
    t0 = time.perf_counter()
    try:
        if remaining > 0:
            model.learn(total_timesteps=remaining, callback=callbacks, reset_num_timesteps=False)
    except KeyboardInterrupt:
        write_snapshot(out / POLICY_FILE, timesteps=model.num_timesteps, **groups())
        save_record("interrupted", int(model.num_timesteps), time.perf_counter() - t0)
        print(f"\ninterrupted at {model.num_timesteps:,} agent-steps: saved {out / POLICY_FILE}; "
              f"continue with --resume", file=sys.stderr)
        raise
    finally:
        model.logger.close()

    # 6. Save the policy, its optimiser and normalisation, and what made it.
    write_snapshot(out / POLICY_FILE, timesteps=model.num_timesteps, **groups())
    save_record("complete", int(model.num_timesteps), time.perf_counter() - t0)
    plot_curve(out)
    return out


def extractor_kwargs(args: TrainArgs, venv) -> dict:
    """SB3's ``policy_kwargs`` for the set architecture ``args.arch`` over ``venv``'s
    observation layout."""
    from flockenv.training.extractors import SetLayout, extractor_class

    kwargs = {"layout": SetLayout.of(venv.obs_layout, venv.dim).to_json(), "hidden": args.hidden}
    if args.arch == "attention":
        kwargs["heads"] = args.heads
    if args.nearest is not None:
        kwargs["nearest"] = args.nearest
    return {"features_extractor_class": extractor_class(args.arch),
            "features_extractor_kwargs": kwargs}


def _resume_point(out: Path):
    snapshot = latest_snapshot(out)
    if snapshot is not None:
        return snapshot
    if (out / "model.zip").exists():
        raise ValueError(f"{out} holds a stable-baselines3 model.zip and no {POLICY_FILE}: "
                         f"--resume continues from {POLICY_FILE} only. Convert it once, if you "
                         f"trust it: flockenv convert {out} --trust-pickles")
    raise ValueError(f"nothing to resume in {out}: no {POLICY_FILE} and no "
                     f"{CHECKPOINTS}/policy_*_steps.npz")


def AppendingCSV(path: Path):
    """stable-baselines3's CSV log, continuing an existing ``progress.csv``: its header
    is read back, rows are appended (new columns still widen the whole file)."""
    from stable_baselines3.common.logger import CSVOutputFormat

    class _Appending(CSVOutputFormat):
        def __init__(self, filename: Path):
            keys = []
            if filename.exists() and filename.stat().st_size:
                with open(filename, newline="") as f:
                    keys = next(csv.reader(f), [])
            self.file = open(filename, "r+" if keys else "w+")
            self.file.seek(0, 2)
            self.keys, self.separator, self.quotechar = keys, ",", '"'

    return _Appending(path)
