"""Reference policies that need no model: uniformly random and hovering."""

from __future__ import annotations

import numpy as np


class _BoxPolicy:
    """Shared interface: ``act(dict) -> dict`` and ``act_batch((M, obs_dim)) -> (M, dim)``."""

    name = ""

    def __init__(self, env_or_config, seed: int | None = None):
        cfg = getattr(env_or_config, "config", env_or_config)
        self.dim = cfg.physics.dim
        self.rng = np.random.default_rng(seed)

    def act(self, observations: dict) -> dict:
        agents = list(observations)
        if not agents:
            return {}
        actions = self.act_batch(np.stack([observations[a] for a in agents]))
        return {a: actions[i] for i, a in enumerate(agents)}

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
