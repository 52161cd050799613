"""The heading frame: a policy that sees and acts in the frame of its own velocity.

Every vector of a copter's observation (its velocity, the target, the wall, the obstacle,
its neighbours' relative positions and velocities, a scenario's vector fields) is turned
into the frame whose first axis is the copter's own measured velocity (about the vertical
axis: the first two coordinates; in 1-D the axis is flipped to point along it), the
network acts in that frame, and its action is turned back.  A policy behind it is
rotation-equivariant by construction: turn the frame a copter observes in by any angle
and its action turns with it, so it has no preferred direction of its own, and a flock
of such copters sharing one frame (the benchmark's world-frame controls) gets no order
from a common bias, only from the radio.  A copter whose measured velocity is 0 keeps the
frame it observes in.

:class:`HeadingFrame` is the transform (numpy, (M, width) rows); :class:`HeadingFrameVecEnv`
puts it between a VecEnv and the learner, so that the learner's observations and actions
are heading-frame ones, as the loaded policy's are (:mod:`flockenv.training.policy`).
"""

from __future__ import annotations

import numpy as np
from stable_baselines3.common.vec_env.base_vec_env import VecEnvWrapper

__all__ = ["FRAMES", "HeadingFrame", "HeadingFrameVecEnv", "vector_fields"]

#: ``TrainArgs.policy_frame``: ``observed`` (as the env gives it) or ``heading``.
FRAMES = ("observed", "heading")
#: Below this measured speed (in units of v_max) a copter keeps the observed frame.
MIN_SPEED = 1e-6


def vector_fields(config) -> tuple:
    """The names of ``config``'s observation fields that hold D-vectors."""
    from flockenv.observation import obs_fields

    return tuple(f.name for f in obs_fields(config) if f.vector)


class HeadingFrame:
    """Observations of ``layout`` (``{field: slice}``) into each copter's heading frame
    and actions back; ``vectors``: the names of the fields made of ``dim``-vectors;
    ``velocity``: the field that gives the heading."""

    def __init__(self, layout: dict, vectors, dim: int, velocity: str = "own_velocity"):
        if velocity not in layout:
            raise ValueError(f"the heading frame needs the observation field {velocity!r}")
        bad = [n for n in vectors if n in layout and (layout[n].stop - layout[n].start) % dim]
        if bad:
            raise ValueError(f"vector fields {bad} are not made of {dim}-vectors")
        self.dim, self.velocity = int(dim), layout[velocity]
        self.slices = [layout[n] for n in layout if n in set(vectors)]
        self.width = next(reversed(layout.values())).stop

    def rotations(self, obs: np.ndarray) -> np.ndarray:
        """(M, D, D): columns are each copter's heading-frame axes in its observed frame."""
        M, D = len(obs), self.dim
        R = np.tile(np.eye(D, dtype=np.float64), (M, 1, 1))
        v = np.asarray(obs[:, self.velocity], dtype=np.float64)
        if D == 1:
            R[:, 0, 0] = np.where(v[:, 0] < 0, -1.0, 1.0)
            return R
        speed = np.hypot(v[:, 0], v[:, 1])
        moving = speed > MIN_SPEED
        c = np.where(moving, v[:, 0] / np.where(moving, speed, 1.0), 1.0)
        s = np.where(moving, v[:, 1] / np.where(moving, speed, 1.0), 0.0)
        R[:, 0, 0], R[:, 0, 1], R[:, 1, 0], R[:, 1, 1] = c, -s, s, c
        return R

    def observe(self, obs: np.ndarray):
        """(observations in the heading frame (float32), the rotations)."""
        obs = np.asarray(obs)
        if obs.ndim != 2 or obs.shape[1] != self.width:
            raise ValueError(f"obs must have shape (M, {self.width}) (got {obs.shape})")
        R = self.rotations(obs)
        out = np.array(obs, dtype=np.float32)
        M, D = len(obs), self.dim
        turn = R.astype(np.float32)[:, None]                       # (M, 1, D, D)
        for sl in self.slices:      # each field turned in place, as a view of (M, k, D)
            v = out[:, sl].reshape(M, -1, D)
            if D == 1:
                v *= turn[..., 0, :]
                continue
            x, y = v[..., 0].copy(), v[..., 1].copy()   # (about the vertical: z stays)
            v[..., 0] = x * turn[..., 0, 0] + y * turn[..., 1, 0]
            v[..., 1] = x * turn[..., 0, 1] + y * turn[..., 1, 1]
        return out, R

    @staticmethod
    def act(actions: np.ndarray, R: np.ndarray) -> np.ndarray:
        """Heading-frame ``actions`` (M, D) in the observed frame, their norm capped at 1
        (what the env does with any action)."""
        a = np.einsum("me,mde->md", np.asarray(actions, dtype=np.float64), R)
        norm = np.linalg.norm(a, axis=1, keepdims=True)
        return a / np.maximum(norm, 1.0)


class HeadingFrameVecEnv(VecEnvWrapper):
    """A VecEnv seen through :class:`HeadingFrame`: observations (and terminal
    observations) in each slot's heading frame, actions taken in it."""

    def __init__(self, venv, frame: HeadingFrame):
        super().__init__(venv)
        self.frame, self._R = frame, None

    def reset(self):
        obs, self._R = self.frame.observe(self.venv.reset())
        return obs

    def step_async(self, actions):
        if self._R is None:
            raise RuntimeError("step() called before reset(); call reset() first")
        a = np.asarray(actions, dtype=np.float64).reshape(len(self._R), self.frame.dim)
        self.venv.step_async(self.frame.act(a, self._R))

    def step_wait(self):
        obs, rewards, dones, infos = self.venv.step_wait()
        obs, self._R = self.frame.observe(obs)
        ended = [i for i, x in enumerate(infos) if "terminal_observation" in x]
        if ended:  # (all in one call: a flock's copters end their episodes together)
            last = self.frame.observe(np.stack([infos[i]["terminal_observation"] for i in ended]))[0]
            infos = list(infos)
            for i, o in zip(ended, last):
                infos[i] = dict(infos[i], terminal_observation=o)
        return obs, rewards, dones, infos
