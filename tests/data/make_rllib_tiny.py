"""Write ``rllib-tiny/`` and ``rllib-tiny-actions.npz`` beside this file (needs RLlib):

    python tests/data/make_rllib_tiny.py

``rllib-tiny/`` is the run folder of a tiny ``flockenv train --algo rllib-ppo`` run
without its pickled ``checkpoint/``: ``run.json`` and ``policy.npz`` only.
``rllib-tiny-actions.npz`` holds a batch of observations (``obs``: flocks of ``N``
copters, as the evaluated policy receives them) and the actions that RLlib's own module,
read from that run's checkpoint behind its observation filter, gives for them
(``actions``).  ``tests/test_rllib_npz.py`` flies the folder without RLlib and checks
those actions; ``tests/test_rllib.py`` checks them against RLlib again.
"""

from __future__ import annotations

import shutil
import sys
import tempfile
import warnings
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
FOLDER, ACTIONS = HERE / "rllib-tiny", HERE / "rllib-tiny-actions.npz"
N = 4                                           # copters of the trained and evaluated flocks
SETTINGS = {"n_agents": N, "max_seconds": 6.0}
TRAIN = dict(algo="rllib-ppo", timesteps=512, num_envs=2, n_steps=32, batch_size=128,
             n_epochs=2, net_arch=(16, 16), overrides=SETTINGS, num_env_runners=0,
             progress=False)


def observations(config) -> np.ndarray:
    """The observation batch: three flock starts, each also scaled and shifted, so that the
    normaliser's clipping is reached too."""
    import flockenv

    env = flockenv.parallel_env(config=config)
    starts = [np.stack(list(env.reset(seed=s)[0].values())) for s in (0, 1, 2)]
    x = np.concatenate(starts)
    return np.concatenate([x, 3.0 * x + 1.0, -x]).astype(np.float32)


def main() -> int:
    import flockenv
    from flockenv.training.policy import load_policy
    from flockenv.training.train import TrainArgs, train

    with tempfile.TemporaryDirectory() as tmp:
        run = train(TrainArgs(out=str(Path(tmp) / "run"), **TRAIN))
        config = flockenv.make_config("flocking", **SETTINGS)
        (run / "policy.npz").rename(Path(tmp) / "policy.npz")   # fly RLlib's own checkpoint
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            rllib = load_policy(str(run), config, trust=True)
        x = observations(config)
        actions = rllib.act_batch(x)
        shutil.rmtree(FOLDER, ignore_errors=True)
        FOLDER.mkdir()
        shutil.copy2(run / "run.json", FOLDER / "run.json")
        shutil.copy2(Path(tmp) / "policy.npz", FOLDER / "policy.npz")
    np.savez(ACTIONS, obs=x, actions=actions)
    print(f"wrote {FOLDER} and {ACTIONS}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
