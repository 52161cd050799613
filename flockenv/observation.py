"""What an agent sees: its own GPS fix, its target, the arena, and delayed neighbour messages.

Nothing here reads the true state: an observation is built from each agent's own
(held, noisy) GPS fix and from the latest radio messages it has received.  All vectors
are in the world frame.  The fields, their sizes and what each holds are the registered
:class:`~flockenv.task.spec.ObsField` objects (:data:`flockenv.task.fields.FIELDS`, then
the scenario's own); :func:`obs_layout` and the documentation's tables are derived from
them.  Neighbour slots are sorted nearest first (by the measured distance) and hold
every copter whose latest message is younger than ``comm_timeout``; they are stored
field-major: ``obs[layout["neighbor_rel_pos"]].reshape(K, D)``.
"""

from __future__ import annotations

from typing import NamedTuple

import numba
import numpy as np

from flockenv.config import FORMATIONS, FlockConfig
from flockenv.jit import across_cores, record
from flockenv.scenarios import task_for
from flockenv.sim import kernels
from flockenv.task.fields import FIELDS, OBSTACLE_FIELDS
from flockenv.task.frame import to_frame
from flockenv.task.spec import Episode, ObsField, SensorView, Task, size_of

__all__ = ["obs_layout", "obs_fields", "Observer"]


@record
class Own(NamedTuple):
    """What the agent's own fields are built from."""

    pos: np.ndarray              # (B, N, D) the agents' GPS fixes
    vel: np.ndarray              # (B, N, D)
    target: np.ndarray           # (B, D) the target's position
    target_velocity: np.ndarray  # (B, D)
    wall_distance: np.ndarray    # (B, N) signed distance to the arena's wall (inside: > 0)
    wall: np.ndarray             # (B, N, D) the vector to it


@record
class OwnAt(NamedTuple):
    """Where in the observation the own fields start (-1: not written by the loop)."""

    velocity: int
    target: int
    target_velocity: int
    wall: int
    wall_distance: int
    pos_scale: float  # obs_pos_scale: positions are observed in its units
    vel_scale: float  # v_max: velocities in its units


def obs_fields(cfg: FlockConfig, task: Task | None = None) -> list[ObsField]:
    """The fields ``cfg`` enables, in layout order: the built-in ones, then the task's."""
    task = task_for(cfg) if task is None else task
    return [f for f in (*FIELDS, *task.fields)
            if f.enabled(cfg) or (f.name in OBSTACLE_FIELDS and task.owns_obstacles)]


def obs_layout(cfg: FlockConfig, task: Task | None = None) -> dict[str, slice]:
    """Field name -> slice of the flat observation vector, in order."""
    layout, start = {}, 0
    for f in obs_fields(cfg, task):
        n = size_of(f.size, cfg)
        layout[f.name] = slice(start, start + n)
        start += n
    return layout


class Observer:
    """The (B, N, obs_dim) float32 observations of B flocks of one config.

    ``target`` is the flocks' :class:`~flockenv.task.target.Target`, ``arena`` their
    :class:`~flockenv.geometry.Arena` (or :class:`~flockenv.task.world.FlightArea`, with the
    task's own obstacles); ``build`` (a :class:`~flockenv.sim.kernels.Build`, the
    engine's one) is the build of the compiled loops it calls, read at each call.
    """

    def __init__(self, cfg: FlockConfig, task: Task, arena, target, build):
        self.cfg, self.task, self.arena, self.target = cfg, task, arena, target
        self.build = build
        self.fields = obs_fields(cfg, task)
        self.layout = obs_layout(cfg, task)
        self.size = next(reversed(self.layout.values())).stop
        self.custom = [f for f in self.fields if f.fill is not None]
        self.vectors = [self.layout[f.name] for f in self.fields if f.vector]
        self.N, self.K = cfg.n_agents, cfg.n_neighbors
        self.contract = cfg.obs.obs_contract
        self.has_target = cfg.target.target_kind != "none"
        self.has_wall = cfg.arena.arena_shape != "none"
        self.has_obstacles = bool(cfg.arena.obstacle_circles or cfg.arena.obstacle_polygons
                                  or task.owns_obstacles)
        formation = cfg.task.formation
        self._formation = np.array([float(f == formation) for f in FORMATIONS])
        self._v_rot = cfg.task.v_rot / cfg.physics.v_max if formation == "ring" else 0.0
        start = {k: v.start for k, v in self.layout.items()}
        # where _own_fields writes each of its fields (-1: not written there)
        leader = cfg.target.target_kind == "leader"  # (its target comes from messages)
        self._own_at = OwnAt.pack(
            velocity=start["own_velocity"], target=-1 if leader else start["target"],
            target_velocity=-1 if leader else start["target_velocity"],
            wall=start.get("wall", -1), wall_distance=start.get("wall_distance", -1),
            pos_scale=cfg.obs.obs_pos_scale, vel_scale=cfg.physics.v_max)
        if self.K > 0:  # what neighbor_slots writes where
            self._slots = kernels.Slots.pack(
                n_agents=self.N, slots=self.K, timeout=cfg.radio.timeout,
                pos_scale=cfg.obs.obs_pos_scale, vel_scale=cfg.physics.v_max,
                age_scale=cfg.obs.obs_age_scale, pos_at=start["neighbor_rel_pos"],
                vel_at=start["neighbor_rel_vel"], age_at=start["neighbor_age"],
                mask_at=start["neighbor_mask"])

    def __call__(self, st, episode: Episode, out: np.ndarray | None = None) -> np.ndarray:
        """The observations of state ``st`` in ``episode`` (into ``out``, if given: each of
        its entries is written)."""
        c, layout, N, K = self.cfg, self.layout, self.N, self.K
        B = st.pos.shape[0]
        ps, vs = c.obs.obs_pos_scale, c.physics.v_max
        t = st.tick * c.physics.dt_physics
        own_p, own_v = st.fix_pos[:, :N], st.fix_vel[:, :N]
        if out is None:
            out = np.empty((B, N, self.size), dtype=np.float32)

        leader = self.target.kind == "leader"
        if leader:  # the target is known only from the leader's messages
            tp, tv, tt = kernels.leader_messages(st.messages, N, N)
            known = tt > -np.inf                                              # (B, N)
            out[..., layout["target"]] = np.where(known[..., None], (tp - own_p) / ps, 0.0)
            out[..., layout["target_velocity"]] = np.where(known[..., None], tv / vs, 0.0)
            out[..., layout["target_mask"]] = known[..., None]
            tp = tv = np.zeros((B, own_p.shape[2]))
        else:
            tp, tv = self.target.state(st)  # static point, arena centre or pre-loaded path
        has_wall = "wall" in layout
        par = self.build.par
        sd, vec = self.arena.wall(own_p, par) if has_wall else (own_p[..., 0], own_p)
        _own_fields[par](out, Own.pack(pos=own_p, vel=own_v, target=tp, target_velocity=tv,
                                       wall_distance=sd, wall=vec), self._own_at)
        if self.contract:  # what this config lacks is 0, with its mask 0
            if not self.has_target:
                out[..., layout["target"]] = 0.0
                out[..., layout["target_velocity"]] = 0.0
            if not leader:
                out[..., layout["target_mask"]] = float(self.has_target)
            if not self.has_wall:
                out[..., layout["wall"]] = 0.0
                out[..., layout["wall_distance"]] = 0.0
            out[..., layout["wall_mask"]] = float(self.has_wall)
            out[..., layout["obstacle_mask"]] = float(self.has_obstacles)
        if "obstacle" in layout:
            if self.has_obstacles:
                sd, vec = self.arena.obstacles(own_p)
                out[..., layout["obstacle"]] = vec / ps
                out[..., layout["obstacle_distance"]] = sd[..., None] / ps
            else:
                out[..., layout["obstacle"]] = 0.0
                out[..., layout["obstacle_distance"]] = 0.0
        if "r0" in layout:
            r0 = c.task.r0_now(t, episode.r0)
            out[..., layout["r0"]] = r0[:, None, None] / ps
        if "v_flock" in layout:
            out[..., layout["v_flock"]] = episode.v_flock[:, None, None] / vs
        if "formation" in layout:
            out[..., layout["formation"]] = self._formation
            out[..., layout["v_rot"]] = self._v_rot
        if K > 0:
            self.build.loops.neighbor_slots(out, st.messages, own_p, own_v, t, self._slots,
                                            self.build.split)
        if self.custom:
            view = SensorView(cfg=c, time=t, fix_pos=own_p, fix_vel=own_v,
                              alive=st.alive[:, :N], task=episode.task)
            for f in self.custom:
                f.fill(view, out[..., layout[f.name]])
        if episode.frames is not None:
            for sl in self.vectors:
                out[..., sl] = to_frame(out[..., sl], episode.frames)
        if not st.faultless and not st.alive.all():  # a lost copter observes nothing:
            # its rows are zero
            out *= st.alive[:, :N, None]
        return out


@across_cores
def _own_fields(out, own, at):
    """The agent's own fields (group ``own``) of every observation, into ``out``, from the
    :class:`Own` record ``own``, each where the :class:`OwnAt` record ``at`` says: its
    velocity, the target's (B, D) position and velocity, and the wall's vector and distance."""
    own, at = Own(*own), OwnAt(*at)
    # (a loop across cores reads no record: :mod:`flockenv.sim.kernels.parts`)
    own_p, own_v, target, target_v, sd, vec = (own.pos, own.vel, own.target,
                                                own.target_velocity, own.wall_distance, own.wall)
    off_v, off_target, off_target_v, off_wall, off_wall_d = (
        at.velocity, at.target, at.target_velocity, at.wall, at.wall_distance)
    pos_scale, vel_scale = at.pos_scale, at.vel_scale
    B, N, D = own_p.shape
    for b in numba.prange(B):
        for i in range(N):
            for k in range(D):
                out[b, i, off_v + k] = own_v[b, i, k] / vel_scale
                if off_target >= 0:
                    out[b, i, off_target + k] = (target[b, k] - own_p[b, i, k]) / pos_scale
                    out[b, i, off_target_v + k] = target_v[b, k] / vel_scale
                if off_wall >= 0:
                    out[b, i, off_wall + k] = vec[b, i, k] / pos_scale
            if off_wall_d >= 0:
                out[b, i, off_wall_d] = sd[b, i] / pos_scale
