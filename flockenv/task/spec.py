"""What a task is made of: observation fields, reward terms, and a scenario's hooks.

An observation is a flat float32 vector of **fields**; a reward is a sum of weighted
**terms**.  Each is a small registered object that says its name, its size (or weight),
when the config enables it, and what it holds.  The observation layout, the reward
table, the metric columns and the docs' tables are all derived from these objects, so no
index is written by hand.  The built-in fields and terms (:mod:`flockenv.task.fields`,
:mod:`flockenv.task.terms`) are filled by fused compiled loops for speed; a scenario's
own (:class:`Task`) are plain batched numpy functions.

A scenario module may add a :class:`Task` with fields, terms, per-episode state, reset
and step logic and metrics of its own, over the shared core: see
:mod:`flockenv.scenarios.predator` for one that does.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Callable, NamedTuple

import numpy as np

__all__ = ["ObsField", "RewardTerm", "Task", "SensorView", "FlockView", "Episode", "size_of",
           "param"]


def _always(cfg) -> bool:
    return True


def size_of(size: int | str, cfg) -> int:
    """A field's size for ``cfg``: an int, or an expression in ``D`` (the dimension),
    ``K`` (neighbour slots) and ``N`` (agents), e.g. ``"K*D"``."""
    if isinstance(size, int):
        return size
    names = {"D": cfg.physics.dim, "K": cfg.n_neighbors, "N": cfg.n_agents}
    return int(eval(size, {"__builtins__": {}}, names))  # noqa: S307 (names only)


#: The roles of what :meth:`Task.draw` returns.
DRAWN = ("obstacle", "threat")


@dataclass(frozen=True)
class ObsField:
    """One field of the observation.

    ``size`` is an int or an expression in ``D``, ``K``, ``N`` (shown as is in the docs);
    ``enabled(cfg)`` says whether the config has it; ``doc`` is its content and scale, one
    line, for the tables; ``fill(view, out)`` writes the field into ``out`` (B, N, size)
    float32 (a view of the observation).  Built-in fields written together by one
    compiled loop share a ``group`` and leave ``fill`` unset.  ``vector`` fields hold
    D-vectors (a size that is a multiple of D), which are expressed in the episode's
    frame when the config asks for one (``obs_frame="episode"``).
    """

    name: str
    size: int | str
    doc: str
    enabled: Callable[[Any], bool] = _always
    fill: Callable[["SensorView", np.ndarray], None] | None = None
    group: str = ""
    when: str = ""   # when the field is present, in words (docs); "" = always
    vector: bool = False  # made of D-vectors, which turn with the observation frame


@dataclass(frozen=True)
class RewardTerm:
    """One term of the per-agent reward: ``weight`` (config key) times its value.

    ``doc`` gives the value for the tables; ``value(view)`` returns the unweighted
    (B, N) value (signed: penalties are negative).  Built-in terms are computed together
    by one compiled loop and leave ``value`` unset.  A term is 0 for a copter lost
    before the step.
    """

    name: str
    weight: str
    doc: str
    value: Callable[["FlockView"], np.ndarray] | None = None


@dataclass
class Episode:
    """What is drawn for each flock's episode besides the simulator's start: the task's own
    state, the operator's commands (r0 and v_flock, fixed or drawn from their ranges) and
    the episode's frame (``None`` in the world frame)."""

    task: dict
    r0: np.ndarray                 # (B,) m
    v_flock: np.ndarray            # (B,) m/s
    frames: np.ndarray | None      # (B, N, D, D) rotations (flockenv.task.frame), or None


class SensorView(NamedTuple):
    """What the agents sense at the end of a step (never the true state): each agent's
    own held GPS fix and the time, for a task's observation fields."""

    cfg: Any               # the FlockConfig
    time: np.ndarray       # (B,) s since each flock's reset
    fix_pos: np.ndarray    # (B, N, D) each agent's own measured position
    fix_vel: np.ndarray    # (B, N, D) and velocity
    alive: np.ndarray      # (B, N) bool
    task: dict             # the task's own state (:meth:`Task.init_state`)


class FlockView(NamedTuple):
    """The true state at the end of a step, for a task's reward terms, metrics and step."""

    cfg: Any               # the FlockConfig
    time: np.ndarray       # (B,)
    pos: np.ndarray        # (B, N, D) true positions of the agents
    vel: np.ndarray        # (B, N, D) true velocities
    alive: np.ndarray      # (B, N) bool: still flying
    task: dict             # the task's own state


def param(default, *, lo=None, hi=None, lo_open=False, hi_open=False, choices=None,
          kind="float", optional=False, doc="") -> dict:
    """A scenario's own config parameter: its default and allowed range (``kind`` "float",
    "int", "bool" or "str" with ``choices``), checked like every field of the config
    (:func:`flockenv.config.check_value`)."""
    return dict(default=default, lo=lo, hi=hi, lo_open=lo_open, hi_open=hi_open,
                choices=choices, kind=kind, optional=optional, doc=doc)


class Task:
    """A scenario's own part of the task; every hook is optional.

    - ``fields``: :class:`ObsField` objects appended to the observation (after the
      built-in fields), filled from a :class:`SensorView`;
    - ``terms``: :class:`RewardTerm` objects added to the reward; their weights are
      scenario parameters (``params``);
    - ``params``: ``{name: param(default, lo=..., doc=...)}`` config values the scenario
      adds (set like any other key: ``make_config(name, w_x=2.0)``, ``--set w_x=2``;
      read with ``cfg.param("w_x")``);
    - ``metrics``: names of step metrics :meth:`measure` returns (their time means are
      in the episode summary as ``<name>_mean``);
    - ``init_state(B, cfg)`` -> dict of (B, ...) arrays; ``reset(state, flocks, rngs,
      view)`` draws each reset flock's start from its own generator; ``step(state,
      view)`` advances it by one decision, after the copters moved;
    - world entities: with ``owns_obstacles``, ``obstacles(state)`` gives the task's round
      obstacles now, ``(centres (B, M, D), radii (M,))``, which the observation's built-in
      obstacle fields, the distance outside the flight area (reward, metrics, scores) and
      the renderer read as they read the arena's (:class:`flockenv.task.world.FlightArea`);
      ``draw(state, b)`` says what the renderer draws of flock ``b``'s entities.
    """

    fields: tuple[ObsField, ...] = ()
    terms: tuple[RewardTerm, ...] = ()
    params: dict = {}   # name -> param(...)
    metrics: tuple[str, ...] = ()
    owns_obstacles: bool = False

    @property
    def active(self) -> bool:
        """Whether any hook does something (the engine skips the rest otherwise)."""
        return bool(self.fields or self.terms or self.metrics) or \
            type(self).init_state is not Task.init_state

    def init_state(self, batch_size: int, cfg) -> dict:
        return {}

    def reset(self, state: dict, flocks: np.ndarray, rngs: list, view: FlockView) -> None:
        pass

    def step(self, state: dict, view: FlockView) -> None:
        pass

    def measure(self, view: FlockView) -> dict:
        return {}

    def obstacles(self, state: dict) -> tuple[np.ndarray, np.ndarray]:
        """The task's round obstacles now: centres (B, M, D) and radii (M,) (m)."""
        raise NotImplementedError(f"{type(self).__name__} owns no obstacles")

    def draw(self, state: dict, b: int) -> tuple:
        """What the renderer draws of flock ``b``'s entities: ``(role, centre (D,), radius)``
        disks, ``role`` one of :data:`DRAWN` ("obstacle": drawn as the arena's obstacles;
        "threat": a pursuer).  By default the task's obstacles."""
        if not self.owns_obstacles:
            return ()
        centers, radii = self.obstacles(state)
        return tuple(("obstacle", c, float(r)) for c, r in zip(centers[b], radii))
