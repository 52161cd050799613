"""The search space of ``flockenv tune`` and how a run is sized: each law's box of
parameters (:data:`BOXES`), its map onto the unit cube CMA-ES searches, the mixture of
suite v2 conditions a candidate flies (:data:`MIXTURE`) and the training seeds it flies
them on (:func:`training_seeds`)."""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

import numpy as np

from flockenv.baselines.vasarhelyi import VasarhelyiParams
from flockenv.baselines.vasarhelyi2018 import Vasarhelyi2018Params
from flockenv.benchmark.suite import EVAL_SEED_BASE
from flockenv.benchmark.suites import V2

__all__ = ["BOXES", "MIXTURE", "QUICK_MIXTURE", "Plan", "FULL", "QUICK", "SIGMA0",
           "TUNE_SEED_BASE", "TUNE_SEED_STRIDE", "plan_of", "training_seeds", "to_params",
           "to_unit", "start"]

#: The searched box of each law: parameter -> (low, high, scale).  It holds the law's
#: defaults, and for the 2014 law what a scouting run found good (C_frict 154 m²/s, r1
#: 0.87 r0, r2 1.47 r0, Δt 0.5 s, τ 0.36 s, wall margin 13.6 m).
BOXES = {
    "vasarhelyi": {
        "D": (0.1, 10.0, "log"),
        "C_frict": (2.0, 400.0, "log"),
        "r1_frac": (0.1, 2.0, "log"),
        "r2_frac": (0.1, 3.0, "log"),
        "C_shill": (0.2, 20.0, "log"),
        "dt_pred": (0.1, 3.0, "log"),
        "tau": (0.1, 3.0, "log"),
        "wall_margin": (0.0, 30.0, "linear"),
    },
    "vasarhelyi2018": {
        "r0_rep": (2.0, 40.0, "linear"),
        "p_rep": (0.01, 2.0, "log"),
        "r0_frict": (5.0, 200.0, "log"),
        "C_frict": (0.01, 1.0, "log"),
        "v_frict": (0.05, 5.0, "log"),
        "p_frict": (0.3, 20.0, "log"),
        "a_frict": (0.3, 20.0, "log"),
        "r0_shill": (0.0, 20.0, "linear"),
        "v_shill": (1.0, 30.0, "linear"),
        "p_shill": (0.3, 20.0, "log"),
        "a_shill": (0.3, 20.0, "log"),
    },
}
#: Each law's parameter dataclass, which checks every value of its box.
_PARAMS = {"vasarhelyi": VasarhelyiParams, "vasarhelyi2018": Vasarhelyi2018Params}
_SCALES = ("log", "linear")

#: The suite v2 conditions a candidate flies (a full run), and those of ``--quick``.
MIXTURE = ("nominal", "delay-1", "delay-2", "size-30", "square-80", "open-space")
QUICK_MIXTURE = ("nominal", "delay-2")
#: Condition ``k`` of suite v2 (its place in the table) is tuned on the root seeds
#: ``TUNE_SEED_BASE + TUNE_SEED_STRIDE k + (0 .. n - 1)``: training seeds, below the
#: evaluation seeds of every suite.
TUNE_SEED_BASE = 5_000
TUNE_SEED_STRIDE = 100
#: CMA-ES's initial step, in the unit cube.
SIGMA0 = 0.25


def _check_boxes() -> None:
    """Every box names parameters of its law, with ends the law's dataclass accepts."""
    for law, box in BOXES.items():
        fields = {f.name for f in dataclasses.fields(_PARAMS[law])}
        for name, (low, high, scale) in box.items():
            if name not in fields:
                raise ValueError(f"BOXES[{law!r}]: {name!r} is no parameter of {law}")
            if scale not in _SCALES or not low < high or (scale == "log" and low <= 0):
                raise ValueError(f"BOXES[{law!r}][{name!r}]: need low < high, scale in "
                                 f"{list(_SCALES)}, low > 0 on a log scale (got {low, high, scale})")
            for end in (low, high):
                _PARAMS[law](**{name: end})


_check_boxes()


@dataclass(frozen=True)
class Plan:
    """How a run is sized: the suite v2 ``conditions`` of its mixture, ``seeds`` per
    condition, the flights' length ``seconds``, CMA-ES's ``popsize`` and the number of
    ``generations``."""

    conditions: tuple
    seeds: int
    seconds: float
    popsize: int
    generations: int

    def __post_init__(self):
        if not self.conditions:
            raise ValueError("the mixture must name at least one condition")
        for name in self.conditions:
            condition = V2.conditions[V2.index(name)]
            if condition.control:
                raise ValueError(f"condition {name!r} is a control, which no law is tuned on")
        if not 1 <= self.seeds <= TUNE_SEED_STRIDE:
            raise ValueError(f"seeds per condition must be in [1, {TUNE_SEED_STRIDE}] "
                             f"(got {self.seeds})")
        if not self.seconds > 0:
            raise ValueError(f"seconds must be > 0 (got {self.seconds})")
        if self.popsize < 2:
            raise ValueError(f"--popsize must be >= 2 (got {self.popsize})")
        if self.generations < 1:
            raise ValueError(f"--generations must be >= 1 (got {self.generations})")


#: A full run: 6 conditions, 4 seeds each, 90 s flights; one evaluation of the 2014 law
#: is about 2 CPU-seconds (measured on a 2-core machine), so 80 generations of 12 are
#: about half a CPU-hour.
FULL = Plan(conditions=MIXTURE, seeds=4, seconds=90.0, popsize=12, generations=80)
#: ``--quick``: a run of a few minutes.
QUICK = Plan(conditions=QUICK_MIXTURE, seeds=2, seconds=30.0, popsize=6, generations=3)


def plan_of(quick: bool = False, generations: int | None = None,
            popsize: int | None = None) -> Plan:
    """:data:`FULL` or :data:`QUICK`, with ``generations`` and ``popsize`` where given."""
    base = QUICK if quick else FULL
    return dataclasses.replace(base, generations=base.generations if generations is None
                               else generations, popsize=base.popsize if popsize is None else popsize)


def training_seeds(plan: Plan) -> dict:
    """Condition name -> the root seeds it is tuned on (:data:`TUNE_SEED_BASE`)."""
    out = {}
    for name in plan.conditions:
        first = TUNE_SEED_BASE + TUNE_SEED_STRIDE * V2.index(name)
        out[name] = list(range(first, first + plan.seeds))
        assert out[name][-1] < EVAL_SEED_BASE, f"{name}: a tuning seed is an evaluation seed"
    return out


def _box(policy: str) -> dict:
    if policy not in BOXES:
        raise ValueError(f"POLICY must be one of {list(BOXES)} (got {policy!r})")
    return BOXES[policy]


def to_params(policy: str, x) -> dict:
    """The parameters of the point ``x`` of the unit cube (clipped into it)."""
    out = {}
    for u, (name, (low, high, scale)) in zip(np.clip(np.asarray(x, float), 0.0, 1.0),
                                             _box(policy).items()):
        if scale == "log":
            out[name] = float(math.exp(math.log(low) + u * (math.log(high) - math.log(low))))
        else:
            out[name] = float(low + u * (high - low))
    return out


def _unit(policy: str, name: str, value: float) -> float:
    """The unit-cube coordinate of parameter ``name`` at ``value`` (clipped)."""
    low, high, scale = _box(policy)[name]
    if scale == "log":
        u = (math.log(value) - math.log(low)) / (math.log(high) - math.log(low))
    else:
        u = (value - low) / (high - low)
    return min(max(u, 0.0), 1.0)


def to_unit(policy: str, params: dict) -> list:
    """The point of the unit cube of ``params`` (a value for every parameter of the box)."""
    return [_unit(policy, name, params[name]) for name in _box(policy)]


def start(policy: str) -> list:
    """Where the search starts: the law's defaults in the unit cube (the middle of the
    box for a parameter whose default is left to a rule, such as the 2014 law's r1)."""
    defaults = _PARAMS[policy]()
    return [0.5 if getattr(defaults, name) is None else _unit(policy, name, getattr(defaults, name))
            for name in _box(policy)]
