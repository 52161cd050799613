"""Scenario registry.  A scenario is a small module: a name, a docstring, the config
values in which it differs from the defaults (arena, target, formation, reward weights)
and, optionally, a :class:`~flockenv.task.spec.Task` with observation fields, reward
terms, parameters, state and reset/step logic of its own.  Everything else is the shared
simulator core.

To add one, write a module with ``NAME``, a docstring and ``DEFAULTS`` (or
``VARIANTS``, a tuple of ``(name, defaults, description)``), optionally ``TASK`` (a
``Task`` subclass), and list it in ``_MODULES``, or call :func:`register` from your own
code.  The paper presets (``fig5`` ... ``fig8``) are such modules; ``predator`` is one
with a task of its own, ``moving-obstacle`` one whose task owns a world entity.
"""

from __future__ import annotations

import difflib
from types import MappingProxyType

from flockenv.config import PARAM_SPECS, FlockConfig, register_params
from flockenv.scenarios import (fig5, fig6, fig7, fig8, flocking, moving_obstacle, predator,
                                ring_arena, tracking)
from flockenv.task.spec import Task

__all__ = ["register", "list_scenarios", "scenario_defaults", "scenario_description",
           "make_config", "task_for", "scenario_task"]

_MODULES = (flocking, ring_arena, tracking, predator, moving_obstacle, fig5, fig6, fig7, fig8)
_REGISTRY: dict[str, tuple[str, MappingProxyType, type]] = {}


def register(name: str, defaults: dict, description: str = "", task: type = Task,
             check: bool = True) -> None:
    """Register a scenario: ``make_config(name)`` applies ``defaults`` to the base config,
    and ``task`` (a :class:`Task` subclass) adds its fields, terms and hooks.  The config
    is built once now (``check``), so a bad default fails here, not at first use (the
    built-in scenarios are checked by the tests instead, so that listing them stays
    cheap)."""
    if name in _REGISTRY:
        raise ValueError(f"scenario {name!r} is already registered")
    if not (isinstance(task, type) and issubclass(task, Task)):
        raise ValueError(f"task must be a subclass of flockenv.task.Task (got {task!r})")
    register_params(name, task.params)
    if check:
        try:
            FlockConfig(scenario=name).replace(**defaults)
        except ValueError:
            PARAM_SPECS.pop(name, None)
            raise
    _REGISTRY[name] = (description.strip(), MappingProxyType(dict(defaults)), task)


def _get(name: str):
    if name not in _REGISTRY:
        close = difflib.get_close_matches(str(name), _REGISTRY, n=2)
        hint = f"; did you mean {' or '.join(map(repr, close))}?" if close else ""
        raise ValueError(f"unknown scenario {name!r}{hint} (known: {', '.join(list_scenarios())})")
    return _REGISTRY[name]


def list_scenarios() -> list[str]:
    """Names of every registered scenario, in registration order."""
    return list(_REGISTRY)


def scenario_defaults(name: str) -> dict:
    """The config values scenario ``name`` sets (a copy)."""
    return dict(_get(name)[1])


def scenario_description(name: str) -> str:
    return _get(name)[0]


def scenario_task(name: str) -> Task:
    """The task of scenario ``name``."""
    return _get(name)[2]()


def task_for(cfg: FlockConfig) -> Task:
    """The task of ``cfg``'s scenario (the plain :class:`Task`, with no hooks, for a config
    of no registered scenario)."""
    entry = _REGISTRY.get(cfg.scenario)
    return (entry[2] if entry else Task)()


def make_config(scenario: str = "flocking", **overrides) -> FlockConfig:
    """The validated config of ``scenario`` with flat keyword ``overrides`` applied.

    >>> cfg = make_config("flocking", comm_delay=1.0, n_agents=20)
    """
    _, defaults, _ = _get(scenario)
    return FlockConfig(scenario=scenario).replace(**{**defaults, **overrides})


for _m in _MODULES:  # a module holds one scenario, or VARIANTS of one
    _variants = getattr(_m, "VARIANTS", None) or (
        (getattr(_m, "NAME", ""), getattr(_m, "DEFAULTS", {}), _m.__doc__ or ""),)
    for _name, _defaults, _doc in _variants:
        register(_name, _defaults, _doc, getattr(_m, "TASK", Task), check=False)
