"""A policy written outside flockenv, flown by ``flockenv benchmark`` as ``my_policy:make``.

    PYTHONPATH=examples/outside_policy flockenv benchmark my_policy:make --quick

``make(config, layout)`` gets the condition's ``FlockConfig`` and the observation layout
(``{field name: slice}`` of each agent's flat observation vector) and returns an object
with ``act_batch(obs) -> actions``: ``obs`` is (M, obs_dim), one row per copter; actions
are (M, dim) desired velocities divided by ``v_max``, in the copter's own frame (the one
its observation is in).  ``reset(seeds)`` is optional; the benchmark calls it before each
batch of episodes, one seed per flock (rows are flock-major).

This one is a small Reynolds-style rule: match the neighbours' mean velocity, move away
from neighbours closer than the commanded r0, turn back from walls and obstacles, and fly
at the commanded speed.  It reads nothing but its own observation.
"""

import numpy as np


class NeighbourRule:
    def __init__(self, config, layout, align=1.0, separate=1.5, wall=2.0):
        self.layout = layout
        self.K, self.D = config.n_neighbors, config.physics.dim
        self.pos_scale = config.obs.obs_pos_scale   # positions are divided by this (m)
        self.v_max = config.physics.v_max           # velocities are divided by this (m/s)
        self.align, self.separate, self.wall = align, separate, wall

    def _get(self, obs, name, *shape):
        x = obs[:, self.layout[name]].astype(np.float64)
        return x.reshape(len(obs), *shape) if shape else x

    def reset(self, seeds):
        pass   # no state between steps

    def act_batch(self, obs):
        M, K, D = len(obs), self.K, self.D
        v = self._get(obs, "own_velocity")                         # (M, D), / v_max
        speed = self._get(obs, "v_flock")                          # (M, 1), / v_max
        r0 = self._get(obs, "r0") * self.pos_scale                 # (M, 1), m
        mask = self._get(obs, "neighbor_mask") > 0.5               # (M, K)
        rel = self._get(obs, "neighbor_rel_pos", K, D) * self.pos_scale   # (M, K, D), m
        rel_v = self._get(obs, "neighbor_rel_vel", K, D)           # (M, K, D), / v_max
        heard = np.maximum(mask.sum(1, keepdims=True), 1)
        match = (rel_v * mask[..., None]).sum(1) / heard           # towards their mean velocity
        d = np.linalg.norm(rel, axis=-1)
        close = mask & (d < r0)
        push = np.where(close, (r0 - d) / np.maximum(d, 1e-6), 0.0)[..., None] * rel
        away = -push.sum(1) / r0                                   # away from close neighbours
        turn = np.zeros_like(v)
        for name in ("wall", "obstacle"):   # 0 with their masks 0 where the arena has none
            inside = self._get(obs, f"{name}_distance") * self.pos_scale     # m to the surface
            to_it = self._get(obs, name)
            near = np.clip(1.0 - inside / 15.0, 0.0, 1.0) * self._get(obs, f"{name}_mask")
            side = np.where(inside >= 0.0, 1.0, -1.0)               # -1: beyond the surface
            turn -= near * side * to_it / np.maximum(np.linalg.norm(to_it, axis=1, keepdims=True), 1e-9)
        heading = v + self.align * match
        norm = np.linalg.norm(heading, axis=1, keepdims=True)
        cruise = speed * np.where(norm > 1e-9, heading / np.maximum(norm, 1e-9), 0.0)
        a = cruise + self.separate * away + self.wall * turn * speed
        n = np.linalg.norm(a, axis=1, keepdims=True)
        return np.where(n > 1.0, a / np.maximum(n, 1e-9), a)


def make(config, layout):
    """The factory ``flockenv benchmark my_policy:make`` calls for every condition."""
    return NeighbourRule(config, layout)
