"""Train one policy shared by every copter: :func:`train` runs ``TrainArgs.algo``.

    flockenv train --scenario flocking --timesteps 2000000 --seed 0 --out runs/ppo-flocking

``ppo`` is stable-baselines3 (:mod:`flockenv.training.sb3`); ``rllib-ppo`` trains the
same kind of policy on RLlib (:mod:`flockenv.training.rllib`).  The run folder holds
``policy.npz`` (weights, optimiser state and normalisation as plain arrays),
``run.json`` (flock config, arguments, the network's architecture, seed, package
versions, time), ``progress.csv`` and TensorBoard logs (the training curve),
``curve.png`` and ``checkpoints/``; see :mod:`flockenv.training.runfolder`.  A folder
that holds a run is refused unless ``--resume`` continues it (from its newest
snapshot) or ``--force`` starts it afresh.  A run holds the lock of its folder from start
to end (:func:`flockenv.provenance.locked_folder`): a second run into the same folder is
refused, never interleaved with it.
"""

from __future__ import annotations

from pathlib import Path

from flockenv.provenance import locked_folder, remove_stale
from flockenv.training.common import ALGOS, TrainArgs, prepare_run_folder, resumed_args
from flockenv.training.runfolder import CHECKPOINTS

__all__ = ["ALGOS", "TrainArgs", "train"]

RLLIB_HINT = 'pip install "flockenv[rllib]"'


def train(args: TrainArgs) -> Path:
    """Train as ``args.algo`` says; returns the run folder."""
    if args.algo == "rllib-ppo":
        try:
            import flockenv.training.rllib  # noqa: F401
        except ImportError as e:
            raise ValueError(f"algo 'rllib-ppo' needs RLlib: {RLLIB_HINT} ({e})") from None
    with locked_folder(args.out, "--out") as out:
        remove_stale(out / CHECKPOINTS)
        return _train(args)


def _train(args: TrainArgs) -> Path:
    record = prepare_run_folder(args)
    if record is not None:
        args = resumed_args(args, record)
    if args.algo == "rllib-ppo":
        from flockenv.training.rllib import train_rllib

        return train_rllib(args, record)
    from flockenv.training.sb3 import train_sb3

    return train_sb3(args, record)
