"""Training callbacks: a progress bar with time left, flock metrics and the whole-task
scores they give in the logs, and snapshots of the run
(``checkpoints/policy_<STEPS>_steps.npz``)."""

from __future__ import annotations

import numpy as np
from stable_baselines3.common.callbacks import BaseCallback


class ProgressBarCallback(BaseCallback):
    """Bar over agent-steps, with rate and time left once the first iteration is timed.

    ``total`` is what ``learn`` will train: whole rollouts
    (:func:`~flockenv.training.common.whole_rollouts`), not the steps asked for; the bar
    counts every step trained.  Its rate and time left are those of whole PPO
    iterations, a rollout and the update after it (:meth:`flockenv.progress.Bar.pace`):
    a rollout alone runs several times faster than the iterations it is part of."""

    def __init__(self, total: int, disable: bool = False):
        super().__init__()
        self.total, self.disable, self.bar = total, disable, None

    def _on_training_start(self) -> None:
        from flockenv.progress import Bar

        self.bar = Bar(total=self.total, unit=" steps", unit_scale=True, desc="train",
                        disable=self.disable, mininterval=1.0)

    def _on_rollout_start(self) -> None:
        self.bar.pace()

    def _on_step(self) -> bool:
        self.bar.update(self.training_env.num_envs)   # one agent-step per copter slot
        return True

    def _on_training_end(self) -> None:
        self.bar.close()


def episode_scores(summary: dict, config) -> dict[str, float]:
    """The whole-task scores (:mod:`flockenv.scoring`) that follow from a flock's episode
    ``summary`` alone, for a flock of ``config``; no step is looked at again.

    - ``phi``: the summary's Φ, the time mean over every step (the score's own definition).
    - ``collisions``: collision events per copter-minute, where no copter can be lost (the
      summary does not hold the copters flying each step, only the flock's size).
    - ``speed_ratio`` and ``speed_error``: the time mean of the flock's mean speed over
      the commanded ``v_flock``, where that command is fixed (not drawn per episode, which
      the summary does not hold) and above 0; every step here, once per
      :data:`~flockenv.scoring.SAMPLE_SECONDS` in :class:`~flockenv.scoring.FlightScores`.
    """
    out = {"phi": float(summary["phi_mean"])}
    if keeps_every_copter(config) and summary["seconds"] > 0:
        minutes = config.n_agents * summary["seconds"] / 60.0
        out["collisions"] = summary["collision_events"] / minutes
    task = config.task
    if task.v_flock_range is None and task.v_flock > 0:
        out["speed_ratio"] = summary["mean_speed"] / task.v_flock
        out["speed_error"] = abs(out["speed_ratio"] - 1.0)
    return out


def keeps_every_copter(config) -> bool:
    """Whether no copter of a flock of ``config`` can be lost (no ``lost`` fault, scheduled,
    by share or at random)."""
    f = config.faults   # scheduled faults are held as (agent, kind, start, end)
    scheduled = any(kind == "lost" for _, kind, *_ in f.faults)
    return not scheduled and f.fault_lost_fraction == 0 and f.fault_rate_lost == 0


class FlockMetricsCallback(BaseCallback):
    """Logs the mean of each finished flock's episode summary (Φ, collisions, ...) as
    ``flock/<key>``, and the whole-task scores that follow from the summary
    (:func:`episode_scores`) as ``task/<score>``, each over the flocks that have it."""

    KEYS = ("phi_mean", "collision_events", "collision_ratio", "nn_mean", "outside_fraction",
            "mean_speed")

    def __init__(self):
        super().__init__()
        self.buffer: dict[str, list] = {k: [] for k in self.KEYS}
        self.scores: dict[str, list] = {}
        self.configs: list = []

    def _on_training_start(self) -> None:
        self.configs = self.training_env.get_attr("config")   # one per slot, read once

    def _on_step(self) -> bool:
        seen = set()
        for slot, info in enumerate(self.locals.get("infos", ())):
            # every slot of a flock carries the same summary object: one summary per flock
            # (flocks of a mixture differ in size, so slots cannot be grouped by number)
            if "flock" in info and id(info["flock"]) not in seen:
                seen.add(id(info["flock"]))
                for k in self.KEYS:
                    self.buffer[k].append(info["flock"][k])
                for k, v in episode_scores(info["flock"], self.configs[slot]).items():
                    self.scores.setdefault(k, []).append(v)
        return True

    def _on_rollout_end(self) -> None:
        if self.buffer["phi_mean"]:
            for k, v in self.buffer.items():
                self.logger.record(f"flock/{k}", float(np.mean(v)))
            for k, v in self.scores.items():
                self.logger.record(f"task/{k}", float(np.mean(v)))
            self.buffer = {k: [] for k in self.KEYS}
            self.scores = {}


class SnapshotCallback(BaseCallback):
    """Calls ``save(num_timesteps)`` at the start of each rollout once another ``every``
    agent-steps have passed since the last call: the weights then include every update
    so far, so a snapshot never claims steps its weights have not learned from."""

    def __init__(self, every: int, save):
        super().__init__()
        self.every, self.save, self.last = every, save, None

    def _on_training_start(self) -> None:
        self.last = self.num_timesteps

    def _on_rollout_start(self) -> None:
        if self.num_timesteps // self.every > self.last // self.every:
            self.save(self.num_timesteps)
            self.last = self.num_timesteps

    def _on_step(self) -> bool:
        return True
