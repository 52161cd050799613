"""The interface every policy shares."""

from __future__ import annotations

from abc import ABC, abstractmethod

import numpy as np


class Policy(ABC):
    """``act_batch((M, obs_dim)) -> (M, dim)`` actions; ``act`` is its PettingZoo form."""

    name = ""

    def reset(self, seeds) -> None:
        """Called by batched rollouts with the seed of each flock in the batch (rows of
        ``act_batch`` are then flock-major); stateless policies ignore it."""

    @abstractmethod
    def act_batch(self, obs: np.ndarray) -> np.ndarray:
        """(M, obs_dim) observations -> (M, dim) actions in [-1, 1]."""

    def act(self, observations: dict) -> dict:
        """``{agent: obs}`` -> ``{agent: action}``."""
        agents = list(observations)
        if not agents:
            return {}
        actions = self.act_batch(np.stack([observations[a] for a in agents]))
        return {a: actions[i] for i, a in enumerate(agents)}
