"""The episode's frame: observations and actions turned by an angle drawn for each episode.

With ``obs_frame="episode"`` every vector an agent observes (its velocity, the target, the
wall, its neighbours' relative positions and velocities, ...) is expressed in a frame
turned by an angle drawn at the start of each episode (about the vertical axis: the first
two coordinates; a 1-D flock's frame is flipped or not), and its action is turned back.
Nothing an agent observes is an absolute position, so turning the frame is the same as
turning and moving the whole world (arena, obstacles, waypoints, start) under the flock:
a route learned in world coordinates is of no use, only what the neighbours do is.
"""

from __future__ import annotations

import numpy as np

__all__ = ["draw_frames", "to_frame", "to_world"]


def draw_frames(gens: list, dim: int) -> np.ndarray:
    """(len(gens), D, D) rotations, one per generator: columns are the frame's axes in the
    world, so a world vector ``v`` is ``v @ R`` in the frame and a frame vector ``a`` is
    ``a @ R.T`` in the world."""
    out = np.tile(np.eye(dim), (len(gens), 1, 1))
    for R, g in zip(out, gens):
        if dim == 1:
            R[0, 0] = 1.0 if g.random() < 0.5 else -1.0
            continue
        angle = g.uniform(0.0, 2.0 * np.pi)
        c, s = np.cos(angle), np.sin(angle)
        R[:2, :2] = ((c, -s), (s, c))
    return out


def to_frame(x: np.ndarray, frames: np.ndarray) -> np.ndarray:
    """``x`` (B, N, k * D) of world D-vectors, in each flock's frame."""
    B, N, width = x.shape
    D = frames.shape[-1]
    v = x.reshape(B, N, width // D, D)
    return np.einsum("bnkd,bde->bnke", v, frames).reshape(B, N, width)


def to_world(a: np.ndarray, frames: np.ndarray) -> np.ndarray:
    """Actions ``a`` (B, N, D) given in each flock's frame, in the world."""
    return np.einsum("bne,bde->bnd", a, frames)
