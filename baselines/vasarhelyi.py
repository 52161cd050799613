"""The decentralized flocking law of Vásárhelyi et al. (2014), eqs. 1-9, as a policy.

Each agent computes its desired velocity from its own observation only: its GPS
fix, the delayed messages of its neighbours, its target and the arena (as seen in
the observation), plus the constants the real copters had pre-loaded (N, r0, the
speeds, the formation).  It never reads the simulator's true state.

Terms, with x_ij = x_j - x_i and v_ij = v_j - v_i taken from neighbour messages:

- eq. 1, pair repulsion (half spring capped at r1), for |x_ij| < r0:
  ``a_pot = -D sum_j min(r1, r0 - |x_ij|) x_ij / |x_ij|``
- eq. 2, viscous friction alignment:
  ``a_slip = C_frict sum_j v_ij / max(|x_ij| - (r0 - r2), r1)^2``
- eq. 3, self-propulsion: ``v_spp = v_flock v_i / |v_i|``
- eqs. 4-5, walls as shill agents: ``a_wall = C_shill f(d_out, 0, d_wall)
  (v_shill n_in - v_i)``, with ``d_out`` the distance outside the flight area and
  ``n_in`` the direction back into it (eq. 4 writes this for a circular arena as
  f(|x_trg - x_i|, R, d) towards the centre; distance-outside and direction-inwards
  are the same thing for any arena shape).  Obstacles repel the same way within
  ``obstacle_margin`` of their surface.
- eqs. 6-8, formation and target tracking: ``v_track = cap_v0(v_shp + v_trg)`` with
  ``v_trg = alpha v0 f(|x_trg - x_COM|, 0, d) e`` and ``v_shp = beta v0
  f(|x_shp - x_i|, R, d) e``, ``d = v0 / slope``; grid (x_shp = x_COM, R = r0/2 g(N) -
  r0/2), ring (through the bisectrix of the two angular neighbours, radius
  r0 / (2 sin(pi/N)), optionally rotating at v_rot in the self-organised
  direction), line (between the two neighbours along the fitted line; ends go to
  the end of a line of length (N-1) r0).
- eq. 9, full update with prediction horizon Δt:
  ``v_des = v_i + (v_spp + v_track - v_i) Δt / τ + (a_pot + a_slip + a_wall) Δt``,
  capped at ``v_limit``.

``r1`` and ``r2`` are not given in the paper; see :class:`VasarhelyiParams`.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

import numpy as np

from flockenv.baselines.base import Policy
from flockenv.baselines.law_kernels import ObsColumns, Constants, flocking_law, pair_row
from flockenv.config import FlockConfig
from flockenv.jit import jit
from flockenv.metrics import ring_formation_radius

__all__ = ["VasarhelyiParams", "VasarhelyiPolicy", "transfer", "circle_packing_radius"]

# Radius of the smallest circle holding N unit circles, best known packings N = 1..20.
_PACKING = (1.0, 2.0, 2.1547, 2.4142, 2.7013, 3.0, 3.0, 3.3048, 3.6131, 3.8130, 3.9238, 4.0296,
            4.2361, 4.3284, 4.5214, 4.6154, 4.7920, 4.8637, 4.8637, 5.1223)


def circle_packing_radius(n: int) -> float:
    """g(N): radius of the smallest circle containing N unit circles (paper ref. [31]).

    The best known packings for N <= 20; beyond, the hexagonal-density asymptote
    sqrt(N / 0.9069), shifted to meet the table at N = 20.
    """
    if n < 1:
        raise ValueError(f"n must be >= 1 (got {n})")
    if n <= len(_PACKING):
        return _PACKING[n - 1]
    return math.sqrt(n / 0.9069) + (_PACKING[-1] - math.sqrt(20 / 0.9069))


def transfer(x, R, d):
    """Eq. 5: 0 on [0, R], a half sine up to 1 on [R, R + d], 1 beyond."""
    x = np.asarray(x, dtype=float)
    s = np.clip((x - R) / d, 0.0, 1.0)
    return (np.sin(np.pi * s - np.pi / 2) + 1.0) / 2.0


def loop_delay(cfg: FlockConfig) -> float:
    """The copter's own delay in the loop of the law, s: the base unit's reaction time,
    half a decision (the command is held between decisions) and half a GPS period (the
    measured velocity is held between fixes).  The radio delay is not in it: it delays
    only what a copter hears of its neighbours, and it is not the copter's own to know."""
    return cfg.physics.ctrl_latency + cfg.physics.dt_decision / 2 + 0.5 / cfg.gps.gps_rate


def stable_gain(tau_ctrl: float, delay: float, dt_decision: float, dt_pred: float, tau: float,
                margin: float = math.radians(45)) -> float:
    """The largest friction gain ``g = 2 C Δt / r1²`` of a close pair that the sampled,
    delayed law holds stable (dimensionless: a pair's desired relative velocity is ``-g``
    times its relative velocity).

    Two conditions, both for the pair's relative velocity ``u``:

    - *no sign flip in one decision*: the controller closes a fraction ``κ = 1 -
      exp(-dt_decision / tau_ctrl)`` of the gap in a decision, so ``u`` is multiplied by
      ``1 - κ (Δt/τ + g)``, which must stay in [0, 1): ``g ≤ 1/κ - Δt/τ``;
    - *a phase margin* (default 45°) for the continuous loop ``tau_ctrl u' = -u - g u(t -
      delay)``: at the frequency ``ω = sqrt(g² - 1) / tau_ctrl`` where the loop gain is 1,
      ``atan(ω tau_ctrl) + ω delay ≤ π - margin``.
    """
    kappa = 1.0 - math.exp(-dt_decision / tau_ctrl) if math.isfinite(tau_ctrl) else 0.0
    flip = 1.0 / kappa - dt_pred / tau if kappa > 0 else math.inf

    def phase(g):
        w = math.sqrt(max(g * g - 1.0, 0.0)) / tau_ctrl
        return math.atan(w * tau_ctrl) + w * delay

    lo, hi = 1.0, 1e3
    if phase(hi) <= math.pi - margin:
        return min(hi, flip)
    for _ in range(60):  # bisection: the phase grows with g
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if phase(mid) <= math.pi - margin else (lo, mid)
    return min(lo, flip)


@dataclass(frozen=True)
class VasarhelyiParams:
    """Parameters of the law.  Defaults: Table II of the paper, and our choice of r1, r2.

    **r1 and r2** (not given in the paper) follow a stability rule, because the law is a
    sampled-data controller behind a delay: it decides every ``dt_decision``, the base
    unit reacts ``ctrl_latency`` later, the controller relaxes with ``tau_ctrl``, the GPS
    is held between fixes.  In eq. 2 a close pair's friction gain is at most C / r1², so
    its desired relative velocity is ``-g`` times its relative velocity with ``g = 2 C Δt
    / r1²``.  :func:`stable_gain` gives the largest ``g`` the loop holds stable (no sign
    flip in one decision, and a 75° phase margin against :func:`loop_delay`, a margin for
    the radio delay, which the rule leaves out), and r1 is
    the smallest distance that keeps ``g`` within it: ``r1 = sqrt(2 C Δt / g_max)``, and
    at least ``r1_min_frac r0`` (0.3 r0, 3 m at r0 = 10 m, the collision radius: GPS errors
    of ±2 m on close pairs are not amplified by a near-zero denominator).  ``r2 = r1``: the
    friction gain at the equilibrium distance r0 is then the same C / r1², every pair the
    repulsion acts on is fully damped, and beyond r0 it falls off as C / (d - r0 + r1)².
    With the default copter (reaction time 0.45 s, 0.2 s decisions, 5 Hz GPS, tau_ctrl
    1 s) and C = 20 m²/s this gives r1 = r2 = 4.85 m.  The fixed 0.3 r0 used before gave a
    per-decision factor of -1.07 for fig8's C = 30 and r0 = 8 m (a pair's relative velocity
    flipped sign every decision and grew; 43 % of commands saturated), and with the
    reaction time it made the default flock oscillate (Φ 0.25, 17 % of commands
    saturated).  Measured on the ``flocking`` scenario (3 seeds, 120 s): Φ 0.59 at a 45°
    margin (r1 4.3 m), 0.67 at 75° (4.85 m), 0.69 at 90°; ``ring-arena`` 0.27, 0.33, 0.42.
    Setting ``r1_frac`` / ``r2_frac`` overrides the rule (the paper's reproductions do, per
    experiment, as the paper tuned per experiment: :mod:`flockenv.app.reproduce`).  The rule uses only the copter's own
    timing (what the real copters were tuned to), never the radio delay or anything of
    an evaluation.

    **Walls** (eqs. 4-5): the shill agents act from ``wall_margin`` = 5 m inside the flight
    area, with the softness ``d_wall`` = 5 m and ``C_shill`` = 2 s⁻¹: acting only outside
    (the paper's eq. 4 read literally), a flock reacting 1.5 s late spent 12-30 % of its
    time outside the arena (10 copters, 120 s, 4 seeds, ``flocking``, ``ring-arena``,
    ``fig7``), with the margin under 1 %; a larger C_shill changed little and larger
    margins cost the ring-shaped area its swirl.

    Parameters left ``None`` come from the scenario's config (its published
    constants): ``r0``, ``v_flock``, ``v0``, ``v_rot``; ``v_limit`` = ``v_max``.
    """

    D: float = 1.0             # 1/s^2, pair potential spring constant (Table II)
    C_frict: float = 20.0      # m^2/s, friction coefficient (Table II: 10-20)
    r1_frac: float | None = None  # r1 / r0; None: the stability rule (above)
    r2_frac: float | None = None  # r2 / r0; None: r2 = r1
    r1_min_frac: float = 0.3   # r1 is at least this fraction of r0
    phase_margin: float = 75.0  # degrees, of the stability rule
    C_shill: float = 2.0       # 1/s, viscous coefficient of the wall's shill agents
    d_wall: float = 5.0        # m, softness of the wall (width of its transfer function)
    obstacle_margin: float = 5.0  # m, obstacles act within this distance of their surface
    wall_margin: float = 5.0   # m, the walls act from this far inside the flight area
    alpha: float = 1.0         # target (COM) tracking coefficient (Table II)
    beta: float = 1.0          # shape (formation) coefficient (Table II)
    slope: float = 0.4         # 1/s, v0 / d of the transfer function (Table II)
    dt_pred: float = 1.0       # s, prediction horizon Δt of eq. 9
    tau: float = 1.0           # s, characteristic time τ of eq. 9
    r0: float | None = None
    v_flock: float | None = None
    v0: float | None = None
    v_rot: float | None = None
    v_shill: float | None = None  # speed the walls push towards; None = v_flock or v0
    v_limit: float | None = None

    def __post_init__(self):
        for f in dataclasses.fields(self):
            v = getattr(self, f.name)
            if v is None:
                continue
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
                raise ValueError(f"{f.name} must be a finite number (got {v!r})")
            positive = f.name in ("r1_frac", "r2_frac", "slope", "dt_pred", "tau", "r0",
                                  "d_wall", "v_limit", "phase_margin")
            if (positive and v <= 0) or v < 0:
                raise ValueError(f"{f.name} must be {'> 0' if positive else '>= 0'} (got {v!r})")


@jit
def _pair_sums(rel, rv, mask, pos_scale, vel_scale, r0, r1, r2):
    """Per agent m, over its neighbour slots k (mask): the eq. 1 sum
    ``sum_k min(r1, r0 - r_k) e_k`` over neighbours closer than r0 (``e_k`` the unit
    vector to neighbour k), and the eq. 2 sum ``sum_k v_k / max(r_k - (r0 - r2), r1)^2``.
    ``rel`` and ``rv`` are the observation's scaled fields (any float type), taken back
    to metres and m/s here in double precision (:func:`~flockenv.baselines.law_kernels.pair_row`)."""
    M, K, D = rel.shape
    push, slip = np.zeros((M, D)), np.zeros((M, D))
    x = np.empty(D)
    for m in range(M):
        for k in range(K):
            if mask[m, k]:
                pair_row(x, rel[m, k], rv[m, k], pos_scale, vel_scale, r0[m], r1[m], r2[m],
                         push[m], slip[m])
    return push, slip


def _unit(v: np.ndarray, eps: float = 1e-9) -> np.ndarray:
    n = np.linalg.norm(v, axis=-1, keepdims=True)
    return np.where(n > eps, v / np.maximum(n, eps), 0.0)


def _cap(v: np.ndarray, vmax) -> np.ndarray:
    n = np.linalg.norm(v, axis=-1, keepdims=True)
    return v * np.minimum(1.0, vmax / np.maximum(n, 1e-12))


class VasarhelyiPolicy(Policy):
    """The paper's law, batched over agents: ``act_batch((M, obs_dim)) -> (M, dim)``.

    ``VasarhelyiPolicy(env)`` or ``VasarhelyiPolicy(config)``; keyword arguments
    override :class:`VasarhelyiParams` (``VasarhelyiPolicy(env, C_frict=0.0)``).
    """

    name = "vasarhelyi"

    def __init__(self, env_or_config, params: VasarhelyiParams | None = None, **overrides):
        cfg = getattr(env_or_config, "config", env_or_config)
        if not isinstance(cfg, FlockConfig):
            raise ValueError("VasarhelyiPolicy needs a flockenv env or FlockConfig "
                             f"(got {type(env_or_config).__name__})")
        from flockenv.observation import obs_layout

        p = dataclasses.replace(params or VasarhelyiParams(), **overrides)
        t = cfg.task
        self.cfg, self.layout = cfg, obs_layout(cfg)
        self.obs_dim = next(reversed(self.layout.values())).stop
        self.params = p
        self.N, self.dim, self.K = cfg.n_agents, cfg.physics.dim, cfg.n_neighbors
        self.v_max = cfg.physics.v_max
        self.pos_scale = cfg.obs.obs_pos_scale
        self.r0 = t.r0 if p.r0 is None else p.r0
        self.v_flock = t.v_flock if p.v_flock is None else p.v_flock
        self.v0 = t.v0 if p.v0 is None else p.v0
        self.v_rot = t.v_rot if p.v_rot is None else p.v_rot
        self.v_shill = p.v_shill if p.v_shill is not None else (self.v_flock or self.v0)
        #: the walls push towards each row's v_flock (no v_shill given, and a v_flock to keep)
        self._shill_at_v_flock = p.v_shill is None and bool(self.v_flock)
        self.v_limit = self.v_max if p.v_limit is None else min(p.v_limit, self.v_max)
        self.tracking = cfg.target.target_kind != "none"
        self.formation = t.formation
        g = stable_gain(cfg.physics.tau_ctrl, loop_delay(cfg), cfg.physics.dt_decision, p.dt_pred,
                        p.tau, math.radians(p.phase_margin))
        #: the stability rule's smallest r1 (m); see VasarhelyiParams
        self.r1_stable = math.sqrt(2.0 * p.C_frict * p.dt_pred / g) if g > 0 else 0.0
        self._compiled = None if self.tracking else self._law_records()

    # ------------------------------------------------------------------ api
    def act_batch(self, obs: np.ndarray) -> np.ndarray:
        """(M, obs_dim) observations -> (M, dim) actions (desired velocity / v_max)."""
        obs = np.asarray(obs)
        if obs.ndim != 2 or obs.shape[1] != self.obs_dim:
            raise ValueError(f"obs must have shape (M, {self.obs_dim}) (got {obs.shape})")
        if obs.dtype.kind != "f":
            obs = obs.astype(np.float64)
        if self._compiled is not None:  # (the same bits: tests/test_baseline.py)
            return flocking_law(obs, *self._compiled) / self.v_max
        return self.desired_velocity(obs) / self.v_max

    # ------------------------------------------------------------------ law
    def _law_records(self) -> tuple:
        """The columns and constants of :func:`~flockenv.baselines.law_kernels.flocking_law`,
        the compiled twin of :meth:`desired_velocity` without tracking."""
        p, nan = self.params, math.nan
        first = lambda name: self.layout[name].start if name in self.layout else -1  # noqa: E731
        cols = ObsColumns(vel=first("own_velocity"), rel=first("neighbor_rel_pos"),
                       rel_vel=first("neighbor_rel_vel"), mask=first("neighbor_mask"),
                       r0=first("r0"), v_flock=first("v_flock"), wall=first("wall"),
                       wall_distance=first("wall_distance"), wall_mask=first("wall_mask"),
                       obstacle=first("obstacle"), obstacle_distance=first("obstacle_distance"),
                       obstacle_mask=first("obstacle_mask"))
        k = Constants(neighbors=self.K, dim=self.dim, pos_scale=float(self.pos_scale),
                      vel_scale=float(self.v_max), r0=float(self.r0),
                      r1_frac=nan if p.r1_frac is None else float(p.r1_frac),
                      r2_frac=nan if p.r2_frac is None else float(p.r2_frac),
                      r1_min_frac=float(p.r1_min_frac), r1_stable=float(self.r1_stable),
                      spring=float(p.D), friction=float(p.C_frict), v_flock=float(self.v_flock),
                      v_shill=nan if self._shill_at_v_flock else float(self.v_shill),
                      wall_margin=float(p.wall_margin), obstacle_margin=float(p.obstacle_margin),
                      d_wall=float(p.d_wall), C_shill=float(p.C_shill), dt_pred=float(p.dt_pred),
                      relax=float(p.dt_pred / p.tau), v_limit=float(self.v_limit))
        return tuple(cols), tuple(k)

    def _field(self, obs, name, shape=None, raw=False):
        """Field ``name`` of the observations, in double precision unless ``raw``."""
        x = obs[:, self.layout[name]]
        x = x if raw else x.astype(np.float64, copy=False)
        return x if shape is None else x.reshape((len(obs),) + shape)

    def desired_velocity(self, obs: np.ndarray) -> np.ndarray:
        """Eq. 9 for every row of ``obs``: (M, dim) desired velocities in m/s."""
        p, ps, vs, K, D = self.params, self.pos_scale, self.v_max, self.K, self.dim
        v = self._field(obs, "own_velocity") * vs
        rel_obs = self._field(obs, "neighbor_rel_pos", (K, D), raw=True)  # x_ij / ps
        rv_obs = self._field(obs, "neighbor_rel_vel", (K, D), raw=True)   # v_ij / vs
        mask = self._field(obs, "neighbor_mask", raw=True) > 0.5
        r0 = (self._field(obs, "r0")[:, 0] * ps if "r0" in self.layout
              else np.full(len(obs), self.r0))[:, None]
        r1 = (p.r1_frac * r0 if p.r1_frac is not None
              else np.maximum(p.r1_min_frac * r0, self.r1_stable))
        r2 = p.r2_frac * r0 if p.r2_frac is not None else r1
        # eq. 1: capped half-spring repulsion; eq. 2: viscous friction on the velocity difference
        push, slip = _pair_sums(rel_obs, rv_obs, mask, ps, vs, r0[:, 0], r1[:, 0], r2[:, 0])
        a_pot = -p.D * push
        a_slip = p.C_frict * slip
        # eq. 3: self-propulsion (at the commanded speed, when it is observed)
        v_flock = (self._field(obs, "v_flock") * vs if "v_flock" in self.layout
                   else np.full((len(obs), 1), self.v_flock))
        v_spp = v_flock * _unit(v)
        v_shill = v_flock if self._shill_at_v_flock else self.v_shill
        # eqs. 4-5: walls (and obstacles) as shill agents, where they exist (their masks)
        a_wall = np.zeros_like(v)
        for name, margin in (("wall", p.wall_margin), ("obstacle", p.obstacle_margin)):
            if name in self.layout:
                sd = self._field(obs, f"{name}_distance")[:, 0] * ps
                inward = -np.sign(sd)[:, None] * _unit(self._field(obs, name) * ps)
                f = transfer(margin - sd, 0.0, p.d_wall)[:, None]
                if f"{name}_mask" in self.layout:
                    f = f * self._field(obs, f"{name}_mask")
                a_wall += p.C_shill * f * (v_shill * inward - v)
        v_track = 0.0
        if self.tracking:
            v_track = self._track(obs, v, rel_obs.astype(np.float64) * ps,
                                  rv_obs.astype(np.float64) * vs, mask, r0)

        v_des = v + (v_spp + v_track - v) * (p.dt_pred / p.tau) + (a_pot + a_slip + a_wall) * p.dt_pred
        return _cap(v_des, self.v_limit)

    def _track(self, obs, v, rel, rv, mask, r0):
        """Eqs. 6-8 (+ the ring's rotation): the formation and target-tracking velocity."""
        p, ps = self.params, self.pos_scale
        v0, N = self.v0, self.N
        d = v0 / p.slope
        n = mask.sum(-1, keepdims=True)
        com = np.einsum("mk,mkd->md", mask.astype(float), rel) / (1.0 + n)   # own position is 0
        target = self._field(obs, "target") * ps
        if "target_mask" in self.layout:  # a leader not heard yet: hold the formation
            target = np.where(self._field(obs, "target_mask") > 0.5, target, com)
        to_trg = target - com
        v_trg = p.alpha * v0 * transfer(np.linalg.norm(to_trg, axis=-1), 0.0, d)[:, None] * _unit(to_trg)

        r0 = r0[:, 0]
        extra = 0.0
        if self.formation == "ring":
            x_shp, tangent = self._ring(rel, mask, com, r0, v, rv)
            R = np.zeros_like(r0)
            extra = self.v_rot * tangent
        elif self.formation == "line":
            x_shp, R = self._line(rel, mask, com, r0), np.zeros_like(r0)
        else:  # grid (and "none": keep together around the COM the same way)
            x_shp = com
            R = r0 / 2 * circle_packing_radius(N) - r0 / 2
        dist = np.linalg.norm(x_shp, axis=-1)
        v_shp = p.beta * v0 * transfer(dist, R, d)[:, None] * _unit(x_shp)
        return _cap(v_shp + v_trg, v0) + extra

    def _ring(self, rel, mask, com, r0, v, rv):
        """Ring point on the bisectrix of the two angular neighbours, and the rotation."""
        N = self.N
        radius = ring_formation_radius(r0, N)
        me = -com                                                       # own position from COM
        others = rel - com[:, None]
        theta_i = np.arctan2(me[:, 1], me[:, 0])
        theta_j = np.arctan2(others[..., 1], others[..., 0])
        delta = np.mod(theta_j - theta_i[:, None], 2 * np.pi)           # in [0, 2 pi)
        ccw = np.where(mask, delta, np.inf).min(-1)                    # next neighbour ccw
        cw = np.where(mask, delta, -np.inf).max(-1)                    # next neighbour cw
        alone = ~mask.any(-1)
        gap = np.where(alone, 2 * np.pi, np.where(alone, 0.0, ccw) + np.where(alone, 0.0, cw))
        angle = theta_i + (gap - 2 * np.pi) / 2                        # alone: own radial
        on_ring = np.stack([np.cos(angle), np.sin(angle)], -1) * np.asarray(radius)[..., None]
        x_shp = com + on_ring
        # rotation: tangential self-propulsion in the flock's mean sense of rotation
        t_i = _unit(np.stack([-me[:, 1], me[:, 0]], -1))
        t_j = _unit(np.stack([-others[..., 1], others[..., 0]], -1))
        spin = np.einsum("md,md->m", v, t_i) + np.einsum(
            "mk,mkd,mkd->m", mask.astype(float), v[:, None] + rv, t_j)
        sense = np.where(spin >= 0, 1.0, -1.0)[:, None]
        return x_shp, sense * t_i

    def _line(self, rel, mask, com, r0):
        """Point between the two line neighbours along the fitted line, or the nearest end."""
        N = self.N
        pts = np.concatenate([np.zeros_like(com)[:, None], rel], axis=1) - com[:, None]
        w = np.concatenate([np.ones((len(com), 1)), mask.astype(float)], axis=1)
        cov = np.einsum("mk,mkd,mke->mde", w, pts, pts)
        axis = np.linalg.eigh(cov)[1][..., -1]                         # principal direction
        proj = np.einsum("mkd,md->mk", pts, axis)
        mine, theirs = proj[:, 0], proj[:, 1:]
        above = np.where(mask & (theirs > mine[:, None]), theirs, np.inf).min(-1)
        below = np.where(mask & (theirs <= mine[:, None]), theirs, -np.inf).max(-1)
        both = np.isfinite(above) & np.isfinite(below)
        half = (N - 1) * r0 / 2
        end = np.where(mine >= 0, half, -half)
        target = np.where(both, (np.where(both, above, 0) + np.where(both, below, 0)) / 2, end)
        return com + target[:, None] * axis
