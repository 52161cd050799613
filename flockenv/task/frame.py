"""The episode's frames: observations and actions turned by angles drawn for each episode.

With ``obs_frame="episode"`` every vector an agent observes (its velocity, the target, the
wall, its neighbours' relative positions and velocities, ...) is expressed in a frame
turned by an angle drawn at the start of each episode for the whole flock; with
``obs_frame="agent"`` each agent has a frame of its own (as if each copter's compass
were off by its own random angle).  The turn is about the vertical axis (the first two
coordinates; a 1-D frame is flipped or not), and each agent's action is turned back.
Nothing an agent observes is an absolute position, so turning its frame is the same as
turning and moving the whole world (arena, obstacles, waypoints, start) under it: a route
learned in world coordinates is of no use.  With a frame per agent, agents that do not
use their neighbours do not even share a direction: order can only come from the radio.
"""

from __future__ import annotations

import numpy as np

__all__ = ["draw_frames", "to_frame", "to_world"]


def draw_frames(gens: list, dim: int, n_agents: int, per_agent: bool) -> np.ndarray:
    """(len(gens), N, D, D) rotations, one per agent (the same for a flock unless
    ``per_agent``): columns are the frame's axes in the world, so a world vector ``v`` is
    ``v @ R`` in the frame and a frame vector ``a`` is ``a @ R.T`` in the world."""
    k = n_agents if per_agent else 1
    out = np.tile(np.eye(dim), (len(gens), k, 1, 1))
    for flock, g in zip(out, gens):
        if dim == 1:
            flock[:, 0, 0] = np.where(g.random(k) < 0.5, 1.0, -1.0)
            continue
        angle = g.uniform(0.0, 2.0 * np.pi, k)
        c, s = np.cos(angle), np.sin(angle)
        flock[:, 0, 0], flock[:, 0, 1], flock[:, 1, 0], flock[:, 1, 1] = c, -s, s, c
    return np.broadcast_to(out, (len(gens), n_agents, dim, dim)).copy()


def to_frame(x: np.ndarray, frames: np.ndarray) -> np.ndarray:
    """``x`` (B, N, k * D) of world D-vectors, in each agent's frame (``frames`` (B, N, D, D))."""
    B, N, width = x.shape
    D = frames.shape[-1]
    v = x.reshape(B, N, width // D, D)
    return np.einsum("bnkd,bnde->bnke", v, frames).reshape(B, N, width)


def to_world(a: np.ndarray, frames: np.ndarray) -> np.ndarray:
    """Actions ``a`` (B, N, D) given in each agent's frame, in the world."""
    return np.einsum("bne,bnde->bnd", a, frames)
