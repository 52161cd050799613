"""BenchMARL: MAPPO and IPPO on a flockenv task (needs ``pip install "flockenv[marl]"``).

BenchMARL runs tasks it knows by a ``Task`` enum whose members name the tasks and a
``TaskClass`` that says how to build each one as a TorchRL env and what it holds (its
groups of agents, observation, global state, actions).  flockenv's tasks are its
scenarios: ``FlockTask.FLOCKING.get_task(config={...})`` is the "flocking" scenario with
the flat config keys in ``config`` (``n_agents``, ``max_seconds``, ``comm_delay``, ...).
The copters form one group, ``drone``; MAPPO's critic sees ``state()`` (true positions and
velocities, float32), IPPO's sees each copter's own observation.

Threads: flockenv does not drive torch on this route, and torch's default is a thread per
core, spinning between operations.  Beside a busy process an iteration of this example
took 89 s on them and 17 s on one thread, so :func:`main` first calls
``flockenv.threads.limit_torch()`` (``FLOCKENV_THREADS`` when set, else one thread).  In a
script of your own, call it too, or start with ``OMP_NUM_THREADS=1`` (torch reads it at
import; the simulator's loops then take one thread too).  Importing torch (BenchMARL,
TorchRL) before flockenv, as here, also puts the simulator's loops on one thread
(:mod:`flockenv.threads`).

    python examples/benchmarl_mappo_ippo.py            # 60k frames each, a few minutes
"""

from __future__ import annotations

import sys
from pathlib import Path

from benchmarl.algorithms import IppoConfig, MappoConfig
from benchmarl.environments.common import Task, TaskClass
from benchmarl.experiment import Experiment, ExperimentConfig
from benchmarl.models.mlp import MlpConfig
from torchrl.data import Composite
from torchrl.envs import EnvBase
from torchrl.envs.libs.pettingzoo import PettingZooWrapper

import flockenv


class FlockTaskClass(TaskClass):
    """How BenchMARL builds and reads one flockenv task (``self.name``: the scenario)."""

    def scenario(self) -> str:
        return self.name.lower().replace("_", "-")   # RING_ARENA -> "ring-arena"

    def get_env_fun(self, num_envs, continuous_actions, seed, device):
        # Not vectorised here: BenchMARL runs num_envs copies in a SerialEnv.
        config = dict(self.config)
        return lambda: PettingZooWrapper(env=flockenv.parallel_env(self.scenario(), **config),
                                         return_state=True, seed=seed, device=device)

    def supports_continuous_actions(self) -> bool:
        return True   # a desired velocity per copter, Box(-1, 1, (dim,))

    def supports_discrete_actions(self) -> bool:
        return False

    def max_steps(self, env: EnvBase) -> int:
        return flockenv.make_config(self.scenario(), **self.config).n_steps

    def has_render(self, env: EnvBase) -> bool:
        return False

    def group_map(self, env: EnvBase) -> dict:
        return env.group_map   # {"drone": ["drone_0", "drone_1", ...]}

    def observation_spec(self, env: EnvBase) -> Composite:
        spec = env.observation_spec.clone()
        del spec["state"]
        return spec

    def state_spec(self, env: EnvBase) -> Composite:
        return Composite({"state": env.observation_spec["state"].clone()})

    def info_spec(self, env: EnvBase):
        return None

    def action_spec(self, env: EnvBase) -> Composite:
        return env.full_action_spec

    def action_mask_spec(self, env: EnvBase):
        return None

    @staticmethod
    def env_name() -> str:
        return "flockenv"


class FlockTask(Task):
    """flockenv's scenarios as BenchMARL tasks (add a member per scenario you need)."""

    FLOCKING = None
    RING_ARENA = None
    TRACKING = None

    @staticmethod
    def associated_class():
        return FlockTaskClass


def experiment_config(frames: int, frames_per_batch: int, folder: Path) -> ExperimentConfig:
    """BenchMARL's defaults, on the CPU, sized to ``frames``, logging CSV into ``folder``."""
    config = ExperimentConfig.get_from_yaml()
    config.sampling_device = config.train_device = "cpu"
    config.max_n_frames = frames
    config.on_policy_collected_frames_per_batch = frames_per_batch
    config.on_policy_n_envs_per_worker = 2
    config.on_policy_minibatch_size = min(400, frames_per_batch)
    config.on_policy_n_minibatch_iters = 4
    config.evaluation = False
    config.render = False
    config.loggers = ["csv"]
    config.create_json = False
    config.checkpoint_at_end = False
    config.save_folder = str(folder)
    return config


def main(frames: int = 60_000, frames_per_batch: int = 6_000, n_agents: int = 6,
         max_seconds: float = 30.0, folder: str = "runs/benchmarl") -> dict:
    """One MAPPO and one IPPO experiment; returns {algorithm: Experiment}."""
    flockenv.threads.limit_torch()   # torch's threads: FLOCKENV_THREADS, else one
    task = FlockTask.FLOCKING.get_task(config={"n_agents": n_agents, "max_seconds": max_seconds})
    out = Path(folder)
    out.mkdir(parents=True, exist_ok=True)
    experiments = {}
    for name, algorithm in (("mappo", MappoConfig), ("ippo", IppoConfig)):
        experiment = Experiment(task=task, algorithm_config=algorithm.get_from_yaml(),
                                model_config=MlpConfig.get_from_yaml(),
                                critic_model_config=MlpConfig.get_from_yaml(), seed=0,
                                config=experiment_config(frames, frames_per_batch, out))
        experiment.run()
        print(f"{name}: {experiment.total_frames} frames in {experiment.folder_name}")
        experiments[name] = experiment
    return experiments


if __name__ == "__main__":
    main(*(int(a) for a in sys.argv[1:2]))
