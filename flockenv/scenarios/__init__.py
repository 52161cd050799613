"""Scenario registry.  A scenario is a small module: a name, a docstring, the config
values in which it differs from the defaults (arena, target, formation, reward weights)
and, optionally, a :class:`~flockenv.task.spec.Task` with observation fields, reward
terms, parameters, state and reset/step logic of its own.  Everything else is the shared
simulator core.

To add one, write a module with ``NAME``, a docstring and ``DEFAULTS`` (or
``VARIANTS``, a tuple of ``(name, defaults, description)``), optionally ``TASK`` (a
``Task`` subclass), and list it in ``_MODULES``, or call :func:`flockenv.register` from your
own code (which also checks the defaults against the config).

The registry is the one home of what a scenario is: its defaults, its task and the
specs of its own parameters (:func:`param_specs`), which :class:`flockenv.config.FlockConfig`
reads from here (this package is below the config, so every config sees every built-in
scenario, whatever was imported first).  :func:`flockenv.config.make_config` builds a
scenario's validated config.  The paper presets (``fig5`` ... ``fig8``) are such modules;
``predator`` is one with a task of its own, ``moving-obstacle`` one whose task owns a world
entity.
"""

from __future__ import annotations

import difflib
from types import MappingProxyType

from flockenv.scenarios import (fig5, fig6, fig7, fig8, flocking, moving_obstacle, predator,
                                ring_arena, tracking)
from flockenv.task.spec import Task

__all__ = ["register", "list_scenarios", "scenario_defaults", "scenario_description",
           "param_specs", "task_for", "scenario_task", "unregister"]

_MODULES = (flocking, ring_arena, tracking, predator, moving_obstacle, fig5, fig6, fig7, fig8)
#: name -> (description, defaults, task class, the task's parameter specs)
_REGISTRY: dict[str, tuple[str, MappingProxyType, type, MappingProxyType]] = {}
_NO_PARAMS = MappingProxyType({})


def register(name: str, defaults: dict, description: str = "", task: type = Task) -> None:
    """Add scenario ``name``: ``make_config(name)`` applies ``defaults`` to the base config,
    and ``task`` (a :class:`Task` subclass) adds its fields, terms, parameters and hooks.
    Nothing is checked against the config here (:func:`flockenv.register` does that)."""
    if not isinstance(name, str) or not name:
        raise ValueError(f"a scenario's name must be a non-empty string (got {name!r})")
    if name in _REGISTRY:
        raise ValueError(f"scenario {name!r} is already registered")
    if not (isinstance(task, type) and issubclass(task, Task)):
        raise ValueError(f"task must be a subclass of flockenv.task.Task (got {task!r})")
    if not isinstance(defaults, dict):
        raise ValueError(f"defaults must be a dict of config values (got {type(defaults).__name__})")
    _REGISTRY[name] = (description.strip(), MappingProxyType(dict(defaults)), task,
                       MappingProxyType(dict(task.params)))


def unregister(name: str) -> None:
    """Take scenario ``name`` out of the registry (a registration that failed its checks)."""
    _REGISTRY.pop(name, None)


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


def param_specs(name: str) -> MappingProxyType:
    """``{parameter: param(...) metadata}``: the parameters scenario ``name`` adds to the
    config (its task's ``params``); empty for a name that is not registered."""
    entry = _REGISTRY.get(name)
    return entry[3] if entry else _NO_PARAMS


def task_for(cfg) -> Task:
    """The task of ``cfg``'s scenario (the plain :class:`Task`, with no hooks, for a config
    of no registered scenario)."""
    entry = _REGISTRY.get(cfg.scenario)
    return (entry[2] if entry else Task)()


for _m in _MODULES:  # a module holds one scenario, or VARIANTS of one
    _variants = getattr(_m, "VARIANTS", None) or (
        (getattr(_m, "NAME", ""), getattr(_m, "DEFAULTS", {}), _m.__doc__ or ""),)
    for _name, _defaults, _doc in _variants:
        register(_name, _defaults, _doc, getattr(_m, "TASK", Task))
