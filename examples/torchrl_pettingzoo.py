"""TorchRL: flockenv through ``PettingZooWrapper`` (needs ``pip install "flockenv[marl]"``).

``PettingZooWrapper(env=flockenv.parallel_env(...))`` makes the parallel env a TorchRL
``EnvBase``: the copters are one group, ``drone`` (``env.group_map``), whose
``("drone", "observation")``, ``("drone", "action")`` and ``("next", "drone", "reward")``
are stacked over the copters; ``return_state=True`` adds ``state`` (true positions and
velocities, float32), what a centralised critic reads.  ``check_env_specs`` checks that
what the env returns matches its specs.

Faults that take copters out: the wrapper then needs ``use_mask=True`` (the copters still
flying are in ``("drone", "mask")``) and ``done_on_any=False`` (else the episode ends at
the first loss).  It also sends an action for every copter, lost ones too, which flockenv
refuses (``ValueError: ... no longer flying``); :class:`LiveActionsOnly` passes on only
the actions of the copters still flying.

Threads: flockenv does not drive torch on this route, and torch's default is a thread per
core, spinning between operations (beside a busy process, five times slower than one thread
for BenchMARL's MAPPO: ``examples/benchmarl_mappo_ippo.py``).  Before training with TorchRL,
call ``flockenv.threads.limit_torch()`` (``FLOCKENV_THREADS`` when set, else one thread), or
start with ``OMP_NUM_THREADS=1`` (torch reads it at import; the simulator's loops then take
one thread too).

    python examples/torchrl_pettingzoo.py
"""

from __future__ import annotations

from pettingzoo.utils import BaseParallelWrapper
from torchrl.envs.libs.pettingzoo import PettingZooWrapper
from torchrl.envs.utils import check_env_specs

import flockenv


class LiveActionsOnly(BaseParallelWrapper):
    """Drops the actions TorchRL sends for copters that faults took out."""

    def step(self, actions):
        return self.env.step({a: x for a, x in actions.items() if a in self.env.agents})


def main(n_agents: int = 6, max_seconds: float = 20.0, steps: int = 50) -> dict:
    env = PettingZooWrapper(env=flockenv.parallel_env("flocking", n_agents=n_agents,
                                                      max_seconds=max_seconds),
                            return_state=True, seed=0)
    print("groups:", env.group_map)
    check_env_specs(env)

    # A rollout with random actions: a TensorDict of [steps] x [n_agents] entries.
    rollout = env.rollout(steps)
    reward = rollout["next", "drone", "reward"]
    print(f"{rollout.batch_size[0]} steps; reward per copter and step {reward.mean():.3f}; "
          f"state {tuple(rollout['state'].shape)}")

    # With faults: copter 1 is lost a quarter into the episode, the others fly on.
    faulty = PettingZooWrapper(
        env=LiveActionsOnly(flockenv.parallel_env("flocking", n_agents=n_agents,
                                                  max_seconds=max_seconds,
                                                  faults=[(1, "lost", max_seconds / 4)])),
        return_state=True, use_mask=True, done_on_any=False, seed=0)
    check_env_specs(faulty)
    with_faults = faulty.rollout(steps)
    flew = int(with_faults["next", "drone", "mask"][:, 1].sum())
    print(f"with a lost copter: {with_faults.batch_size[0]} steps, copter 1 flew {flew} of them")
    return {"plain": rollout, "faults": with_faults}


if __name__ == "__main__":
    main()
