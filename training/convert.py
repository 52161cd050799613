"""``flockenv convert``: a run folder of pickles, stable-baselines3's (``model.zip``,
``vecnormalize.pkl``) or an RLlib ``checkpoint/`` (``--algo rllib-ppo``: converting it
needs RLlib, flying the result does not), into the safe format (``policy.npz``, the
architecture in ``run.json``), once, by someone who trusts those pickles.  The files are
written into the folder together, under its lock (:func:`flockenv.provenance.staged_folder`)."""

from __future__ import annotations

import shutil
from pathlib import Path

from flockenv.provenance import refuse_existing, staged_folder, write_json
from flockenv.training.runfolder import (POLICY_FILE, RUN_JSON, read_json, untrusted, warn_pickle,
                                         write_snapshot)

__all__ = ["convert_run", "convert_sb3", "convert_rllib"]

#: What a conversion into another folder takes along besides the policy and its record.
_COPIED = ("progress.csv", "curve.png")


def convert_sb3(folder, out=None, trust: bool = False, force: bool = False) -> Path:
    """Write ``policy.npz`` and the ``policy`` architecture of ``run.json`` into ``out``
    (default: ``folder`` itself, whose pickles are left in place; another folder gets
    ``progress.csv`` and ``curve.png`` too) from the stable-baselines3 files of
    ``folder``; ``trust`` must be set, they are unpickled.  Files of those names already
    in ``out`` are replaced only with ``force`` (``folder``'s own ``run.json`` is updated
    in place)."""
    from flockenv.training.policy import read_run

    folder = Path(folder)
    out = folder if out is None else Path(out)
    read_run(folder)                                      # the record must be valid first
    option, copied, replaceable = _destination(folder, out, force)
    model_zip, norm_path = folder / "model.zip", folder / "vecnormalize.pkl"
    if not model_zip.exists():
        raise ValueError(f"no {model_zip} to convert")
    pickles = [model_zip] + ([norm_path] if norm_path.exists() else [])
    if not trust:
        raise untrusted(pickles, "stable-baselines3's model format, which convert reads")
    with staged_folder(out, option, force=force, replaceable=replaceable) as stage:
        _convert(folder, stage, copied)
    return out


def _convert(folder: Path, stage: Path, copied: list) -> None:
    from flockenv.training import sb3_files as files

    model_zip, norm_path = folder / "model.zip", folder / "vecnormalize.pkl"
    model, venv = files.read_pickled(model_zip, norm_path,
                                     "convert reads stable-baselines3's model format")
    groups = {"policy": files.policy_group(model.policy),
              "optimizer": files.optimizer_group(model.policy.optimizer),
              "train": {"n_updates": model._n_updates}}
    if venv is not None:
        groups["normalize"] = files.normalize_group(venv)
    record = read_json(folder / RUN_JSON, "run record")
    record["timesteps"] = int(model.num_timesteps)
    record["policy"] = {**files.architecture(model.policy), "normalize": norm_path.exists()}
    for name in copied:
        shutil.copy2(folder / name, stage / name)
    write_snapshot(stage / POLICY_FILE, timesteps=int(model.num_timesteps), **groups)
    write_json(stage / RUN_JSON, record)


def convert_run(folder, out=None, trust: bool = False, force: bool = False) -> Path:
    """:func:`convert_rllib` or :func:`convert_sb3`, as ``run.json`` names the algorithm."""
    from flockenv.training.policy import read_run

    rllib = read_run(folder)["args"]["algo"] == "rllib-ppo"
    return (convert_rllib if rllib else convert_sb3)(folder, out, trust=trust, force=force)


def convert_rllib(folder, out=None, trust: bool = False, force: bool = False) -> Path:
    """Write ``policy.npz`` and the ``policy`` architecture of ``run.json`` into ``out``
    as :func:`convert_sb3` does, from the RLlib checkpoint of ``folder`` (left in place);
    ``trust`` must be set, it is unpickled.  Needs RLlib."""
    from flockenv.training.policy import RLLIB_HINT, read_run

    folder = Path(folder)
    out = folder if out is None else Path(out)
    run = read_run(folder)                                # the record must be valid first
    try:
        from flockenv.training.rllib import CHECKPOINT, module_path
    except ImportError as e:
        raise ValueError(f"converting {folder} reads its RLlib checkpoint, which needs RLlib: "
                         f"{RLLIB_HINT} ({e})") from None
    option, copied, replaceable = _destination(folder, out, force)
    checkpoint = (folder / CHECKPOINT).resolve()          # RLlib takes absolute paths (or URIs)
    if not module_path(checkpoint).is_dir():
        raise ValueError(f"no RLlib checkpoint to convert: no module at {module_path(checkpoint)}")
    if not trust:
        raise untrusted([folder / CHECKPOINT], "an RLlib checkpoint, which convert reads")
    with staged_folder(out, option, force=force, replaceable=replaceable) as stage:
        _convert_rllib(folder, run, stage, copied)
    return out


def _convert_rllib(folder: Path, run: dict, stage: Path, copied: list) -> None:
    from flockenv.training.rllib import CHECKPOINT, policy_groups
    from flockenv.training.rllib_files import architecture, build_actor

    checkpoint = (folder / CHECKPOINT).resolve()
    warn_pickle([folder / CHECKPOINT], "convert reads an RLlib checkpoint")
    normalize = bool(run["args"].get("normalize", True))
    try:
        groups = policy_groups(checkpoint, normalize)
    except Exception as e:   # unpickling a foreign file can fail in any way
        raise ValueError(f"{checkpoint} is not a readable RLlib checkpoint: "
                         f"{type(e).__name__}: {e}") from None
    record = read_json(folder / RUN_JSON, "run record")
    record["policy"] = architecture(run["model_config"], run["args"].get("net_arch", (64, 64)),
                                    normalize)
    # the architecture must fit the weights before anything is written
    build_actor(record["policy"], groups["module"], record=folder / RUN_JSON, weights=checkpoint)
    for name in copied:
        shutil.copy2(folder / name, stage / name)
    write_snapshot(stage / POLICY_FILE, timesteps=int(record.get("timesteps", 0)), **groups)
    write_json(stage / RUN_JSON, record)


def _destination(folder: Path, out: Path, force: bool) -> tuple:
    """(the option that names ``out``, the logs copied along, the files replaced in place)
    of a conversion of ``folder`` into ``out``; without ``force`` a ValueError when ``out``
    already holds a file of the conversion."""
    in_place = out.resolve() == folder.resolve()
    option = "the run folder" if in_place else "--out"
    copied = [] if in_place else [n for n in _COPIED if (folder / n).exists()]
    replaceable = (RUN_JSON,) if in_place else ()
    if not force:
        refuse_existing(out, [n for n in (POLICY_FILE, RUN_JSON, *copied)
                              if n not in replaceable], option)
    return option, copied, replaceable
