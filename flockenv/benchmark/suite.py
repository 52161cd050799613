"""What a benchmark suite is: a small declarative table of conditions, named and versioned
(the suites themselves are modules of :mod:`flockenv.benchmark.suites`, one a file).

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

__all__ = ["Condition", "Suite", "condition", "with_quick", "EVAL_SEED_BASE", "SEED_STRIDE",
           "CONTROL_RADIO", "CONTROL_ROUTE"]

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


def condition(name, group, scenario="flocking", note="", **kw) -> Condition:
    """A :class:`Condition`: ``seconds``, ``seeds``, ``quick`` and ``control`` as its
    fields, every other keyword a config override."""
    fields_ = {k: kw.pop(k) for k in ("seconds", "seeds", "quick", "control") if k in kw}
    return Condition(name=name, group=group, scenario=scenario, overrides=kw, note=note, **fields_)


def with_quick(condition: Condition, quick: bool) -> Condition:
    """``condition`` with its ``--quick`` flag set to ``quick`` (a later suite's own subset)."""
    return dataclasses.replace(condition, quick=quick)
