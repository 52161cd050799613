"""Per-agent reward terms, computed from the true states after a decision step.

The reward of an agent is the sum of the registered :class:`~flockenv.task.spec.RewardTerm`
values, each times its weight: the built-in terms (:data:`flockenv.task.terms.TERMS`,
computed together by one compiled loop) and then the scenario's own.  A copter lost
before the step earns 0 in every term.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numba
import numpy as np

from flockenv import metrics
from flockenv.config import FlockConfig, station_radius
from flockenv.jit import across_cores, record
from flockenv.scenarios import task_for
from flockenv.sim.kernels.pairs import nearest_sq
from flockenv.task.spec import FlockView, RewardTerm, Task
from flockenv.task.terms import TERMS

__all__ = ["reward_terms", "term_names", "Rewarder"]

_NAMES = tuple(t.name for t in TERMS)
# where the fused loop stores each built-in term (registry order)
_PHI, _COLLISION, _WALL, _SPEED, _TARGET, _SPACING, _FORMATION = (
    _NAMES.index(k) for k in ("phi", "collision", "wall", "speed", "target", "spacing",
                              "formation"))


@record
class Agents(NamedTuple):
    """The agents' true states after the step."""

    pos: np.ndarray     # (B, M, D) every copter's position (the first N are the agents)
    vel: np.ndarray     # (B, M, D)
    alive: np.ndarray   # (B, M) bool: not lost by the step's end
    flying: np.ndarray  # (B, N) bool: not lost before the step (a lost one earns 0)


@record
class Sensed(NamedTuple):
    """What the step measured of each agent."""

    touched: np.ndarray          # (B, M) partners touched during the step
    phi_agent: np.ndarray        # (B, N) mean alignment with its neighbours
    signed_distance: np.ndarray  # (B, N) to the flight area's edge, positive inside


@record
class Goals(NamedTuple):
    """What each flock is asked for at this step."""

    target: np.ndarray         # (B, D) the target's position (0 without a target)
    target_radius: np.ndarray  # (B,) on station within this distance of it
    v_flock: np.ndarray        # (B,) the commanded speed (0: none)
    r0: np.ndarray             # (B,) the preferred distance


@record
class Weights(NamedTuple):
    """The built-in terms' weights (:class:`flockenv.config.RewardConfig`)."""

    phi: float
    collision: float
    wall: float
    speed: float
    target: float
    spacing: float


@record
class Constants(NamedTuple):
    has_target: bool
    pos_scale: float  # obs_pos_scale: distances are rewarded in its units
    v_max: float      # speeds are rewarded in its units


@record
class Outputs(NamedTuple):
    terms: np.ndarray    # (len(TERMS), B, N) each built-in term, weighted
    reward: np.ndarray   # (B, N) their sum
    outside: np.ndarray  # (B, N) distance outside the flight area


def reward_terms(cfg: FlockConfig, task: Task | None = None) -> list[RewardTerm]:
    """The terms of ``cfg``'s reward: the built-in ones, then the task's."""
    task = task_for(cfg) if task is None else task
    return [*TERMS, *task.terms]


def term_names(cfg: FlockConfig, task: Task | None = None) -> tuple[str, ...]:
    return tuple(t.name for t in reward_terms(cfg, task))


def _weight(cfg: FlockConfig, term: RewardTerm) -> float:
    if hasattr(cfg.reward, term.weight):
        return getattr(cfg.reward, term.weight)
    return cfg.param(term.weight)


class Rewarder:
    """Rewards of B flocks of one config; ``target`` is their
    :class:`~flockenv.task.target.Target`, ``build`` (the engine's
    :class:`~flockenv.sim.kernels.Build`) picks the serial or multi-core loop at each call."""

    def __init__(self, cfg: FlockConfig, task: Task, target, build):
        self.cfg, self.task, self.target, self.build = cfg, task, target, build
        self.names = term_names(cfg, task)
        self.custom = [(t, _weight(cfg, t)) for t in task.terms]
        w = cfg.reward
        self._weights = Weights.pack(phi=w.w_phi, collision=w.w_collision, wall=w.w_wall,
                                     speed=w.w_speed, target=w.w_target, spacing=w.w_spacing)
        self._has_target = cfg.target.target_kind != "none"
        self._consts = Constants.pack(has_target=self._has_target,
                                      pos_scale=cfg.obs.obs_pos_scale, v_max=cfg.physics.v_max)
        self._radius = cfg.task.target_radius   # None: the shape's reach at each step's r0
        shaped = (cfg.task.formation in ("ring", "line") and w.w_formation != 0.0
                  and cfg.n_agents >= 2)
        self._shape = cfg.task.formation if shaped else None

    def __call__(self, st, data, signed_distance: np.ndarray, flying: np.ndarray,
                 v_flock: np.ndarray, r0: np.ndarray, view: FlockView | None = None):
        """(terms, reward, outside): each term as a (B, N) array (already weighted; 0 for
        an agent lost before the step, ``flying`` False), their sum, and each agent's
        distance outside the flight area (0 inside, and for a lost copter:
        :func:`flockenv.metrics.arena_exits`), from the simulator's
        :class:`~flockenv.sim.core.StepData` of the step, the agents' signed distances
        to the edge of the flight area (positive inside), each flock's commanded speed
        ``v_flock`` (B,) and its current preferred distance ``r0`` (B,).  ``view`` (the true
        state, for
        the task's own terms) is needed only when the task has terms."""
        B, N = signed_distance.shape
        out = np.empty((len(self.names), B, N))
        reward, outside = np.empty((B, N)), np.empty((B, N))
        tp = self.target.state(st)[0] if self._has_target else np.zeros((B, st.pos.shape[2]))
        radius = (np.full(B, self._radius) if self._radius is not None
                  else station_radius(np.asarray(r0, dtype=np.float64), self.cfg.n_agents,
                                      self.cfg.task.formation))
        _terms[self.build.par](
            Agents.pack(pos=st.pos, vel=st.vel, alive=st.alive, flying=flying),
            Sensed.pack(touched=data.touched, phi_agent=data.phi_agent,
                        signed_distance=signed_distance),
            Goals.pack(target=tp, target_radius=radius, v_flock=v_flock, r0=r0),
            self._weights, self._consts, Outputs.pack(terms=out, reward=reward, outside=outside))
        out[_FORMATION] = 0.0
        if self._shape is not None:
            out[_FORMATION] = self._formation(st.pos[:, :N], flying, r0)
            reward += out[_FORMATION]
        for k, (term, w) in enumerate(self.custom, start=len(TERMS)):
            out[k] = np.where(flying, w * term.value(view), 0.0)
            reward += out[k]
        return dict(zip(self.names, out)), reward, outside

    def _formation(self, x, flying, r0):
        """The formation term (B, N): each flying copter's distance from the ring or the
        line, weighted, over ``obs_pos_scale``."""
        if self._shape == "ring":
            ring = metrics.ring_formation_radius(np.asarray(r0, dtype=np.float64),
                                                 self.cfg.n_agents)
            error = np.abs(metrics.ring_offsets(x, ring, mask=flying))
        else:
            error = metrics.line_offsets(x, mask=flying)
        return np.where(flying, -self.cfg.reward.w_formation * error / self.cfg.obs.obs_pos_scale,
                        0.0)


@across_cores
def _terms(agents, sensed, goals, weights, consts, outputs):
    """The built-in terms (:data:`flockenv.task.terms.TERMS`), per agent, into
    ``outputs.terms`` (terms, B, N), their sum into ``outputs.reward`` (B, N) and the
    distance outside the flight area into ``outputs.outside`` (B, N); the formation term's
    row is written after it.  The spacing term's closest-neighbour search (all pairs of a
    flock) runs only when its weight is not 0.  The arguments are the records
    :class:`Agents`, :class:`Sensed`, :class:`Goals`, :class:`Weights`, :class:`Constants`
    and :class:`Outputs`."""
    agents, sensed, goals = Agents(*agents), Sensed(*sensed), Goals(*goals)
    w, c, o = Weights(*weights), Constants(*consts), Outputs(*outputs)
    # (a loop across cores reads no record: :mod:`flockenv.sim.kernels.parts`)
    pos, vel, alive, flying = agents.pos, agents.vel, agents.alive, agents.flying
    touched, phi_agent, sd = sensed.touched, sensed.phi_agent, sensed.signed_distance
    target, target_radius, v_flock, r0 = goals.target, goals.target_radius, goals.v_flock, goals.r0
    w_phi, w_collision, w_wall, w_speed, w_target, w_spacing = (
        w.phi, w.collision, w.wall, w.speed, w.target, w.spacing)
    has_target, pos_scale, v_max = c.has_target, c.pos_scale, c.v_max
    out, reward, outside = o.terms, o.reward, o.outside
    B, N = reward.shape
    D = pos.shape[2]
    for b in numba.prange(B):
        for i in range(N):
            s2 = 0.0
            d2 = 0.0
            for k in range(D):
                s2 += vel[b, i, k] * vel[b, i, k]
                diff = pos[b, i, k] - target[b, k]
                d2 += diff * diff
            outside[b, i] = max(0.0, -sd[b, i]) if alive[b, i] else 0.0
            keep = 1.0 if flying[b, i] else 0.0
            phi = w_phi * phi_agent[b, i] * keep
            collision = -w_collision * touched[b, i] * keep
            wall = -w_wall * outside[b, i] / pos_scale * keep
            speed = (-w_speed * abs(math.sqrt(s2) - v_flock[b]) / v_max
                     if v_flock[b] > 0.0 else 0.0) * keep
            tracking = (-w_target * max(0.0, math.sqrt(d2) - target_radius[b]) / pos_scale
                        if has_target else 0.0) * keep
            spacing = 0.0
            if w_spacing != 0.0 and keep != 0.0:
                near2 = nearest_sq(pos, b, i, alive, N)
                if near2 < math.inf:
                    spacing = -w_spacing * abs(math.sqrt(near2) - r0[b]) / r0[b]
            out[_PHI, b, i] = phi
            out[_COLLISION, b, i] = collision
            out[_WALL, b, i] = wall
            out[_SPEED, b, i] = speed
            out[_TARGET, b, i] = tracking
            out[_SPACING, b, i] = spacing
            reward[b, i] = 0.0 + phi + collision + wall + speed + tracking + spacing  # (as a sum)
