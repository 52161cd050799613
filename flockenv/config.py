"""Configuration of a flock: frozen dataclasses, validated on construction.

A :class:`FlockConfig` groups one dataclass per concern (physics, GPS, radio,
arena, target, task, initial state, reward, observation).  Every field name is
unique across the sections, so a configuration can be changed with flat keyword
overrides::

    cfg = make_config("flocking", comm_delay=1.0, n_agents=20)
    cfg = cfg.replace(gps_sigma=0.0)

Every invalid value raises :class:`ValueError` naming the parameter and the
allowed range.  Units are SI (m, s).

Its length (over 500 lines) is the config's own: every field with its range, unit and
meaning stands once, here, and the docs, the fuzzer and the CLI read them from it.
"""

from __future__ import annotations

import dataclasses
import difflib
import math
import numbers
import reprlib
from dataclasses import dataclass, field, fields
from typing import Any

import numpy as np

from flockenv.geometry import ARENA_SHAPES
from flockenv.metrics import ring_formation_radius
from flockenv.scenarios import param_specs, scenario_defaults, unregister
from flockenv.scenarios import register as _add_scenario
from flockenv.task.spec import Task, param

__all__ = [
    "PhysicsConfig",
    "GPSConfig",
    "RadioConfig",
    "ArenaConfig",
    "TargetConfig",
    "TaskConfig",
    "InitConfig",
    "RewardConfig",
    "ObsConfig",
    "FaultConfig",
    "FlockConfig",
    "SECTIONS",
    "FORMATIONS",
    "flat_keys",
    "param",
    "check_value",
    "make_config",
    "register",
]


def _p(default, *, lo=None, hi=None, lo_open=False, hi_open=False, choices=None,
       kind="float", optional=False, doc="", added=False):
    """A config field with its allowed range (checked by :func:`_check_field`).  ``added``:
    the field came after the published suites and changes nothing at its default, so a
    config's record leaves it out there (:meth:`FlockConfig.to_dict`)."""
    meta = dict(lo=lo, hi=hi, lo_open=lo_open, hi_open=hi_open, choices=choices,
                kind=kind, optional=optional, doc=doc, added=added)
    if isinstance(default, (list, dict)):
        raise TypeError("mutable defaults are not allowed")
    return field(default=default, metadata=meta)


def packing_radius(r0, n_agents: int):
    """The area-equivalent packing radius of ``n_agents`` disks of diameter ``r0`` (m, a
    float or an array of r0) at hexagonal density: the default ``target_radius`` of a grid."""
    return 0.5 * r0 * math.sqrt(n_agents / 0.9069)


def station_radius(r0, n_agents: int, formation: str = "none"):
    """The default ``target_radius`` (m, a float or an array of r0): how far from the
    target the commanded shape of ``n_agents`` copters at spacing ``r0`` reaches: a line's
    half length ``(N - 1) r0 / 2``, a ring's radius (:func:`flockenv.metrics.
    ring_formation_radius`), else (a grid, no formation) the :func:`packing_radius`."""
    if formation == "line":
        return 0.5 * (n_agents - 1) * np.asarray(r0, dtype=np.float64)
    if formation == "ring" and n_agents >= 2:
        return ring_formation_radius(r0, n_agents)
    return packing_radius(r0, n_agents)


#: Bounds of the physically meaningful ranges (SI units): far beyond any flock, finite, so
#: nothing a valid config asks for overflows.
LENGTH_MAX = 1e6      # m
SPEED_MAX = 1e3       # m/s
TIME_MAX = 1e7        # s (about 116 days)
RATE_MAX = 1e3        # Hz
WEIGHT_MAX = 1e6
MAX_RANDOM_FAULTS = 1e5  # random faults drawn an episode, at most

#: The formations a flock can be commanded (``formation``; "none": none), in the order of
#: the observation's one-hot ``formation`` field.
FORMATIONS = ("grid", "ring", "line")


def _range_text(m) -> str:
    if m["choices"] is not None:
        return f"one of {list(m['choices'])}"
    lo, hi = m["lo"], m["hi"]
    if lo is not None and hi is not None:
        left = "(" if m["lo_open"] else "["
        right = ")" if m["hi_open"] else "]"
        return f"in {left}{lo}, {hi}{right}"
    if lo is not None:
        return f"{'>' if m['lo_open'] else '>='} {lo}"
    if hi is not None:
        return f"{'<' if m['hi_open'] else '<='} {hi}"
    return "valid"


_REPR = reprlib.Repr()
_REPR.maxstring = _REPR.maxother = _REPR.maxlong = 60


def _shown(value) -> str:
    """``value`` as a message shows it: its repr, shortened (an integer of thousands of
    digits, which Python refuses to print, is described instead)."""
    try:
        return _REPR.repr(value)
    except ValueError:
        return "an integer too long to print"


def _real(name: str, value) -> float:
    """``value`` as a float: a real number (not a bool or a string) that a float holds,
    else a ``ValueError`` naming ``name``."""
    if isinstance(value, (bool, np.bool_)) or not isinstance(value, numbers.Real):
        raise ValueError(f"{name}: {_shown(value)} is not a real number")
    try:
        return float(value)
    except OverflowError:
        raise ValueError(f"{name}: {_shown(value)} is beyond the range of a float") from None


def check_value(name: str, value, m: dict):
    """``value`` of parameter ``name`` checked against its metadata ``m`` (see :func:`_p`);
    returns it as the field's type, or raises ``ValueError`` naming the parameter and the
    allowed range."""
    if value is None and m["optional"]:
        return value
    kind = m["kind"]
    if kind == "bool":
        if not isinstance(value, (bool, np.bool_)):
            raise ValueError(f"{name} must be True or False (got {_shown(value)})")
        return bool(value)
    if kind == "str":  # (a string first: an array's == is an array, not a truth value)
        if not isinstance(value, str) or value not in m["choices"]:
            raise ValueError(f"{name} must be {_range_text(m)} (got {_shown(value)})")
        return str(value)
    if kind == "tuple":
        if isinstance(value, (str, bytes, dict)) or not isinstance(value, (tuple, list)):
            raise ValueError(f"{name} must be a sequence (a tuple or list) (got {_shown(value)})")
        return value  # structure is checked by the section's own __post_init__
    if isinstance(value, (bool, np.bool_)) or not isinstance(value, numbers.Real):
        raise ValueError(f"{name} must be a number {_range_text(m)} (got {_shown(value)})")
    value = value.item() if isinstance(value, np.generic) else value  # numpy scalars
    try:
        x = float(value)
    except OverflowError:  # an integer beyond the range of a float
        raise ValueError(f"{name} must be a number {_range_text(m)} "
                         f"(got {_shown(value)})") from None
    if kind == "int" and not x.is_integer():
        raise ValueError(f"{name} must be an integer {_range_text(m)} (got {_shown(value)})")
    if math.isnan(x):
        raise ValueError(f"{name} must be {_range_text(m)} (got nan)")
    lo, hi = m["lo"], m["hi"]
    bad = (lo is not None and (value < lo or (m["lo_open"] and value == lo))) or (
        hi is not None and (value > hi or (m["hi_open"] and value == hi)))
    if bad:
        raise ValueError(f"{name} must be {_range_text(m)} (got {_shown(value)})")
    return int(value) if kind == "int" else x


def _check_field(obj, f) -> None:
    if f.metadata:
        object.__setattr__(obj, f.name, check_value(f.name, getattr(obj, f.name), f.metadata))


class _Section:
    """Validation shared by every section: each field against its range."""

    def __post_init__(self):
        for f in fields(self):
            _check_field(self, f)
        self._check()

    def _check(self) -> None:  # cross-field checks of the section
        pass


def _points(name: str, value, dim: int | None = None) -> tuple:
    """Validate a tuple of points and return it as nested tuples of floats."""
    try:
        pts = tuple(tuple(_real(f"{name} coordinates", c) for c in p) for p in value)
    except TypeError:
        raise ValueError(f"{name} must be a sequence of points (got {_shown(value)})") from None
    for p in pts:
        if dim is not None and len(p) != dim:
            raise ValueError(f"{name} points must have {dim} coordinates (got {p!r})")
        if not all(math.isfinite(c) and abs(c) <= LENGTH_MAX for c in p):
            raise ValueError(f"{name} coordinates must be finite and in [-{LENGTH_MAX:g}, "
                             f"{LENGTH_MAX:g}] m (got {p!r})")
    return pts


@dataclass(frozen=True)
class PhysicsConfig(_Section):
    """Velocity controller of each copter and the time steps."""

    dim: int = _p(2, lo=1, hi=3, kind="int", doc="spatial dimension")
    dt_physics: float = _p(0.01, lo=1e-4, hi=1.0, doc="physics step h (s)")
    dt_decision: float = _p(0.2, lo=0.0, lo_open=True, hi=3600.0,
                            doc="time between two decisions of every agent (s)")
    tau_ctrl: float = _p(1.0, lo=0.0, lo_open=True, hi=math.inf,
                         doc="velocity controller relaxation time (s); at least dt_physics "
                             "(explicit Euler overshoots below it); inf: no control")
    a_max: float = _p(6.0, lo=0.0, lo_open=True, hi=math.inf, doc="acceleration cap (m/s^2); inf allowed")
    ctrl_latency: float = _p(0.45, lo=0.0, hi=10.0,
                             doc="reaction time of the base unit: a desired velocity takes effect "
                                 "this long after it is commanded (s, a whole number of physics steps)")
    v_max: float = _p(6.0, lo=1e-3, hi=SPEED_MAX,
                      doc="speed cap of the desired velocity (m/s)")
    noise_sigma: float = _p(0.2, lo=0.0, hi=100.0,
                            doc="velocity noise strength: dv = sqrt(2 sigma h) xi per axis (m^2/s^3)")

    def _check(self):
        _ticks("dt_decision", self.dt_decision, self.dt_physics)
        if self.ctrl_latency > 0:
            _ticks("ctrl_latency", self.ctrl_latency, self.dt_physics)
        if self.tau_ctrl < self.dt_physics:
            raise ValueError(f"tau_ctrl must be >= dt_physics = {self.dt_physics} (got "
                             f"{self.tau_ctrl}): the controller's explicit Euler step overshoots "
                             "below it")


@dataclass(frozen=True)
class GPSConfig(_Section):
    """GPS error: Ornstein-Uhlenbeck processes sampled at the GPS rate, held in between."""

    gps_sigma: float = _p(1.0, lo=0.0, hi=1e3,
                          doc="stationary std of the position error per axis (m); 0 disables")
    gps_vel_sigma: float = _p(0.1, lo=0.0, hi=1e2,
                              doc="stationary std of the velocity error per axis (m/s)")
    gps_tau: float = _p(10.0, lo=0.0, lo_open=True, hi=TIME_MAX,
                        doc="correlation time of the position error (s)")
    gps_vel_tau: float = _p(1.0, lo=0.0, lo_open=True, hi=TIME_MAX,
                            doc="correlation time of the velocity error (s)")
    gps_rate: float = _p(5.0, lo=0.01, hi=RATE_MAX, doc="GPS update rate (Hz)")


@dataclass(frozen=True)
class RadioConfig(_Section):
    """Delayed, lossy, range-limited broadcast of every copter's GPS fix."""

    comm_rate: float = _p(10.0, lo=0.01, hi=RATE_MAX, doc="broadcast rate (Hz)")
    comm_range: float = _p(80.0, lo=0.0, hi=math.inf,
                           doc="range r_C within which a message is heard (m); inf allowed")
    comm_delay: float = _p(0.4, lo=0.0, hi=60.0,
                           doc="mean delay from GPS fix to reception t_del (s)")
    comm_jitter: float = _p(0.2, lo=0.0, hi=60.0,
                            doc="half-width of the uniform delay jitter (s); a message never "
                                "arrives before it is sent, so jitter beyond comm_delay is cut")
    comm_timeout: float | None = _p(None, lo=0.0, lo_open=True, hi=3600.0, optional=True,
                                    doc="messages older than this are forgotten (s); None = "
                                        "max(2, comm_delay + comm_jitter + 1)")
    comm_capacity: int = _p(128, lo=1, hi=4096, kind="int",
                            doc="senders a copter hears per broadcast (the nearest) and keeps "
                                "messages of (the latest heard); flocks up to comm_capacity + 1 "
                                "are never limited")
    packet_loss: float = _p(0.0, lo=0.0, hi=1.0, doc="loss probability at packet_loss_distance")
    packet_loss_distance: float | None = _p(None, lo=0.0, lo_open=True, hi=LENGTH_MAX,
                                            optional=True,
                                            doc="reference distance d_loss (m); None = comm_range")
    packet_loss_exponent: float = _p(0.0, lo=0.0, hi=16.0,
                                     doc="P(d) = packet_loss * (d / d_loss)**exponent; 0 = constant")
    outage_rate: float = _p(0.0, lo=0.0, hi=10.0,
                            doc="rate at which a copter's radio goes silent (1/s per copter)")
    outage_duration: float = _p(2.0, lo=0.0, lo_open=True, hi=3600.0,
                                doc="mean length of an outage, exponentially distributed (s)")

    @property
    def timeout(self) -> float:
        """The message timeout in force (``comm_timeout`` or its default)."""
        if self.comm_timeout is not None:
            return self.comm_timeout
        return max(2.0, self.comm_delay + self.comm_jitter + 1.0)

    def _check(self):
        if self.comm_timeout is not None and self.comm_timeout <= self.comm_delay + self.comm_jitter:
            raise ValueError(
                f"comm_timeout must be > comm_delay + comm_jitter = "
                f"{self.comm_delay + self.comm_jitter} (got {self.comm_timeout}); "
                "otherwise every message is forgotten before it arrives")


@dataclass(frozen=True)
class ArenaConfig(_Section):
    """Flight area: square, circle or ring-shaped area, optional obstacles."""

    arena_shape: str = _p("square", kind="str", choices=ARENA_SHAPES)
    arena_size: float = _p(200.0, lo=0.0, lo_open=True, hi=LENGTH_MAX,
                           doc="square: side length; circle and ring: outer radius (m)")
    arena_inner_radius: float = _p(0.0, lo=0.0, hi=LENGTH_MAX,
                                   doc="ring: inner radius (m)")
    arena_center: tuple | None = _p(None, kind="tuple", optional=True,
                                    doc="centre of the arena; None = origin")
    obstacle_circles: tuple = _p((), kind="tuple", doc="((centre, radius), ...)")
    obstacle_polygons: tuple = _p((), kind="tuple", doc="((vertex, vertex, vertex, ...), ...)")

    def _check(self):
        if self.arena_shape == "ring" and self.arena_inner_radius >= self.arena_size:
            raise ValueError(f"arena_inner_radius must be in [0, arena_size={self.arena_size}) "
                             f"for a ring (got {self.arena_inner_radius})")
        if self.arena_center is not None:
            object.__setattr__(self, "arena_center", _points("arena_center", [self.arena_center])[0])
        try:
            circles = tuple((_points("obstacle_circles", [c])[0], _real("obstacle_circles radii", r))
                            for c, r in self.obstacle_circles)
        except (TypeError, ValueError) as e:
            if isinstance(e, ValueError) and "obstacle_circles" in str(e):
                raise
            raise ValueError("obstacle_circles must be ((centre, radius), ...) "
                             f"(got {self.obstacle_circles!r})") from None
        for _, r in circles:
            if not 0.0 < r <= LENGTH_MAX:
                raise ValueError(f"obstacle_circles radii must be in (0, {LENGTH_MAX:g}] m (got {r!r})")
        object.__setattr__(self, "obstacle_circles", circles)
        polys = tuple(_points("obstacle_polygons", p, 2) for p in self.obstacle_polygons)
        object.__setattr__(self, "obstacle_polygons", polys)


@dataclass(frozen=True)
class TargetConfig(_Section):
    """What the flock tracks: nothing (arena centre), a point, a path, or a leader copter."""

    target_kind: str = _p("none", kind="str", choices=("none", "point", "path", "leader"))
    target_position: tuple | None = _p(None, kind="tuple", optional=True,
                                       doc="static target point (m); None = the arena centre")
    target_waypoints: tuple = _p((), kind="tuple",
                                 doc="waypoints of the path followed by a moving target or leader (m)")
    target_speed: float = _p(2.0, lo=0.0, lo_open=True, hi=SPEED_MAX,
                             doc="speed along the waypoint path (m/s)")
    target_loop: bool = _p(True, kind="bool", doc="repeat the path (closed polygon)")
    leader_tau: float = _p(1.0, lo=1e-3, hi=TIME_MAX,
                           doc="leader copter: time constant of its pursuit of the path point (s)")
    leader_collides: bool = _p(False, kind="bool",
                               doc="the leader flies at the flock's altitude, so its near passes "
                                   "count as collisions; by default it flies above the flock, as "
                                   "the paper's leader did")

    def _check(self):
        if self.target_position is not None:
            object.__setattr__(self, "target_position",
                               _points("target_position", [self.target_position])[0])
        object.__setattr__(self, "target_waypoints",
                           _points("target_waypoints", self.target_waypoints))
        if self.target_kind in ("path", "leader") and len(self.target_waypoints) < 2:
            raise ValueError(f"target_waypoints must hold at least 2 points for target_kind="
                             f"{self.target_kind!r} (got {len(self.target_waypoints)})")


@dataclass(frozen=True)
class TaskConfig(_Section):
    """Constants the flock is told (pre-loaded on the real copters): spacing, speeds, formation."""

    r0: float = _p(10.0, lo=0.0, lo_open=True, hi=1e4,
                   doc="preferred distance between neighbours r0 (m)")
    v_flock: float = _p(2.0, lo=0.0, hi=SPEED_MAX, doc="self-propelled flocking speed (m/s)")
    v0: float = _p(2.0, lo=0.0, hi=SPEED_MAX, doc="maximal target-tracking speed (m/s)")
    formation: str = _p("none", kind="str", choices=("none", *FORMATIONS))
    v_rot: float = _p(0.0, lo=0.0, hi=SPEED_MAX, doc="ring formation rotation speed (m/s)")
    target_radius: float | None = _p(None, lo=0.0, hi=LENGTH_MAX, optional=True,
                                     doc="radius around the target within which an agent is on "
                                         "station (m); None = the commanded shape's reach at "
                                         "the current r0: a line's half length, a ring's "
                                         "radius, else the packing radius of N disks of "
                                         "diameter r0")
    r0_schedule: tuple = _p((), kind="tuple",
                            doc="((time, r0), ...): r0 changes to each value at its time (s, m), "
                                "as the paper's pilots changed it by remote control; the current "
                                "r0 is then part of the observation")
    r0_range: tuple | None = _p(None, kind="tuple", optional=True,
                                doc="(low, high): r0 drawn uniformly for each episode, as an "
                                    "operator sets it (m); observed")
    v_flock_range: tuple | None = _p(None, kind="tuple", optional=True,
                                     doc="(low, high): v_flock drawn uniformly for each episode "
                                         "(m/s); observed")

    def _check(self):
        try:
            sched = tuple((_real("r0_schedule times", t), _real("r0_schedule values", r))
                          for t, r in self.r0_schedule)
        except (TypeError, ValueError) as e:
            if isinstance(e, ValueError) and "r0_schedule" in str(e):
                raise
            raise ValueError("r0_schedule must be ((time, r0), ...) "
                             f"(got {_shown(self.r0_schedule)})") from None
        times = [t for t, _ in sched]
        if any(not 0 <= t <= TIME_MAX for t in times) or times != sorted(times):
            raise ValueError(f"r0_schedule times must be in [0, {TIME_MAX:g}] s and increasing "
                             f"(got {times})")
        if any(not 0 < r <= 1e4 for _, r in sched):
            raise ValueError(f"r0_schedule values must be in (0, 1e4] m (got {[r for _, r in sched]})")
        object.__setattr__(self, "r0_schedule", sched)
        for name, hi in (("r0_range", 1e4), ("v_flock_range", SPEED_MAX)):
            value = getattr(self, name)
            if value is None:
                continue
            try:
                low, high = (_real(name, v) for v in value)
            except (TypeError, ValueError) as e:
                if isinstance(e, ValueError) and str(e).startswith(name):
                    raise
                raise ValueError(f"{name} must be (low, high) (got {_shown(value)})") from None
            if not 0 <= low <= high <= hi or (name == "r0_range" and low <= 0):
                raise ValueError(f"{name} must be (low, high) with {'0 <' if name == 'r0_range' else '0 <='}"
                                 f" low <= high <= {hi:g} (got {value!r})")
            object.__setattr__(self, name, (low, high))
        if self.r0_range is not None and self.r0_schedule:
            raise ValueError("r0_range and r0_schedule exclude each other: r0 is either drawn "
                             "for each episode or scheduled")

    def r0_at(self, t):
        """r0 at time(s) ``t`` (s): ``r0`` until the first scheduled change."""
        t = np.asarray(t, dtype=float)
        if not self.r0_schedule:
            return np.full(t.shape, self.r0)
        times = np.array([s[0] for s in self.r0_schedule])
        values = np.array([self.r0] + [s[1] for s in self.r0_schedule])
        return values[np.searchsorted(times, t + 1e-9, side="right")]

    def r0_now(self, t, drawn):
        """Each flock's current r0: the schedule's at its time ``t`` (s) where there is a
        schedule, else ``drawn``, the episode's own (drawn per episode or fixed)."""
        return self.r0_at(t) if self.r0_schedule else drawn


@dataclass(frozen=True)
class InitConfig(_Section):
    """Initial state: a jittered lattice of spacing init_spacing around init_center."""

    init_spacing: float = _p(10.0, lo=0.0, lo_open=True, hi=1e5,
                             doc="lattice spacing of the start positions (m)")
    init_jitter: float = _p(0.25, lo=0.0, hi=0.5, hi_open=True,
                            doc="uniform jitter of each start position, as a fraction of the spacing")
    init_center: tuple | None = _p(None, kind="tuple", optional=True,
                                   doc="centre of the start lattice; None = arena centre, or the "
                                       "target's start when there is a target")
    init_speed: float = _p(1.0, lo=0.0, hi=SPEED_MAX,
                           doc="initial speed in a uniformly random direction (m/s)")

    def _check(self):
        if self.init_center is not None:
            object.__setattr__(self, "init_center", _points("init_center", [self.init_center])[0])


@dataclass(frozen=True)
class RewardConfig(_Section):
    """Weights of the per-agent reward terms (see :mod:`flockenv.rewards`)."""

    w_phi: float = _p(1.0, lo=0.0, hi=WEIGHT_MAX,
                      doc="weight of the local velocity correlation Phi_i")
    w_collision: float = _p(1.0, lo=0.0, hi=WEIGHT_MAX,
                            doc="penalty per copter the agent is in collision with during the step")
    w_wall: float = _p(1.0, lo=0.0, hi=WEIGHT_MAX,
                       doc="penalty per obs_pos_scale of distance outside the flight area")
    w_speed: float = _p(0.0, lo=0.0, hi=WEIGHT_MAX,
                        doc="penalty on |speed - v_flock| / v_max (0 where v_flock is 0)")
    w_target: float = _p(0.0, lo=0.0, hi=WEIGHT_MAX,
                         doc="penalty per obs_pos_scale of distance beyond target_radius")
    w_spacing: float = _p(0.0, lo=0.0, hi=WEIGHT_MAX, added=True,
                          doc="penalty on |closest-neighbour distance - r0| / r0")
    w_formation: float = _p(0.0, lo=0.0, hi=WEIGHT_MAX, added=True,
                            doc="penalty per obs_pos_scale of distance from the commanded ring "
                                "(its radius) or line (the flock's best-fit line)")
    phi_radius: float | None = _p(None, lo=0.0, lo_open=True, hi=math.inf, optional=True,
                                  doc="neighbours within this true distance enter Phi_i (m); "
                                      "None = comm_range")


@dataclass(frozen=True)
class ObsConfig(_Section):
    """Observation layout and scales."""

    n_neighbors: int | None = _p(None, lo=0, hi=4096, kind="int", optional=True,
                                 doc="neighbour slots K; None = min(n_agents - 1, comm_capacity): "
                                     "every copter a copter keeps a message of")
    obs_pos_scale: float = _p(25.0, lo=1e-3, hi=LENGTH_MAX,
                              doc="positions and distances are divided by this (m)")
    obs_contract: bool = _p(False, kind="bool",
                            doc="every built-in field in every config, so one policy flies any: "
                                "a field the config lacks is 0 with its mask 0 (the target in a "
                                "self-propelled task too), and r0 and v_flock are observed")
    obs_frame: str = _p("world", kind="str", choices=("world", "episode", "agent"),
                        doc="'episode': observations and actions are in a frame turned by an "
                            "angle drawn for each episode (about the vertical axis), so no "
                            "world direction can be learned; 'agent': a frame of its own for "
                            "each agent; the physics is unchanged")
    obs_age_scale: float = _p(1.0, lo=1e-3, hi=TIME_MAX,
                              doc="message ages are divided by this (s)")


FAULT_KINDS = ("lost", "radio_off", "gps_jump", "gps_freeze")


@dataclass(frozen=True)
class FaultConfig(_Section):
    """Faults of single copters: scheduled, and random at given rates (seeded by the env).

    ``faults`` lists ``(agent, kind, start[, end])`` tuples or ``{"agent", "kind", "start",
    "end"}`` dicts (seconds; ``end`` defaults to the end of the episode).  Kinds:

    - ``lost``: the copter lands or fails at ``start`` and leaves the flock for good: it
      stops, falls silent, and is no longer an agent (PettingZoo: terminated).
    - ``radio_off``: it neither sends nor receives messages during the interval.
    - ``gps_jump``: its GPS fix is off by ``gps_jump_size`` metres in a random direction.
    - ``gps_freeze``: its GPS fix stops updating (it keeps reporting the last one).

    Faults switch on and off at decision times (every ``dt_decision``); random ones
    are drawn for the whole episode at reset from the flock's own generator.
    """

    faults: tuple = _p((), kind="tuple")
    fault_lost_fraction: float = _p(0.0, lo=0.0, hi=1.0,
                                    doc="share of the flock (rounded) lost at fault_lost_at")
    fault_lost_at: float = _p(30.0, lo=0.0, hi=TIME_MAX,
                              doc="time at which fault_lost_fraction of the flock is lost (s)")
    fault_rate_radio: float = _p(0.0, lo=0.0, hi=1.0,
                                 doc="random radio_off faults per copter per second")
    fault_rate_gps: float = _p(0.0, lo=0.0, hi=1.0,
                               doc="random GPS glitches (half jumps, half freezes) per copter per s")
    fault_rate_lost: float = _p(0.0, lo=0.0, hi=1.0,
                                doc="random losses per copter per second")
    fault_duration: float = _p(5.0, lo=0.0, lo_open=True, hi=TIME_MAX,
                               doc="mean length of a random radio or GPS fault, exponential (s)")
    gps_jump_size: float = _p(10.0, lo=0.0, hi=1e5,
                              doc="size of a gps_jump (m)")

    def _check(self):
        out = []
        for i, f in enumerate(self.faults):
            try:
                if isinstance(f, dict):
                    unknown = set(f) - {"agent", "kind", "start", "end"}
                    if unknown:
                        raise ValueError(f"unknown keys {sorted(unknown)}")
                    agent, kind, start, end = f["agent"], f["kind"], f["start"], f.get("end")
                else:
                    agent, kind, start, *rest = f
                    if len(rest) > 1:
                        raise ValueError("too many entries")
                    end = rest[0] if rest else None
            except (TypeError, ValueError, KeyError) as e:
                raise ValueError(f"faults[{i}] must be (agent, kind, start[, end]) or a dict with "
                                 f"agent, kind, start[, end] (got {_shown(f)}: {e})") from None
            if isinstance(agent, bool) or not isinstance(agent, int) or agent < 0:
                raise ValueError(f"faults[{i}] agent must be an integer >= 0 (got {agent!r})")
            if not isinstance(kind, str) or kind not in FAULT_KINDS:
                raise ValueError(f"faults[{i}] kind must be one of {list(FAULT_KINDS)} "
                                 f"(got {_shown(kind)})")
            start = _real(f"faults[{i}] start", start)
            end = math.inf if end is None else _real(f"faults[{i}] end", end)
            if not 0 <= start < end:
                raise ValueError(f"faults[{i}] needs 0 <= start < end (got start={start!r}, end={end!r})")
            out.append((agent, kind, start, end))
        object.__setattr__(self, "faults", tuple(out))


SECTIONS: dict[str, type] = {
    "physics": PhysicsConfig,
    "gps": GPSConfig,
    "radio": RadioConfig,
    "arena": ArenaConfig,
    "target": TargetConfig,
    "task": TaskConfig,
    "init": InitConfig,
    "reward": RewardConfig,
    "obs": ObsConfig,
    "faults": FaultConfig,
}

_TOP_FIELDS = ("scenario", "n_agents", "max_seconds", "r_collision")


def flat_keys() -> dict[str, str]:
    """Map every flat override key to the section that holds it ('' for top level)."""
    keys = {k: "" for k in _TOP_FIELDS}
    for sec, cls in SECTIONS.items():
        for f in fields(cls):
            assert f.name not in keys, f.name
            keys[f.name] = sec
    return keys


def _ticks(name: str, period: float, dt: float) -> int:
    """Number of physics steps in ``period``; it must be a whole multiple of ``dt``."""
    n = round(period / dt)
    if n < 1 or abs(n * dt - period) > 1e-9 * max(1.0, period):
        raise ValueError(f"{name} must be a positive whole multiple of dt_physics={dt} (got {period})")
    return int(n)


@dataclass(frozen=True)
class FlockConfig:
    """The complete, validated configuration of a flock environment."""

    scenario: str = "custom"
    n_agents: int = _p(10, lo=1, hi=100_000, kind="int", doc="number of controlled copters N")
    max_seconds: float = _p(60.0, lo=0.0, lo_open=True, hi=TIME_MAX,
                            doc="episode length in simulated seconds (truncation)")
    r_collision: float = _p(3.0, lo=0.0, lo_open=True, hi=1e3,
                            doc="pairs closer than this are in collision (m)")
    physics: PhysicsConfig = field(default_factory=PhysicsConfig)
    gps: GPSConfig = field(default_factory=GPSConfig)
    radio: RadioConfig = field(default_factory=RadioConfig)
    arena: ArenaConfig = field(default_factory=ArenaConfig)
    target: TargetConfig = field(default_factory=TargetConfig)
    task: TaskConfig = field(default_factory=TaskConfig)
    init: InitConfig = field(default_factory=InitConfig)
    reward: RewardConfig = field(default_factory=RewardConfig)
    obs: ObsConfig = field(default_factory=ObsConfig)
    faults: FaultConfig = field(default_factory=FaultConfig)
    #: the scenario's own parameters (its task's ``params``,
    #: :func:`flockenv.scenarios.param_specs`), as sorted (name, value) pairs
    params: tuple = ()

    def __post_init__(self):
        if not isinstance(self.scenario, str):
            raise ValueError(f"scenario must be a string (got {self.scenario!r})")
        self._check_params()
        for f in fields(self):
            if f.name in SECTIONS and not isinstance(getattr(self, f.name), SECTIONS[f.name]):
                raise ValueError(f"{f.name} must be a {SECTIONS[f.name].__name__} "
                                 f"(got {type(getattr(self, f.name)).__name__})")
            _check_field(self, f)
        dt = self.physics.dt_physics
        # Derived schedule; raises if a period is not a whole number of physics steps.
        _ticks("1 / gps_rate", 1.0 / self.gps.gps_rate, dt)
        _ticks("1 / comm_rate", 1.0 / self.radio.comm_rate, dt)
        if self.n_steps < 1:
            raise ValueError(f"max_seconds must be >= dt_decision={self.physics.dt_decision} "
                             f"(got {self.max_seconds})")
        d = self.physics.dim
        for name, value in (("arena_center", self.arena.arena_center),
                            ("init_center", self.init.init_center),
                            ("target_position", self.target.target_position)):
            if value is not None and len(value) != d:
                raise ValueError(f"{name} must have dim={d} coordinates (got {value!r})")
        for i, p in enumerate(self.target.target_waypoints):
            if len(p) != d:
                raise ValueError(f"target_waypoints[{i}] must have dim={d} coordinates (got {p!r})")
        for c, _ in self.arena.obstacle_circles:
            if len(c) != d:
                raise ValueError(f"obstacle_circles centres must have dim={d} coordinates (got {c!r})")
        if self.arena.obstacle_polygons and d != 2:
            raise ValueError(f"obstacle_polygons need dim=2 (got dim={d})")
        for i, (agent, *_rest) in enumerate(self.faults.faults):
            if agent >= self.n_agents:
                raise ValueError(f"faults[{i}] agent must be in [0, n_agents - 1 = {self.n_agents - 1}] "
                                 f"(got {agent})")
        f = self.faults
        expected = (f.fault_rate_radio + f.fault_rate_gps + f.fault_rate_lost) * self.max_seconds \
            * self.n_agents
        if expected > MAX_RANDOM_FAULTS:
            raise ValueError(
                f"fault_rate_radio + fault_rate_gps + fault_rate_lost = "
                f"{f.fault_rate_radio + f.fault_rate_gps + f.fault_rate_lost:g} per copter per s "
                f"would draw about {expected:.3g} random faults an episode of {self.n_agents} "
                f"copters and max_seconds={self.max_seconds:g}; at most {MAX_RANDOM_FAULTS:g} "
                "are allowed: lower the rates")
        k = self.obs.n_neighbors
        if k is not None and k > self.n_agents - 1:
            raise ValueError(f"n_neighbors must be in [0, n_agents - 1 = {self.n_agents - 1}] (got {k})")
        self.make_arena()  # building the geometry validates what is left of the arena

    def _check_params(self) -> None:
        specs = param_specs(self.scenario)
        try:
            given = dict(self.params)
        except (TypeError, ValueError):
            raise ValueError(f"params must be (name, value) pairs (got {self.params!r})") from None
        unknown = set(given) - set(specs)
        if unknown:
            raise ValueError(f"unknown parameter(s) {sorted(unknown)} for scenario "
                             f"{self.scenario!r} (its own: {sorted(specs) or 'none'})")
        values = {k: check_value(k, given.get(k, m["default"]), m) for k, m in specs.items()}
        object.__setattr__(self, "params", tuple(sorted(values.items())))

    def param(self, name: str):
        """The value of the scenario's own parameter ``name``."""
        for k, v in self.params:
            if k == name:
                return v
        raise KeyError(f"scenario {self.scenario!r} has no parameter {name!r}")

    # ----------------------------------------------------------------- derived
    @property
    def ticks_per_decision(self) -> int:
        return _ticks("dt_decision", self.physics.dt_decision, self.physics.dt_physics)

    @property
    def gps_ticks(self) -> int:
        return _ticks("1 / gps_rate", 1.0 / self.gps.gps_rate, self.physics.dt_physics)

    @property
    def comm_ticks(self) -> int:
        return _ticks("1 / comm_rate", 1.0 / self.radio.comm_rate, self.physics.dt_physics)

    @property
    def n_steps(self) -> int:
        """Decisions per episode (the episode is truncated after this many steps)."""
        return int(math.floor(self.max_seconds / self.physics.dt_decision + 1e-9))

    @property
    def n_leaders(self) -> int:
        return 1 if self.target.target_kind == "leader" else 0

    @property
    def n_neighbors(self) -> int:
        """Neighbour slots K: ``n_neighbors``, or by default every copter a copter can hold
        a message of, ``min(n_agents - 1, comm_capacity)`` (so no heard neighbour is dropped,
        and the observation stays small in large flocks)."""
        k = self.obs.n_neighbors
        return min(self.n_agents - 1, self.radio.comm_capacity) if k is None else k

    @property
    def phi_radius(self) -> float:
        r = self.reward.phi_radius
        return self.radio.comm_range if r is None else r

    @property
    def target_radius(self) -> float:
        r = self.task.target_radius
        if r is not None:
            return r
        return float(station_radius(self.task.r0, self.n_agents, self.task.formation))

    @property
    def center(self) -> tuple:
        c = self.arena.arena_center
        return (0.0,) * self.physics.dim if c is None else c

    @property
    def target_position(self) -> tuple:
        """The static target point (the arena centre unless set)."""
        p = self.target.target_position
        return self.center if p is None else p

    def make_arena(self):
        from flockenv.geometry import Arena
        a = self.arena
        inner = a.arena_inner_radius if a.arena_shape == "ring" else 0.0  # unused otherwise
        return Arena(shape=a.arena_shape, size=a.arena_size, inner_radius=inner,
                     center=self.center, obstacle_circles=a.obstacle_circles,
                     obstacle_polygons=a.obstacle_polygons)

    def make_path(self):
        """The waypoint path of a moving target or leader, or None."""
        from flockenv.geometry import WaypointPath
        t = self.target
        if t.target_kind not in ("path", "leader"):
            return None
        return WaypointPath(waypoints=t.target_waypoints, speed=t.target_speed, loop=t.target_loop)

    # --------------------------------------------------------------- overrides
    def replace(self, **overrides: Any) -> "FlockConfig":
        """A new validated config with flat overrides applied (``cfg.replace(comm_delay=1.0)``)."""
        keys = flat_keys()
        own = param_specs(overrides.get("scenario", self.scenario))
        per_section: dict[str, dict] = {}
        top: dict[str, Any] = {}
        # a scenario's own parameters stay with it (another scenario starts from its defaults)
        params = {k: v for k, v in self.params if k in own}
        for k, v in overrides.items():
            if k in SECTIONS and isinstance(v, SECTIONS[k]):
                top[k] = v
                continue
            if k in own:
                params[k] = v
                continue
            if k == "params":  # all of them at once (a config's to_dict)
                try:
                    params.update(dict(v))
                except (TypeError, ValueError):
                    raise ValueError(f"params must be (name, value) pairs (got {v!r})") from None
                continue
            if k not in keys:
                keys = {**keys, **dict.fromkeys(own, "")}
                close = difflib.get_close_matches(k, keys, n=3)
                hint = f"; did you mean {', '.join(close)}?" if close else ""
                raise ValueError(f"unknown config parameter {k!r}{hint} "
                                 f"(valid: {', '.join(sorted(keys))})")
            sec = keys[k]
            if sec:
                per_section.setdefault(sec, {})[k] = v
            else:
                top[k] = v
        for sec, kw in per_section.items():
            top[sec] = dataclasses.replace(top.get(sec, getattr(self, sec)), **kw)
        top["params"] = tuple(sorted(params.items()))
        return dataclasses.replace(self, **top)

    def to_dict(self) -> dict:
        """A JSON-serialisable nested dict of every value (recorded beside results), less the
        fields added after the published suites while they are at their default, where
        they change nothing: a config of those suites is recorded, pinned
        (:mod:`flockenv.benchmark.pin`) and matched by ``--reuse`` as it was."""
        out = dataclasses.asdict(self)
        for sec in SECTIONS:
            for f in dataclasses.fields(SECTIONS[sec]):
                if f.metadata.get("added") and out[sec][f.name] == f.default:
                    del out[sec][f.name]
        return out

    def flat(self) -> dict:
        """Every parameter as a flat ``{key: value}`` dict, the form ``replace`` accepts."""
        out = {k: getattr(self, k) for k in _TOP_FIELDS}
        for sec in SECTIONS:
            out.update(dataclasses.asdict(getattr(self, sec)))
        out.update(self.params)
        return out


def make_config(scenario: str = "flocking", **overrides) -> FlockConfig:
    """The validated config of ``scenario`` with flat keyword ``overrides`` applied.

    >>> cfg = make_config("flocking", comm_delay=1.0, n_agents=20)
    """
    return FlockConfig(scenario=scenario).replace(**{**scenario_defaults(scenario), **overrides})


def register(name: str, defaults: dict, description: str = "", task: type = Task) -> None:
    """Register a scenario of your own code: ``make_config(name)`` then applies ``defaults``
    to the base config, and ``task`` (a :class:`~flockenv.task.Task` subclass) adds its
    fields, terms, parameters and hooks.  Checked now, so that a bad scenario fails here
    and not at first use: its parameters must not clash with the core config's keys, their
    defaults must be in their ranges, and its config must validate; a scenario that fails
    is not registered."""
    _add_scenario(name, defaults, description, task)
    try:
        clash = set(task.params) & set(flat_keys())
        if clash:
            raise ValueError(f"scenario parameters {sorted(clash)} clash with core config keys")
        for key, m in task.params.items():
            check_value(key, m["default"], m)
        make_config(name)
    except ValueError:
        unregister(name)
        raise
