"""The optimized flocking law of Vásárhelyi et al. (2018), as a policy.

Vásárhelyi, Virágh, Somorjai, Nepusz, Eiben, Vicsek, "Optimized flocking of autonomous
drones in confined environments", Science Robotics 3, eaat3536 (2018).  Each agent
computes its desired velocity from its own observation only (its measured velocity, the
delayed messages of its neighbours, the nearest wall and obstacle point, the commanded
speed when observed) and the speed cap ``v_max`` of its copter.  It never reads the
simulator's true state.

Terms, in SI units (m, s), with ``x_ij = x_j - x_i`` and ``v_ij = v_j - v_i`` from a
neighbour's message, ``r_ij = |x_ij|`` and ``v_ij = |v_j - v_i|`` their lengths:

- self-propulsion: ``v_spp = v_flock v_i / |v_i|`` (0 while ``v_i = 0``);
- repulsion, for ``r_ij < r0_rep``: ``p_rep (r0_rep - r_ij) (x_i - x_j) / r_ij``;
- the braking curve :func:`braking_curve`, the paper's D: the largest velocity difference
  that still stops within a distance ``r`` at acceleration ``a``, linear (gain ``p``) close
  to the stopping point::

      D(r, a, p) = 0                            for r <= 0
                   r p                          for 0 < r p < a / p
                   sqrt(2 a r - a^2 / p^2)      otherwise

- alignment, with the allowed difference ``v_frictmax = max(v_frict, D(r_ij - r0_frict,
  a_frict, p_frict))``: when ``|v_ij| > v_frictmax``, ``C_frict (|v_ij| - v_frictmax)
  v_ij / |v_ij|`` (towards the neighbour's velocity), else 0;
- walls and obstacles: a shill agent at the nearest point of the wall (of the nearest
  obstacle), moving at ``v_shill`` into the flight area (out of the obstacle), velocity
  ``v_s``.  With ``v_is = |v_s - v_i|`` and ``v_shillmax = D(r_is - r0_shill, a_shill,
  p_shill)``: when ``v_is > v_shillmax``, ``(v_is - v_shillmax) (v_s - v_i) / v_is``.
  ``r_is`` is the observation's signed distance (positive inside the flight area, outside
  the obstacle), so an agent beyond the surface gets ``D = 0``: the whole difference;
- the sum of the terms, capped at ``v_max`` (its direction kept).

The action is that desired velocity divided by ``v_max``.  ``v_flock`` is the observed
commanded speed when the observation has it, else the scenario's; ``v_max`` is the
copter's.  The scenario's preferred distance ``r0`` is not an input: the spacing follows
from ``r0_rep``.

Where the public implementations disagree, this module follows:

- *alignment's sign*: robotsim (``src/algo_spp_evol.c``) and CoFlyers pull towards the
  neighbour's velocity; SwarmLab's ``compute_vel_vasarhelyi.m`` pushes away from it.  The
  paper's term is friction, which reduces the difference: towards, as here.
- *alignment's distance*: robotsim measures it from ``R_0 + R_0_Offset_Frict``; SwarmLab
  uses ``r0_frict`` as an absolute distance, as here (the parameter is then one number).
- *repulsion*: robotsim clips each pair's term at a ``V_Rep``; the tuned set has no such
  parameter, and it is not clipped here.  SwarmLab adds an attraction beyond ``r0_rep``
  that the paper does not have; not here.
- *walls*: robotsim treats a square arena per axis (one shill agent for each side); here
  the shill agent sits at the nearest wall point the observation gives, for every arena
  shape, and obstacles of any shape the same way.
- *the sum*: the paper caps it at ``v_max``; the released robotsim (``CutOffMode = false``)
  rescales it to ``|v| = v_flock`` instead.  This module caps: rescaling would forbid the
  braking the wall and friction terms ask for (a copter could never slow down before a
  wall) and lift a hovering copter to ``v_flock`` in a direction the terms do not favour.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field

import numpy as np

from flockenv.baselines.base import Policy
from flockenv.baselines.law2018_kernels import Columns2018, Constants2018, braking_record, law2018
from flockenv.baselines.vasarhelyi import _cap, _unit
from flockenv.config import FlockConfig, check_value, param

__all__ = ["Vasarhelyi2018Params", "Vasarhelyi2018Policy", "braking_curve"]


def braking_curve(r, a, p):
    """The paper's D(r, a, p): 0 for ``r <= 0``; ``r p`` while ``r p < a / p``;
    ``sqrt(2 a r - a^2 / p^2)`` beyond (continuous at ``r p = a / p``).  ``r`` in m, ``a``
    in m/s², ``p`` in 1/s; the result in m/s, elementwise over arrays."""
    r = np.asarray(r, dtype=float)
    a = np.asarray(a, dtype=float)
    p = np.asarray(p, dtype=float)
    linear = r * p
    root = np.sqrt(np.maximum(2.0 * a * r - (a / p) ** 2, 0.0))
    return np.where(r <= 0.0, 0.0, np.where(linear < a / p, linear, root))


def _tuned(default, lo, hi, doc, lo_open=False):
    return field(default=default, metadata=param(default, lo=lo, hi=hi, lo_open=lo_open, doc=doc))


@dataclass(frozen=True)
class Vasarhelyi2018Params:
    """The 11 tuned parameters of the law (SI units), each checked against its range.

    Defaults: the set that recurs in independent public implementations (SwarmLab's
    ``param_vasarhelyi.m`` has its alignment and wall values; its repulsion there is
    ``p_rep`` 0.03 /s within its reference distance), given in m, m/s and s, the units of this
    model, so they are used unscaled.  Which ``v_flock`` they were tuned for is not
    stated, and they are not tuned for this model: on the ``flocking`` scenario (10
    copters, ``v_flock`` 2 m/s) the flock flies without collisions near ``v_flock`` (1.81
    m/s) but hardly orders (Φ 0.10 over 5 seeds of 60 s; the 2014 law 0.70), because the
    alignment is weak (C_frict 0.05 per neighbour, 0.63 m/s of slack); with ``C_frict =
    0.3`` Φ is 0.83 (3 seeds of 120 s).  The ranges (``Vasarhelyi2018Params.ranges()``)
    are those of a meaningful law: lengths up to 1 km, speeds and accelerations up to
    1000 (m/s, m/s²), gains up to 100 /s, ``C_frict`` in [0, 1] (above 1 a single
    neighbour's difference would be overshot).
    """

    r0_rep: float = _tuned(25.6, 0.0, 1e3, "repulsion range (m)", lo_open=True)
    p_rep: float = _tuned(0.13, 0.0, 100.0, "repulsion gain (1/s)")
    r0_frict: float = _tuned(85.3, 0.0, 1e3, "stopping point offset of the alignment (m)")
    C_frict: float = _tuned(0.05, 0.0, 1.0, "alignment coefficient (dimensionless)")
    v_frict: float = _tuned(0.63, 0.0, 1e3, "velocity slack of the alignment (m/s)")
    p_frict: float = _tuned(3.2, 0.0, 100.0, "gain of the alignment's braking curve (1/s)",
                            lo_open=True)
    a_frict: float = _tuned(4.16, 0.0, 1e3, "acceleration of the alignment's braking curve "
                            "(m/s^2)", lo_open=True)
    r0_shill: float = _tuned(0.3, 0.0, 1e3, "stopping point offset of walls and obstacles (m)")
    v_shill: float = _tuned(13.6, 0.0, 1e3, "speed of the shill agents (m/s)")
    p_shill: float = _tuned(3.55, 0.0, 100.0, "gain of the walls' braking curve (1/s)",
                            lo_open=True)
    a_shill: float = _tuned(3.02, 0.0, 1e3, "acceleration of the walls' braking curve (m/s^2)",
                            lo_open=True)

    def __post_init__(self):
        for f in dataclasses.fields(self):
            object.__setattr__(self, f.name, check_value(f.name, getattr(self, f.name), f.metadata))

    @classmethod
    def ranges(cls) -> dict:
        """``{name: (low, high)}`` of every parameter (both ends included unless the
        parameter's metadata says ``lo_open``)."""
        return {f.name: (f.metadata["lo"], f.metadata["hi"]) for f in dataclasses.fields(cls)}


class Vasarhelyi2018Policy(Policy):
    """The 2018 law, batched over agents: ``act_batch((M, obs_dim)) -> (M, dim)``.

    ``Vasarhelyi2018Policy(env)`` or ``Vasarhelyi2018Policy(config)``; keyword arguments
    override :class:`Vasarhelyi2018Params` (``Vasarhelyi2018Policy(env, C_frict=0.0)``).
    """

    name = "vasarhelyi2018"

    def __init__(self, env_or_config, params: Vasarhelyi2018Params | None = None, **overrides):
        cfg = getattr(env_or_config, "config", env_or_config)
        if not isinstance(cfg, FlockConfig):
            raise ValueError("Vasarhelyi2018Policy needs a flockenv env or FlockConfig "
                             f"(got {type(env_or_config).__name__})")
        if params is not None and not isinstance(params, Vasarhelyi2018Params):
            raise ValueError("params must be a Vasarhelyi2018Params "
                             f"(got {type(params).__name__})")
        known = {f.name for f in dataclasses.fields(Vasarhelyi2018Params)}
        unknown = sorted(set(overrides) - known)
        if unknown:
            raise ValueError(f"unknown parameter(s) {', '.join(unknown)} of vasarhelyi2018 "
                             f"(known: {', '.join(sorted(known))})")
        from flockenv.observation import obs_layout

        self.params = dataclasses.replace(params or Vasarhelyi2018Params(), **overrides)
        self.layout = obs_layout(cfg)
        self.obs_dim = next(reversed(self.layout.values())).stop
        self.K, self.dim = cfg.n_neighbors, cfg.physics.dim
        self.v_max = float(cfg.physics.v_max)
        self.v_flock = float(cfg.task.v_flock)
        self.pos_scale = float(cfg.obs.obs_pos_scale)
        self._compiled = self._law_records()

    def act_batch(self, obs: np.ndarray) -> np.ndarray:
        """(M, obs_dim) observations -> (M, dim) actions (desired velocity / v_max), by the
        compiled pass :func:`~flockenv.baselines.law2018_kernels.law2018` (the bits of
        :meth:`desired_velocity`: tests/test_law2018.py)."""
        obs = np.asarray(obs)
        if obs.ndim != 2 or obs.shape[1] != self.obs_dim:
            raise ValueError(f"obs must have shape (M, {self.obs_dim}) (got {obs.shape})")
        if obs.dtype.kind != "f":
            obs = obs.astype(np.float64)
        return law2018(obs, *self._compiled) / self.v_max

    def _law_records(self) -> tuple:
        """The columns and constants of :func:`~flockenv.baselines.law2018_kernels.law2018`,
        the compiled twin of :meth:`desired_velocity`."""
        p = self.params
        first = lambda name: self.layout[name].start if name in self.layout else -1  # noqa: E731
        cols = Columns2018(vel=first("own_velocity"), rel=first("neighbor_rel_pos"),
                           rel_vel=first("neighbor_rel_vel"), mask=first("neighbor_mask"),
                           v_flock=first("v_flock"), wall=first("wall"),
                           wall_distance=first("wall_distance"), wall_mask=first("wall_mask"),
                           obstacle=first("obstacle"),
                           obstacle_distance=first("obstacle_distance"),
                           obstacle_mask=first("obstacle_mask"))
        k = Constants2018(neighbors=self.K, dim=self.dim, pos_scale=self.pos_scale,
                          vel_scale=self.v_max, v_flock=self.v_flock, r0_rep=float(p.r0_rep),
                          p_rep=float(p.p_rep), r0_frict=float(p.r0_frict),
                          C_frict=float(p.C_frict), v_frict=float(p.v_frict),
                          frict=tuple(braking_record(p.a_frict, p.p_frict)),
                          r0_shill=float(p.r0_shill), v_shill=float(p.v_shill),
                          shill=tuple(braking_record(p.a_shill, p.p_shill)))
        return tuple(cols), tuple(k)

    def _field(self, obs, name, *shape):
        x = obs[:, self.layout[name]].astype(np.float64)
        return x.reshape(len(obs), *shape) if shape else x

    def desired_velocity(self, obs: np.ndarray) -> np.ndarray:
        """The law for every row of ``obs``: (M, dim) desired velocities in m/s.  The
        readable source of the law, in numpy (:meth:`act_batch` runs its compiled twin)."""
        vs = self.v_max
        v = self._field(obs, "own_velocity") * vs
        v_flock = (self._field(obs, "v_flock") * vs if "v_flock" in self.layout
                   else np.full((len(obs), 1), self.v_flock))
        out = v_flock * _unit(v)
        if self.K > 0:
            out += self._pairs(obs)
        for name in ("wall", "obstacle"):
            if name in self.layout:
                out += self._shill(obs, name, v)
        return _cap(out, vs)

    def _pairs(self, obs) -> np.ndarray:
        """Repulsion and alignment, summed over the heard neighbours (m/s)."""
        p = self.params
        K, D = self.K, self.dim
        x = self._field(obs, "neighbor_rel_pos", K, D) * self.pos_scale      # x_j - x_i
        dv = self._field(obs, "neighbor_rel_vel", K, D) * self.v_max         # v_j - v_i
        heard = (self._field(obs, "neighbor_mask") > 0.5)[..., None]
        r = np.linalg.norm(x, axis=-1, keepdims=True)
        rep = np.where(r < p.r0_rep, p.p_rep * (p.r0_rep - r), 0.0) * -_unit(x)
        speed = np.linalg.norm(dv, axis=-1, keepdims=True)
        allowed = np.maximum(p.v_frict, braking_curve(r - p.r0_frict, p.a_frict, p.p_frict))
        align = p.C_frict * np.maximum(speed - allowed, 0.0) * _unit(dv)
        return np.where(heard, rep + align, 0.0).sum(axis=1)

    def _shill(self, obs, name, v) -> np.ndarray:
        """The shill agent of the nearest wall (``name`` "wall") or obstacle point (m/s)."""
        p = self.params
        sd = self._field(obs, f"{name}_distance") * self.pos_scale           # (M, 1), signed
        away = np.where(sd < 0.0, 1.0, -1.0) * _unit(self._field(obs, name))  # into the free space
        diff = p.v_shill * away - v                                          # v_s - v_i
        v_is = np.linalg.norm(diff, axis=-1, keepdims=True)
        allowed = braking_curve(sd - p.r0_shill, p.a_shill, p.p_shill)
        term = np.maximum(v_is - allowed, 0.0) * _unit(diff)
        if f"{name}_mask" in self.layout:
            term = term * (self._field(obs, f"{name}_mask") > 0.5)
        return term
