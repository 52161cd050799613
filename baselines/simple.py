"""Reference policies that need no model: uniformly random and hovering."""

from __future__ import annotations

import numpy as np

from baselines.base import Policy


class _BoxPolicy(Policy):
    """Actions that ignore the observation, from the policy's own seeded generator."""

    def __init__(self, env_or_config, seed: int | None = None):
        cfg = getattr(env_or_config, "config", env_or_config)
        self.dim = cfg.physics.dim
        self.rng = np.random.default_rng(seed)

    def act_batch(self, obs: np.ndarray) -> np.ndarray:
        obs = np.asarray(obs)
        if obs.ndim != 2:
            raise ValueError(f"obs must have shape (M, obs_dim) (got {obs.shape})")
        return self._actions(len(obs))


class RandomPolicy(_BoxPolicy):
    """Actions uniform in the box [-1, 1]^dim, from its own seeded generator."""

    name = "random"

    def _actions(self, m: int) -> np.ndarray:
        return self.rng.uniform(-1.0, 1.0, (m, self.dim))


class ZeroPolicy(_BoxPolicy):
    """Desired velocity zero: every copter tries to hover."""

    name = "zero"

    def _actions(self, m: int) -> np.ndarray:
        return np.zeros((m, self.dim))
