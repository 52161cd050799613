"""Training callbacks: a progress bar with time left, flock metrics in the logs, and
snapshots of the run (``checkpoints/policy_<STEPS>_steps.npz``)."""

from __future__ import annotations

import numpy as np
from stable_baselines3.common.callbacks import BaseCallback


class ProgressBarCallback(BaseCallback):
    """Bar over agent-steps, with rate and time left once the first steps are timed.

    ``total`` is what ``learn`` will train: whole rollouts
    (:func:`~flockenv.training.common.whole_rollouts`), not the steps asked for; the bar
    counts every step trained."""

    def __init__(self, total: int, disable: bool = False):
        super().__init__()
        self.total, self.disable, self.bar = total, disable, None

    def _on_training_start(self) -> None:
        from flockenv.progress import Bar

        self.bar = Bar(total=self.total, unit=" steps", unit_scale=True, desc="train",
                        disable=self.disable, mininterval=1.0)

    def _on_step(self) -> bool:
        self.bar.update(self.training_env.num_envs)   # one agent-step per copter slot
        return True

    def _on_training_end(self) -> None:
        self.bar.close()


class FlockMetricsCallback(BaseCallback):
    """Logs the mean of each finished flock's episode summary (Φ, collisions, ...)."""

    KEYS = ("phi_mean", "collision_events", "collision_ratio", "nn_mean", "outside_fraction",
            "mean_speed")

    def __init__(self):
        super().__init__()
        self.buffer: dict[str, list] = {k: [] for k in self.KEYS}

    def _on_step(self) -> bool:
        seen = set()
        for info in self.locals.get("infos", ()):
            # every slot of a flock carries the same summary object: one summary per flock
            # (flocks of a mixture differ in size, so slots cannot be grouped by number)
            if "flock" in info and id(info["flock"]) not in seen:
                seen.add(id(info["flock"]))
                for k in self.KEYS:
                    self.buffer[k].append(info["flock"][k])
        return True

    def _on_rollout_end(self) -> None:
        if self.buffer["phi_mean"]:
            for k, v in self.buffer.items():
                self.logger.record(f"flock/{k}", float(np.mean(v)))
            self.buffer = {k: [] for k in self.KEYS}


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
