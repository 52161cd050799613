"""A self-propelled flock of 10 in a 200 m square with a predator that hunts it.

The predator starts 60 m from the flock in a random direction and flies at
``predator_speed`` towards the nearest copter.  Copters see it (its position relative
to their own GPS fix) only within ``predator_sight``, and are penalised within
``predator_radius`` of it.  A scenario whose observation field, reward term, state,
reset and step are all its own, over the shared core.
"""

from __future__ import annotations

import math

import numpy as np

from flockenv.scenarios import flocking
from flockenv.task.spec import ObsField, RewardTerm, Task, param

NAME = "predator"

DEFAULTS = dict(flocking.DEFAULTS, max_seconds=120.0)

#: How far from the flock's centre the predator starts (m).
START_DISTANCE = 60.0


def _relative(view) -> tuple[np.ndarray, np.ndarray]:
    """(B, N, D) predator minus each agent's own measured position, and (B, N) whether
    it is within sight."""
    rel = view.task["position"][:, None, :] - view.fix_pos
    seen = np.linalg.norm(rel, axis=-1) <= view.cfg.param("predator_sight")
    return rel, seen


def _fill_vector(view, out) -> None:
    rel, seen = _relative(view)
    out[:] = np.where(seen[..., None], rel / view.cfg.obs.obs_pos_scale, 0.0)


def _fill_mask(view, out) -> None:
    out[..., 0] = _relative(view)[1]


def _distances(view) -> np.ndarray:
    """(B, N) true distance of each agent to the predator."""
    return np.linalg.norm(view.pos - view.task["position"][:, None, :], axis=-1)


def _threat(view) -> np.ndarray:
    return -np.maximum(0.0, 1.0 - _distances(view) / view.cfg.param("predator_radius"))


class PredatorTask(Task):
    """The predator's position per flock; its fields, its term and its pursuit."""

    fields = (
        ObsField("predator", "D", "predator minus own measured position / `obs_pos_scale`, "
                 "0 beyond `predator_sight`", fill=_fill_vector, when="`predator`"),
        ObsField("predator_mask", "1", "1 when the predator is within `predator_sight`",
                 fill=_fill_mask, when="`predator`"),
    )
    terms = (
        RewardTerm("predator", "w_predator", "−`w_predator` × max(0, 1 − d / "
                   "`predator_radius`), d the true distance to the predator", value=_threat),
    )
    params = {
        "w_predator": param(1.0, lo=0.0, hi=math.inf, hi_open=True,
                            doc="weight of the predator penalty"),
        "predator_speed": param(3.0, lo=0.0, hi=math.inf, hi_open=True,
                                doc="speed of the predator (m/s)"),
        "predator_radius": param(15.0, lo=0.0, lo_open=True, hi=math.inf, hi_open=True,
                                 doc="the penalty grows linearly inside this distance (m)"),
        "predator_sight": param(40.0, lo=0.0, hi=math.inf,
                                doc="copters see the predator within this distance (m)"),
    }
    metrics = ("predator_distance",)

    def init_state(self, batch_size: int, cfg) -> dict:
        self.radius = cfg.param("predator_radius")   # (what a frame draws around it)
        return {"position": np.zeros((batch_size, cfg.physics.dim))}

    def reset(self, state, flocks, rngs, view) -> None:
        D = view.pos.shape[2]
        for b, g in zip(flocks, rngs):
            direction = g.standard_normal(D)
            direction /= max(np.linalg.norm(direction), 1e-12)
            state["position"][b] = view.pos[b].mean(0) + START_DISTANCE * direction

    def step(self, state, view) -> None:
        d = np.where(view.alive, _distances(view), np.inf)
        nearest = np.argmin(d, axis=1)
        B = d.shape[0]
        gap = view.pos[np.arange(B), nearest] - state["position"]
        dist = np.linalg.norm(gap, axis=-1, keepdims=True)
        stride = view.cfg.param("predator_speed") * view.cfg.physics.dt_decision
        move = gap * np.minimum(1.0, stride / np.maximum(dist, 1e-12))
        state["position"] += np.where(np.isfinite(d.min(1))[:, None], move, 0.0)

    def draw(self, state, b) -> tuple:
        return (("threat", state["position"][b], self.radius),)

    def measure(self, view) -> dict:
        d = np.where(view.alive, _distances(view), np.inf)
        nearest = d.min(1)
        return {"predator_distance": np.where(np.isfinite(nearest), nearest, 0.0)}


TASK = PredatorTask
