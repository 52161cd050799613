"""The benchmark's suites: small declarative tables of conditions, named and versioned.

A condition is a scenario, the overrides in which it differs from it, and its own
evaluation seeds.  Seeds are split once for all suites:

- root seeds below :data:`EVAL_SEED_BASE` (10,000) are for training and tuning (``flockenv
  train --seed s --num-envs n`` flies the root seeds ``s .. s + n - 1``);
- condition ``k`` (its place in the table, from 0) of a suite evaluates on the root seeds
  ``10,000 + 1,000 k + (0 .. n - 1)``, one episode each (the first episode of that root,
  as every interface flies it), so no two conditions share a seed and no seed is one a
  policy was trained or tuned on.

A published suite never changes: a new condition, a new length or a new seed count is a
new version.  Every scored condition flies with ``obs_contract=True`` (one observation
layout everywhere, the arena-centre target masked out in self-propelled tasks, r0 and
v_flock observed) and ``obs_frame="agent"`` (each copter observes and acts in a frame of
its own, turned by an angle drawn per episode): neither a world-direction route nor a
time-based manoeuvre can keep a flock together; only the neighbours can.  The two
controls fly in the world frame (``obs_frame="world"``), to show what a policy does when a
world direction is there to be used.
"""

from __future__ import annotations

import dataclasses
import fnmatch
from dataclasses import dataclass, field

__all__ = ["Condition", "Suite", "SUITES", "EVAL_SEED_BASE", "SEED_STRIDE", "get_suite",
           "CONTROL_RADIO", "CONTROL_ROUTE", "V1", "V2", "DEFAULT_SUITE"]

#: Root seeds below this are for training and tuning; evaluation seeds start here.
EVAL_SEED_BASE = 10_000
#: Seeds reserved for each condition (so a condition has at most this many).
SEED_STRIDE = 1_000
#: The two kinds of control (:attr:`Condition.control`).
CONTROL_RADIO, CONTROL_ROUTE = "radio-off", "shared-route"


@dataclass(frozen=True)
class Condition:
    """One row of a suite.

    ``seconds``: the episode length (None: the suite's); ``seeds``: how many seeds it
    always flies, whatever the run asks (None: the suite's count, or the run's): the route
    control names its own, on which its heading test is calibrated; ``quick``: part of the
    ``--quick`` subset; ``control``: :data:`CONTROL_RADIO` or :data:`CONTROL_ROUTE` for a
    control (flown in the world frame, not scored against the law, read for the shortcut
    flags); ``note``: what the condition tests, for the scorecard.
    """

    name: str
    group: str
    scenario: str = "flocking"
    overrides: dict = field(default_factory=dict)
    seconds: float | None = None
    seeds: int | None = None
    quick: bool = False
    control: str | None = None
    note: str = ""


@dataclass(frozen=True)
class Suite:
    """A named, versioned table of conditions and the run lengths it is flown with."""

    name: str
    version: str
    conditions: tuple
    seeds: int            # seeds per condition
    seconds: float        # episode length of a condition that names none
    quick_seeds: int      # --quick: seeds per condition (the route control keeps its own)
    quick_seconds: float  # --quick: episode length of every condition
    #: what is scored: "v1" (order and collisions, :data:`flockenv.evaluation.fly.SCORES`)
    #: or "task" (the whole task, :data:`flockenv.scoring.SCORES`, and win rule v2)
    scores: str = "v1"
    #: the analytic references a run flies by default (the first is the paper's law)
    references: tuple = ("vasarhelyi",)

    def __post_init__(self):
        names = [c.name for c in self.conditions]
        if len(set(names)) != len(names):
            raise ValueError(f"suite {self.version}: condition names must be unique")
        for c in self.conditions:
            if (c.seeds or self.seeds) > SEED_STRIDE:
                raise ValueError(f"suite {self.version}: condition {c.name} asks for more than "
                                 f"{SEED_STRIDE} seeds")
        if self.scores not in ("v1", "task"):
            raise ValueError(f"suite {self.version}: scores must be 'v1' or 'task' (got {self.scores!r})")
        kinds = sorted(c.control for c in self.conditions if c.control)
        if kinds != sorted((CONTROL_RADIO, CONTROL_ROUTE)):
            raise ValueError(f"suite {self.version} must hold one {CONTROL_RADIO} and one "
                             f"{CONTROL_ROUTE} control (got {kinds})")

    @property
    def label(self) -> str:
        return f"{self.name} {self.version}"

    def index(self, name: str) -> int:
        """The place of condition ``name`` in the table (its seed block)."""
        for k, c in enumerate(self.conditions):
            if c.name == name:
                return k
        raise ValueError(f"suite {self.version} has no condition {name!r}")

    def control(self, kind: str) -> Condition:
        return next(c for c in self.conditions if c.control == kind)

    def seeds_of(self, condition: Condition, quick: bool = False, n: int | None = None) -> list:
        """The evaluation seeds of ``condition``: the first of its block, as many as the
        condition names, else ``n``, else the suite's count (fewer with ``quick``)."""
        if n is not None and not 1 <= n <= SEED_STRIDE:
            raise ValueError(f"seeds must be in [1, {SEED_STRIDE}] (got {n})")
        n = condition.seeds or n or (self.quick_seeds if quick else self.seeds)
        start = EVAL_SEED_BASE + SEED_STRIDE * self.index(condition.name)
        return list(range(start, start + n))

    def seconds_of(self, condition: Condition, quick: bool = False) -> float:
        if quick:
            return self.quick_seconds
        return condition.seconds or self.seconds

    def overrides_of(self, condition: Condition, quick: bool = False,
                     seconds: float | None = None) -> dict:
        """The config overrides ``condition`` flies with: the contract, its frame, its own
        values and the episode length (``seconds`` replaces it)."""
        frame = "world" if condition.control else "agent"
        return {"obs_contract": True, "obs_frame": frame, **condition.overrides,
                "max_seconds": seconds or self.seconds_of(condition, quick)}

    def select(self, patterns: str | None = None, quick: bool = False) -> list:
        """The conditions to fly: those matching any of the comma-separated shell
        ``patterns`` (by name or group; all when None), of the quick subset with
        ``quick``; the two controls always, since the shortcut flags read them."""
        wanted = [p.strip() for p in (patterns or "*").split(",") if p.strip()]
        if not wanted:
            raise ValueError(f"--conditions must name at least one pattern (got {patterns!r})")
        chosen = [c for c in self.conditions
                  if (c.quick or not quick) and any(fnmatch.fnmatchcase(c.name, p)
                                                    or fnmatch.fnmatchcase(c.group, p)
                                                    for p in wanted)]
        if not [c for c in chosen if not c.control]:
            names = ", ".join(c.name for c in self.conditions if c.quick or not quick)
            raise ValueError(f"--conditions {patterns!r} matches no scored condition of suite "
                             f"{self.version}{' --quick' if quick else ''} (its conditions: {names})")
        return [c for c in self.conditions if c in chosen or c.control]


def _c(name, group, scenario="flocking", note="", **kw) -> Condition:
    fields_ = {k: kw.pop(k) for k in ("seconds", "seeds", "quick", "control") if k in kw}
    return Condition(name=name, group=group, scenario=scenario, overrides=kw, note=note, **fields_)


_OBSTACLE = dict(arena_size=120.0, init_center=(-35.0, 0.0), obstacle_circles=(((15.0, 0.0), 15.0),))

#: Suite v1.  Its order is its seed blocks: append, never reorder (a change is a new version).
V1 = Suite(
    name="flockenv-suite", version="v1", seeds=16, seconds=120.0, quick_seeds=4,
    quick_seconds=60.0,
    conditions=(
        _c("nominal", "nominal", quick=True,
           note="the flocking scenario: 10 copters, 200 m square, 0.4 s delay, 1 m GPS error"),
        _c("delay-0", "delay", comm_delay=0.0, comm_jitter=0.0, note="radio delay 0 s"),
        _c("delay-0.5", "delay", comm_delay=0.5, note="radio delay 0.5 s (± 0.2 s)"),
        _c("delay-1", "delay", comm_delay=1.0, note="radio delay 1 s (± 0.2 s)"),
        _c("delay-1.5", "delay", comm_delay=1.5, note="radio delay 1.5 s (± 0.2 s)"),
        _c("delay-2", "delay", comm_delay=2.0, quick=True, note="radio delay 2 s (± 0.2 s)"),
        _c("gps-0", "gps", gps_sigma=0.0, note="no GPS position error"),
        _c("gps-2", "gps", gps_sigma=2.0, note="GPS position error σ 2 m"),
        _c("gps-4", "gps", gps_sigma=4.0, quick=True, note="GPS position error σ 4 m"),
        _c("noise-0.8", "noise", noise_sigma=0.8, note="velocity noise σ 0.8 m²/s³ (4x)"),
        _c("loss-25", "radio", packet_loss=0.25, note="25 % of messages lost"),
        _c("loss-50", "radio", packet_loss=0.5, note="50 % of messages lost"),
        _c("outages", "radio", outage_rate=0.05, outage_duration=2.0,
           note="radios go silent at 0.05 /s per copter for 2 s on average"),
        _c("size-5", "size", n_agents=5, note="5 copters"),
        _c("size-30", "size", n_agents=30, note="30 copters (nominal is the 10-copter point)"),
        _c("size-100", "size", n_agents=100, note="100 copters"),
        _c("open-space", "arena", arena_shape="none", quick=True,
           note="no walls, no target: nothing but the neighbours to fly by"),
        _c("square-80", "arena", arena_size=80.0, note="80 m square"),
        _c("circle-40", "arena", arena_shape="circle", arena_size=40.0, note="circle of radius 40 m"),
        _c("ring", "arena", scenario="ring-arena",
           note="ring-shaped area r_in 15 m, r_out 45 m (the paper's Fig. 7 arena)"),
        _c("obstacle", "arena", **_OBSTACLE,
           note="120 m square with a 15 m radius pillar in the flock's way"),
        _c("dense-start", "start", init_spacing=3.0, quick=True,
           note="take-off on a 3 m lattice (the collision distance)"),
        _c("sparse-start", "start", init_spacing=25.0, note="take-off on a 25 m lattice"),
        _c("r0-drawn", "commands", r0_range=(6.0, 16.0), quick=True,
           note="r0 drawn per episode in [6, 16] m, observed"),
        _c("speed-drawn", "commands", v_flock_range=(1.0, 4.0),
           note="v_flock drawn per episode in [1, 4] m/s, observed"),
        _c("long-flight", "long", seconds=600.0, note="600 s flights"),
        _c("tracking", "formation", scenario="tracking",
           note="grid formation around a target moving on a 60 m x 40 m rectangle"),
        _c("fig5-grid", "formation", scenario="fig5", seconds=270.0,
           note="the paper's Fig. 5: a grid behind a leader, two laps (270 s)"),
        _c("fig6-ring", "formation", scenario="fig6-ring", seconds=360.0,
           note="the paper's Fig. 6: a rotating ring behind a leader, r0 stepped 7-17-7 m"),
        _c("lost-30", "faults", fault_lost_fraction=0.3, fault_lost_at=60.0,
           note="30 % of the flock lost at 60 s"),
        _c("radio-faults", "faults", fault_rate_radio=0.01, fault_duration=10.0,
           note="members' radios off (0.01 /s per copter, 10 s on average)"),
        _c("gps-jumps", "faults", gps_jump_size=10.0,
           faults=((0, "gps_jump", 20.0, 30.0), (3, "gps_jump", 50.0, 60.0),
                   (6, "gps_jump", 80.0, 90.0), (9, "gps_jump", 100.0, 110.0)),
           note="four members' GPS fixes jump 10 m for 10 s each"),
        _c("radio-off", "controls", control=CONTROL_RADIO, quick=True, comm_range=0.001,
           note="control: no neighbour is heard, so a flocking policy's order must collapse"),
        _c("shared-route", "controls", control=CONTROL_ROUTE, quick=True, seeds=16,
           arena_shape="none",
           note="control: open space, random initial headings; self-organised order picks "
                "a new heading in every episode"),
    ),
)


def _quick(condition: Condition, quick: bool) -> Condition:
    return dataclasses.replace(condition, quick=quick)


#: v2's quick subset among v1's conditions (v1's quick flags are v1's)
_V2_QUICK = ("nominal", "delay-2", "open-space", "r0-drawn", "speed-drawn", "tracking",
             "fig5-grid", "radio-off", "shared-route")
_FIELD = dict(obstacle_circles=(((45.0, 0.0), 8.0), ((-40.0, 45.0), 8.0), ((5.0, 60.0), 8.0),
                                ((-10.0, -55.0), 8.0), ((-60.0, -30.0), 8.0),
                                ((60.0, -60.0), 8.0), ((55.0, 55.0), 8.0)))

#: Suite v2: the whole task.  v1's conditions (the same configs, in the same order, so the
#: same seed blocks), then what v1 lacks; scored by every score of :mod:`flockenv.scoring`
#: that a condition has, under win rule v2, against the analytic references.  Its order is
#: its seed blocks: append, never reorder.
V2 = Suite(
    name="flockenv-suite", version="v2", seeds=16, seconds=120.0, quick_seeds=4,
    quick_seconds=60.0, scores="task",
    references=("vasarhelyi", "vasarhelyi2018", "vasarhelyi-tuned", "vasarhelyi2018-tuned"),
    conditions=tuple(_quick(c, c.name in _V2_QUICK) for c in V1.conditions) + (
        _c("fig6-line", "formation", scenario="fig6-line", seconds=360.0,
           note="the paper's Fig. 6: a line behind a leader, r0 stepped 7-17-7 m"),
        _c("tracking-fast", "formation", scenario="tracking", target_speed=4.0,
           note="tracking a target twice as fast (4 m/s) on the 60 m x 40 m rectangle"),
        _c("obstacle-field", "arena", **_FIELD,
           note="200 m square with seven pillars of radius 8 m scattered in it"),
        _c("predator", "predator", scenario="predator",
           note="a predator at 3 m/s hunts the nearest copter; seen within 40 m"),
        _c("size-1000", "size", n_agents=1000, arena_size=600.0, seconds=60.0, seeds=3,
           note="1,000 copters in a 600 m square, 60 s, 3 seeds"),
        _c("flight-3d", "dimension", dim=3,
           note="3D flight (dim=3): the 200 m cube; a model trained in 2D cannot fly it"),
    ),
)

SUITES = {V1.version: V1, V2.version: V2}
#: The suite ``flockenv benchmark`` flies unless told otherwise.
DEFAULT_SUITE = V2.version


def get_suite(version: str = DEFAULT_SUITE) -> Suite:
    if version not in SUITES:
        raise ValueError(f"--suite must be one of {list(SUITES)} (got {version!r})")
    return SUITES[version]
