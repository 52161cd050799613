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

__all__ = ["FlockConfig", "FlockEnv", "env", "parallel_env", "make_config", "list_scenarios",
           "register", "metrics", "__version__"]
