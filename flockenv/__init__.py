"""flockenv: a multi-agent RL environment of delayed, noisy quadcopter flocks.

After Vásárhelyi et al. (2014), "Outdoor flocking and formation flight with
autonomous aerial robots".  The quickest way in::

    import flockenv
    env = flockenv.parallel_env("flocking", comm_delay=1.0)
    obs, infos = env.reset(seed=0)
"""

from flockenv import metrics
from flockenv.config import FlockConfig
from flockenv.env import FlockEnv, env, parallel_env
from flockenv.scenarios import list_scenarios, make_config, register

__version__ = "0.1.0"


def make_vec_env(scenario: str = "flocking", num_envs: int = 8, config=None, **overrides):
    """The stable-baselines3 VecEnv of ``num_envs`` flocks (see :mod:`flockenv.vector`).

    Needs the ``train`` extra (stable-baselines3).
    """
    from flockenv.vector import make_vec_env as _make

    return _make(scenario, num_envs, config, **overrides)


__all__ = ["FlockConfig", "FlockEnv", "env", "parallel_env", "make_config", "list_scenarios",
           "register", "make_vec_env", "metrics", "__version__"]
