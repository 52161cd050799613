"""Scripted policies with one interface: ``act(obs_dict) -> action_dict`` and the batched
``act_batch(obs (M, obs_dim)) -> actions (M, dim)``.  They see only observations.

    policy = baselines.make_policy("vasarhelyi", env)

This module also holds the one registry of the policies the package ships under a name
(:func:`built_in_names`): the scripted laws (:data:`SCRIPTED`), the trained model
(:data:`TRAINED`) and the tuned parameter sets (:data:`TUNED`, each a name only while its
folder is there).  The command line, :func:`flockenv.training.policy.load_policy` and the
benchmark read them here.  The policy classes are imported when first used, so that the
names are known without loading the simulator.
"""

from __future__ import annotations

import difflib
import importlib
from pathlib import Path

import flockenv

__all__ = ["Policy", "VasarhelyiPolicy", "VasarhelyiParams", "Vasarhelyi2018Policy", "Vasarhelyi2018Params",
           "RandomPolicy", "ZeroPolicy", "POLICIES", "make_policy", "circle_packing_radius", "transfer",
           "braking_curve", "SCRIPTED", "TRAINED", "TUNED", "PRETRAINED_DIR", "TUNED_FILE",
           "built_in_names", "built_in_folder", "policy_help"]

#: The folder of the models and parameter sets shipped with the package.
PRETRAINED_DIR = Path(flockenv.__file__).resolve().parent / "pretrained"
#: The file of a tuned parameter set's folder that holds its parameters.
TUNED_FILE = "params.json"
#: The scripted policies: name -> (module of this package, class).
SCRIPTED = {"vasarhelyi": ("vasarhelyi", "VasarhelyiPolicy"),
            "vasarhelyi2018": ("vasarhelyi2018", "Vasarhelyi2018Policy"),
            "random": ("simple", "RandomPolicy"),
            "zero": ("simple", "ZeroPolicy")}
#: The trained model shipped with the package: name -> its run folder.
TRAINED = {"pretrained": PRETRAINED_DIR / "ppo-flocking"}
#: The shipped tuned parameter sets (``flockenv tune``): name -> its folder.  A name is
#: built in only while its folder holds a :data:`TUNED_FILE`.
TUNED = {"vasarhelyi-tuned": PRETRAINED_DIR / "tuned" / "vasarhelyi-tuned",
         "vasarhelyi2018-tuned": PRETRAINED_DIR / "tuned" / "vasarhelyi2018-tuned"}

#: public name -> the module of this package that defines it
_EXPORTS = {"Policy": "base", "RandomPolicy": "simple", "ZeroPolicy": "simple",
            "VasarhelyiParams": "vasarhelyi", "VasarhelyiPolicy": "vasarhelyi",
            "circle_packing_radius": "vasarhelyi", "transfer": "vasarhelyi",
            "Vasarhelyi2018Params": "vasarhelyi2018", "Vasarhelyi2018Policy": "vasarhelyi2018",
            "braking_curve": "vasarhelyi2018"}


def built_in_names() -> tuple:
    """Every policy name the package ships: the scripted laws, ``pretrained`` and the
    tuned parameter sets whose folder is there, in that order."""
    tuned = [name for name, folder in TUNED.items() if (Path(folder) / TUNED_FILE).is_file()]
    return (*SCRIPTED, *TRAINED, *tuned)


def built_in_folder(name: str) -> Path | None:
    """The folder of the built-in policy ``name`` (a trained model or a tuned set); None
    for a scripted law or a name that is not built in."""
    if name in TRAINED:
        return Path(TRAINED[name])
    if name in TUNED and name in built_in_names():
        return Path(TUNED[name])
    return None


def policy_help() -> str:
    """What the command line says a policy argument may be."""
    return (f"{', '.join(built_in_names())}, a run folder of flockenv train or flockenv tune, or "
            "package.module:factory (a policy of your own, importable from PYTHONPATH)")


def _policies() -> dict:
    """:data:`POLICIES`, the scripted policies' classes by name (imported on first use)."""
    if "POLICIES" not in globals():
        out = {}
        for name, (module, cls) in SCRIPTED.items():
            policy = getattr(importlib.import_module(f"{__name__}.{module}"), cls)
            assert policy.name == name, f"{cls}.name is {policy.name!r}, registered as {name!r}"
            out[name] = policy
        globals()["POLICIES"] = out
    return globals()["POLICIES"]


def __getattr__(name: str):
    if name == "POLICIES":
        value = _policies()
    elif name in _EXPORTS:
        value = getattr(importlib.import_module(f"{__name__}.{_EXPORTS[name]}"), name)
    else:
        raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
    globals()[name] = value
    return value


def __dir__():
    return sorted(set(globals()) | set(__all__))


def make_policy(name: str, env_or_config, **kwargs):
    """The scripted policy ``name`` (one of :data:`SCRIPTED`) for an env or config."""
    if name not in SCRIPTED:
        close = difflib.get_close_matches(str(name), SCRIPTED, n=1)
        hint = f"; did you mean {close[0]!r}?" if close else ""
        raise ValueError(f"unknown policy {name!r}{hint} (known: {', '.join(SCRIPTED)})")
    return _policies()[name](env_or_config, **kwargs)
