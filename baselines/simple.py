"""Reference policies that need no model: uniformly random and hovering."""

from __future__ import annotations

import numpy as np

from flockenv.baselines.base import Policy


class _BoxPolicy(Policy):
    """Actions that ignore the observation, from the policy's own seeded generator."""

    def __init__(self, env_or_config, seed: int | None = None):
        cfg = getattr(env_or_config, "config", env_or_config)
        self.dim = cfg.physics.dim
        self.seed = seed
        self.rng = np.random.default_rng(seed)

    def act_batch(self, obs: np.ndarray) -> np.ndarray:
        obs = np.asarray(obs)
        if obs.ndim != 2:
            raise ValueError(f"obs must have shape (M, obs_dim) (got {obs.shape})")
        return self._actions(len(obs))


class RandomPolicy(_BoxPolicy):
    """Actions uniform in the box [-1, 1]^dim, from its own seeded generator.

    In a batched rollout (after ``reset(seeds)``) each flock draws from its own
    generator, seeded by the policy's seed and the flock's, so a flock's actions do
    not depend on the batch it flies in.
    """

    name = "random"
    _flocks: list = []

    def reset(self, seeds) -> None:
        base = [] if self.seed is None else [int(self.seed)]
        self._flocks = [np.random.default_rng([*base, int(s)]) for s in seeds]

    def _actions(self, m: int) -> np.ndarray:
        if self._flocks and m % len(self._flocks) == 0:
            n = m // len(self._flocks)
            return np.concatenate([g.uniform(-1.0, 1.0, (n, self.dim)) for g in self._flocks])
        return self.rng.uniform(-1.0, 1.0, (m, self.dim))


class ZeroPolicy(_BoxPolicy):
    """Desired velocity zero: every copter tries to hover."""

    name = "zero"

    def _actions(self, m: int) -> np.ndarray:
        return np.zeros((m, self.dim))
