"""``flockenv convert``: a run folder of stable-baselines3 pickles (``model.zip``,
``vecnormalize.pkl``) into the safe format (``policy.npz``, the architecture in
``run.json``), once, by someone who trusts those pickles."""

from __future__ import annotations

import json
import pickle
import shutil
from pathlib import Path

from flockenv.provenance import write_json
from flockenv.training.runfolder import POLICY_FILE, RUN_JSON, untrusted, warn_pickle, write_snapshot

__all__ = ["convert_sb3"]


def convert_sb3(folder, out=None, trust: bool = False) -> Path:
    """Write ``policy.npz`` and the ``policy`` architecture of ``run.json`` into ``out``
    (default: ``folder`` itself, whose pickles are left in place) from the
    stable-baselines3 files of ``folder``; ``trust`` must be set, they are unpickled."""
    from stable_baselines3 import PPO
    from stable_baselines3.common.vec_env import VecNormalize

    from flockenv.training import sb3_files as files
    from flockenv.training.policy import read_run

    folder = Path(folder)
    out = folder if out is None else Path(out)
    read_run(folder)                                      # the record must be valid first
    model_zip, norm_path = folder / "model.zip", folder / "vecnormalize.pkl"
    if not model_zip.exists():
        raise ValueError(f"no {model_zip} to convert")
    pickles = [model_zip] + ([norm_path] if norm_path.exists() else [])
    if not trust:
        raise untrusted(pickles, "stable-baselines3's model format, which convert reads")
    warn_pickle(pickles, "convert reads stable-baselines3's model format")
    try:
        model = PPO.load(model_zip, device="cpu")
    except Exception as e:   # unpickling a foreign file can fail in any way
        raise ValueError(f"{model_zip} is not a readable stable-baselines3 model: "
                         f"{type(e).__name__}: {e}") from None
    groups = {"policy": files.policy_group(model.policy),
              "optimizer": files.optimizer_group(model.policy.optimizer),
              "train": {"n_updates": model._n_updates}}
    if norm_path.exists():
        try:
            with open(norm_path, "rb") as f:
                venv = pickle.load(f)
        except Exception as e:
            raise ValueError(f"{norm_path} is not a readable VecNormalize: "
                             f"{type(e).__name__}: {e}") from None
        if not isinstance(venv, VecNormalize):
            raise ValueError(f"{norm_path} holds a {type(venv).__name__}, not a VecNormalize")
        groups["normalize"] = files.normalize_group(venv)
    record = json.loads((folder / RUN_JSON).read_text())
    record["timesteps"] = int(model.num_timesteps)
    record["policy"] = {**files.architecture(model.policy), "normalize": norm_path.exists()}
    out.mkdir(parents=True, exist_ok=True)
    if out.resolve() != folder.resolve():
        for name in ("progress.csv", "curve.png"):
            if (folder / name).exists():
                shutil.copy2(folder / name, out / name)
    write_snapshot(out / POLICY_FILE, timesteps=int(model.num_timesteps), **groups)
    write_json(out / RUN_JSON, record)
    return out
