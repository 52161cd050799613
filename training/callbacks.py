"""Training callbacks: a progress bar with time left, and flock metrics in the logs."""

from __future__ import annotations

import numpy as np
from stable_baselines3.common.callbacks import BaseCallback


class ProgressBarCallback(BaseCallback):
    """tqdm bar over agent-steps, with rate and estimated time left."""

    def __init__(self, total: int, disable: bool = False):
        super().__init__()
        self.total, self.disable, self.bar = total, disable, None

    def _on_training_start(self) -> None:
        from tqdm import tqdm

        self.bar = tqdm(total=self.total, unit=" steps", unit_scale=True, desc="train",
                        disable=self.disable, mininterval=1.0)

    def _on_step(self) -> bool:
        self.bar.update(self.training_env.num_envs)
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
        n_agents = self.training_env.get_attr("n_agents")[0]
        seen = set()
        for i, info in enumerate(self.locals.get("infos", ())):
            if "flock" in info and i // n_agents not in seen:  # one summary per flock
                seen.add(i // n_agents)
                for k in self.KEYS:
                    self.buffer[k].append(info["flock"][k])
        return True

    def _on_rollout_end(self) -> None:
        if self.buffer["phi_mean"]:
            for k, v in self.buffer.items():
                self.logger.record(f"flock/{k}", float(np.mean(v)))
            self.buffer = {k: [] for k in self.KEYS}
