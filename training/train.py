"""Train one policy shared by every copter: :func:`train` runs ``TrainArgs.algo``.

    flock train --scenario flocking --timesteps 2000000 --seed 0 --out runs/ppo-flocking

``ppo`` is stable-baselines3 (:mod:`flockenv.training.sb3`); ``rllib-ppo`` trains the same
kind of policy on RLlib (:mod:`flockenv.training.rllib`).  The run folder then holds ``model.zip`` (the policy), ``vecnormalize.pkl`` (the
observation and reward normalisation it was trained with), ``run.json`` (flock
config, arguments, seed, package versions, time), ``progress.csv`` and TensorBoard
logs (the training curve), ``curve.png`` and ``checkpoints/``.  Run the same
command with ``--resume`` to continue from the last save.
"""

from __future__ import annotations

from pathlib import Path

from flockenv.training.common import ALGOS, TrainArgs, check_run_folder

__all__ = ["ALGOS", "TrainArgs", "train"]


def train(args: TrainArgs) -> Path:
    """Train as ``args.algo`` says; returns the run folder."""
    check_run_folder(args)
    if args.algo == "rllib-ppo":
        try:
            from flockenv.training.rllib import train_rllib
        except ImportError as e:
            raise ValueError(f"algo 'rllib-ppo' needs RLlib: pip install -e \".[rllib]\" "
                             f"({e})") from None
        return train_rllib(args)
    from flockenv.training.sb3 import train_sb3

    return train_sb3(args)
