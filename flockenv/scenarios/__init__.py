"""Scenario registry.  A scenario is a small module: a name, a docstring and the
config values in which it differs from the defaults (arena, target, formation,
reward weights).  Everything else is the shared simulator core.

To add one, write a module with ``NAME``, a docstring and ``DEFAULTS`` (or
``VARIANTS``, a tuple of ``(name, defaults)`` pairs, each with an optional third item,
the variant's own first line for ``flock scenarios``) and list it
in ``_MODULES`` (or call :func:`register` from your own code).  The paper presets
(``fig5`` ... ``fig8``) are such modules.
"""

from __future__ import annotations

import difflib
from types import MappingProxyType

from flockenv.config import FlockConfig
from flockenv.scenarios import fig5, fig6, fig7, fig8, flocking, ring_arena, tracking

__all__ = ["register", "list_scenarios", "scenario_defaults", "scenario_description", "make_config"]

_MODULES = (flocking, ring_arena, tracking, fig5, fig6, fig7, fig8)
_REGISTRY: dict[str, tuple[str, MappingProxyType]] = {}


def register(name: str, defaults: dict, description: str = "") -> None:
    """Register a scenario: ``make_config(name)`` applies ``defaults`` to the base config."""
    if name in _REGISTRY:
        raise ValueError(f"scenario {name!r} is already registered")
    FlockConfig(scenario=name).replace(**defaults)  # fail now, not at first use
    _REGISTRY[name] = (description.strip(), MappingProxyType(dict(defaults)))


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


def make_config(scenario: str = "flocking", **overrides) -> FlockConfig:
    """The validated config of ``scenario`` with flat keyword ``overrides`` applied.

    >>> cfg = make_config("flocking", comm_delay=1.0, n_agents=20)
    """
    _, defaults = _get(scenario)
    return FlockConfig(scenario=scenario).replace(**{**defaults, **overrides})


for _m in _MODULES:  # a module holds one scenario, or VARIANTS of one (each may add its own line)
    for _name, _defaults, *_own in getattr(_m, "VARIANTS", ((getattr(_m, "NAME", ""), getattr(_m, "DEFAULTS", {})),)):
        register(_name, _defaults, "\n\n".join([*_own, _m.__doc__ or ""]))
