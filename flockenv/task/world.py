"""The free flight area of a batch of flocks: the arena's, less the task's own obstacles.

A task that owns moving round obstacles (:attr:`Task.owns_obstacles`, :meth:`Task.obstacles`)
makes them part of the world every component reads through one object: the observation's
built-in obstacle fields (so every policy, the analytic laws included, sees them as it sees
the arena's fixed obstacles), the reward's and the metrics' distance outside the flight area,
and the whole-task scores.  :class:`FlightArea` has the :class:`~flockenv.geometry.Arena`
methods those read, with each flock's obstacles as they are now.
"""

from __future__ import annotations

import numpy as np

from flockenv.geometry import _unit

__all__ = ["FlightArea", "nearest_disk"]


def nearest_disk(p: np.ndarray, centers: np.ndarray, radii: np.ndarray):
    """Signed distance of each point to the nearest of its flock's disks (positive outside
    all) and the vector to that disk's surface, as :meth:`~flockenv.geometry.Arena.obstacles`
    gives them: ``p`` (B, N, D), ``centers`` (B, M, D), ``radii`` (M,) -> (B, N), (B, N, D)."""
    d = p[:, :, None, :] - centers[:, None, :, :]                  # (B, N, M, D)
    r = np.sqrt(np.sum(d * d, axis=-1))
    sd = r - np.asarray(radii, dtype=np.float64)
    j = np.argmin(sd, axis=-1)[..., None]
    vec = -_unit(d, r) * sd[..., None]
    return (np.take_along_axis(sd, j, axis=-1)[..., 0],
            np.take_along_axis(vec, j[..., None], axis=-2)[..., 0, :])


def _nearer(a, b):
    """Elementwise the smaller signed distance of ``a`` and ``b`` (each ``(sd, vec)``) with
    its vector."""
    use_b = b[0] < a[0]
    return np.where(use_b, b[0], a[0]), np.where(use_b[..., None], b[1], a[1])


class FlightArea:
    """The arena of ``arena`` (walls and fixed obstacles) with ``task``'s obstacles of the
    task state ``state()`` returns (the engine's current episode), for points (B, N, D)."""

    def __init__(self, arena, task, state):
        self.arena, self.task, self._state = arena, task, state
        self.shape = arena.shape
        self.has_obstacles = True

    def moving(self, p):
        """``(sd, vec)`` of the task's obstacles now (see :func:`nearest_disk`)."""
        centers, radii = self.task.obstacles(self._state())
        return nearest_disk(np.asarray(p, dtype=np.float64), centers, radii)

    def wall(self, p, par: int = 0):
        return self.arena.wall(p, par)

    def obstacles(self, p):
        """Signed distance to the nearest obstacle, fixed or the task's, and the vector."""
        return _nearer(self.arena.obstacles(p), self.moving(p))

    def signed_distance(self, p, par: int = 0):
        """Signed distance of the free flight area (positive = allowed) and vector."""
        return _nearer(self.arena.signed_distance(p, par), self.moving(p))

    def outside(self, p):
        """``(is_outside, distance)``, as :meth:`flockenv.geometry.Arena.outside`."""
        sd, _ = self.signed_distance(p)
        return sd < 0.0, np.maximum(0.0, -sd)
