"""A self-propelled flock of 10 in a 200 m square crossed by a moving round obstacle.

A disk of radius ``obstacle_radius`` starts 60 m from the flock's centre in a random
direction and flies straight at ``obstacle_speed``, in a direction drawn per episode,
bouncing off the walls.  It is a world entity of the task: every copter sees it as it
sees the arena's fixed obstacles (the observation's ``obstacle`` fields, from its own GPS
fix), inside it is outside the flight area (the wall term, the metrics, the scores), and
the renderer draws it.  The task's state, reset, step and obstacle are its own, over the
shared core.
"""

from __future__ import annotations

import math

import numpy as np

from flockenv.scenarios import flocking
from flockenv.task.spec import Task, param

NAME = "moving-obstacle"

DEFAULTS = dict(flocking.DEFAULTS, max_seconds=120.0)

#: How far from the flock's centre the obstacle starts (m).
START_DISTANCE = 60.0


class MovingObstacleTask(Task):
    """One round obstacle per flock: its centre and velocity; it moves and bounces."""

    owns_obstacles = True
    params = {
        "obstacle_radius": param(10.0, lo=0.0, lo_open=True, hi=1e4,
                                 doc="radius of the moving obstacle (m)"),
        "obstacle_speed": param(2.0, lo=0.0, hi=1e3, doc="its speed (m/s)"),
    }

    def init_state(self, batch_size: int, cfg) -> dict:
        D = cfg.physics.dim
        self.radii = np.array([cfg.param("obstacle_radius")])
        self.half = cfg.arena.arena_size / 2   # (the square's half side; its centre is 0)
        self.center = np.asarray(cfg.center, dtype=np.float64)[:D]
        return {"position": np.zeros((batch_size, D)), "velocity": np.zeros((batch_size, D))}

    def reset(self, state, flocks, rngs, view) -> None:
        D = view.pos.shape[2]
        speed = view.cfg.param("obstacle_speed")
        for b, g in zip(flocks, rngs):
            start, heading = g.standard_normal(D), g.standard_normal(D)
            start /= max(np.linalg.norm(start), 1e-12)
            heading /= max(np.linalg.norm(heading), 1e-12)
            state["position"][b] = np.clip(view.pos[b].mean(0) + START_DISTANCE * start,
                                           self.center - self.half, self.center + self.half)
            state["velocity"][b] = speed * heading

    def step(self, state, view) -> None:
        p = state["position"] + state["velocity"] * view.cfg.physics.dt_decision
        lo, hi = self.center - self.half, self.center + self.half
        off = (p < lo) | (p > hi)                           # bounce off the walls
        state["velocity"] = np.where(off, -state["velocity"], state["velocity"])
        state["position"] = np.clip(p, lo, hi)

    def obstacles(self, state):
        return state["position"][:, None, :], self.radii


TASK = MovingObstacleTask
