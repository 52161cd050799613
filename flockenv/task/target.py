"""What the flock tracks: nothing (the arena centre), a static point, a point moving along
a pre-loaded waypoint path, or a leader copter (the last copter of the simulator)."""

from __future__ import annotations

import numpy as np

__all__ = ["Target"]


class Target:
    """The true position and velocity of the target of ``batch_size`` flocks of ``cfg``."""

    def __init__(self, cfg, batch_size: int):
        self.kind = cfg.target.target_kind
        self.n_agents = cfg.n_agents
        self.dt = cfg.physics.dt_physics
        self.path = cfg.make_path()
        D = cfg.physics.dim
        fixed = cfg.target_position if self.kind == "point" else cfg.center
        # read-only views: a fixed point, not moving
        self._static = tuple(np.broadcast_to(np.asarray(a, float), (batch_size, D))
                             for a in (fixed, np.zeros(D)))

    def state(self, st) -> tuple[np.ndarray, np.ndarray]:
        """(B, D) true position and velocity in state ``st`` (arena centre if nothing)."""
        if self.kind == "leader":
            return st.pos[:, self.n_agents], st.vel[:, self.n_agents]
        if self.kind == "path":
            t = st.tick * self.dt
            return self.path.position(t), self.path.velocity(t)
        return self._static
