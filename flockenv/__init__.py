"""flockenv: a multi-agent RL environment of delayed, noisy quadcopter flocks.

After Vásárhelyi et al. (2014), "Outdoor flocking and formation flight with
autonomous aerial robots".  The quickest way in::

    import flockenv
    env = flockenv.parallel_env("flocking", comm_delay=1.0)
    obs, infos = env.reset(seed=0)

The names below are imported when first used, so ``import flockenv`` (and the ``flockenv``
command's help) does not load the simulator, gymnasium or PettingZoo until they are needed.
"""

from __future__ import annotations

import importlib

from flockenv import threads as _threads

_threads.apply()  # the thread policy, before anything starts an OpenMP runtime

__version__ = "0.2.0"  # the one place it is written (pyproject.toml reads it)

#: public name -> the module that defines it
_EXPORTS = {
    "FlockConfig": "flockenv.config",
    "FlockEnv": "flockenv.flock_env",
    "env": "flockenv.flock_env",
    "parallel_env": "flockenv.flock_env",
    "make_config": "flockenv.config",
    "list_scenarios": "flockenv.scenarios",
    "register": "flockenv.config",
    "make_vec_env": "flockenv.vector",
}
_MODULES = ("metrics",)

__all__ = [*_EXPORTS, *_MODULES, "__version__"]


def __getattr__(name: str):
    if name in _EXPORTS:
        value = getattr(importlib.import_module(_EXPORTS[name]), name)
    elif name in _MODULES:
        value = importlib.import_module(f"flockenv.{name}")
    else:
        raise AttributeError(f"module 'flockenv' has no attribute {name!r}")
    globals()[name] = value
    return value


def __dir__():
    return sorted(set(globals()) | set(__all__))
