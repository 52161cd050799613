"""Policies by name or path: the scripted baselines and trained models, one interface.

``load_policy(spec, config)`` accepts ``vasarhelyi``, ``random``, ``zero``,
``pretrained`` (the PPO policy shipped with the package) or the path of a run
folder written by ``flock train`` (or of its ``model.zip``): its ``run.json``
says which algorithm made it, stable-baselines3 (:class:`LearnedPolicy`) or
RLlib (``--algo rllib-ppo``, :class:`RLlibPolicy`).

A trained model can fly a flock of another size: its observation has K neighbour
slots (nearest first), and :class:`TrainedPolicy` maps the evaluated flock's
observation onto them, keeping the K nearest neighbours when more are heard and
leaving slots empty (mask 0) when fewer are.  Every other field must exist in
both scenarios with the same size.
"""

from __future__ import annotations

import json
import pickle
import zipfile
from abc import abstractmethod
from pathlib import Path

import numpy as np

import flockenv
from flockenv.baselines.base import Policy
from flockenv.config import FlockConfig
from flockenv.observation import obs_layout
from flockenv.scenarios import make_config

__all__ = ["PRETRAINED", "TrainedPolicy", "LearnedPolicy", "RLlibPolicy", "load_policy",
           "policy_label", "read_run"]

PRETRAINED = Path(flockenv.__file__).resolve().parent / "pretrained" / "ppo-flocking"
_NEIGHBOR_FIELDS = ("neighbor_rel_pos", "neighbor_rel_vel", "neighbor_age", "neighbor_mask")


def policy_label(spec: str) -> str:
    if spec in ("vasarhelyi", "random", "zero", "pretrained"):
        return spec
    p = Path(spec)
    folder = p.parent if p.suffix == ".zip" else p
    try:
        algo = json.loads((folder / "run.json").read_text())["args"]["algo"]
    except (OSError, json.JSONDecodeError, KeyError, TypeError):
        algo = "ppo"
    return f"{'rllib' if algo == 'rllib-ppo' else 'ppo'}:{folder.name}"


def load_policy(spec: str, config: FlockConfig, seed: int = 0):
    """The policy ``spec`` for flocks of ``config`` (see the module docstring)."""
    from flockenv.baselines import POLICIES, make_policy

    if spec in POLICIES:
        return make_policy(spec, config, **({"seed": seed} if spec == "random" else {}))
    path = PRETRAINED if spec == "pretrained" else Path(spec)
    if not path.exists():
        raise ValueError(f"policy {spec!r} is neither one of {', '.join([*POLICIES, 'pretrained'])} "
                         f"nor an existing model path")
    folder = path.parent if path.suffix == ".zip" else path
    if (folder / "run.json").exists() and read_run(folder)["args"]["algo"] == "rllib-ppo":
        return RLlibPolicy(folder, config)
    return LearnedPolicy(path, config)


def read_run(folder) -> dict:
    """The ``run.json`` of a run folder, checked: it holds the scenario and config the
    model was trained on (``model_config``, a :class:`FlockConfig`, is added) and the
    training algorithm (``args.algo``: ``ppo`` when the record predates the field)."""
    run_json = Path(folder) / "run.json"
    if not run_json.exists():
        raise ValueError(f"{run_json} is missing: it records the config the model was trained on")
    try:
        run = json.loads(run_json.read_text())
        run["model_config"] = make_config(run["scenario"], **_flat_overrides(run["config"]))
        run.setdefault("args", {}).setdefault("algo", "ppo")
        if run["args"]["algo"] not in ("ppo", "rllib-ppo"):
            raise ValueError(f"unknown algo {run['args']['algo']!r}")
    except (json.JSONDecodeError, KeyError, TypeError, AttributeError, ValueError) as e:
        raise ValueError(f"{run_json} is not a valid run record: {e}") from None
    return run


def _remap(model_cfg: FlockConfig, eval_cfg: FlockConfig) -> np.ndarray:
    """Index into the evaluated observation for each model input (-1: fill with 0)."""
    src_layout, dst_layout = obs_layout(eval_cfg), obs_layout(model_cfg)
    D = model_cfg.physics.dim
    if eval_cfg.physics.dim != D:
        raise ValueError(f"the model flies dim={D}; the scenario has dim={eval_cfg.physics.dim}")
    k_dst, k_src = model_cfg.n_neighbors, eval_cfg.n_neighbors
    size = next(reversed(dst_layout.values())).stop
    index = np.full(size, -1, dtype=np.int64)
    for name, dst in dst_layout.items():
        if name not in src_layout:
            raise ValueError(f"the model was trained with observation field {name!r}, which "
                             f"scenario {eval_cfg.scenario!r} does not have")
        src = src_layout[name]
        if name in _NEIGHBOR_FIELDS:
            width = (dst.stop - dst.start) // max(k_dst, 1)
            k = min(k_dst, k_src) * width
            index[dst.start:dst.start + k] = np.arange(src.start, src.start + k)
        elif dst.stop - dst.start != src.stop - src.start:
            raise ValueError(f"observation field {name!r} differs in size between the model "
                             f"and scenario {eval_cfg.scenario!r}")
        else:
            index[dst] = np.arange(src.start, src.stop)
    extra = set(src_layout) - set(dst_layout)
    if extra:
        raise ValueError(f"scenario {eval_cfg.scenario!r} has observation fields the model never "
                         f"saw: {sorted(extra)}")
    return index


class TrainedPolicy(Policy):
    """What every policy of a run folder shares: the run record, the config the model
    was trained on, and the mapping of the evaluated flock's observation onto the
    model's input.  Subclasses load the model and turn model inputs into actions
    (:meth:`_act`)."""

    def _bind(self, folder: Path, run: dict, config: FlockConfig, input_shape, source) -> None:
        model_cfg = run["model_config"]
        expected = (next(reversed(obs_layout(model_cfg).values())).stop,)
        if tuple(input_shape) != expected:
            raise ValueError(f"{source} takes observations of shape {tuple(input_shape)} but its "
                             f"run.json describes {expected}: the files do not belong together")
        self.run, self.model_config, self.config = run, model_cfg, config
        self.index = _remap(model_cfg, config)
        self.obs_dim = next(reversed(obs_layout(config).values())).stop
        self.path = folder

    def model_input(self, obs: np.ndarray) -> np.ndarray:
        """(M, obs_dim) observations of the evaluated flock -> (M, model obs_dim)."""
        obs = np.asarray(obs, dtype=np.float32)
        if obs.ndim != 2 or obs.shape[1] != self.obs_dim:
            raise ValueError(f"obs must have shape (M, {self.obs_dim}) (got {obs.shape})")
        return np.where(self.index >= 0, obs[:, np.maximum(self.index, 0)], 0.0).astype(np.float32)

    def act_batch(self, obs: np.ndarray) -> np.ndarray:
        return np.clip(self._act(self.model_input(obs)), -1.0, 1.0)

    @abstractmethod
    def _act(self, x: np.ndarray) -> np.ndarray:
        """(M, model obs_dim) model inputs -> (M, dim) actions (clipped by act_batch)."""


class LearnedPolicy(TrainedPolicy):
    """A model trained by ``flock train`` (stable-baselines3), with its observation
    normalisation."""

    name = "ppo"

    def __init__(self, path, config: FlockConfig):
        from stable_baselines3 import PPO

        path = Path(path)
        folder = path.parent if path.suffix == ".zip" else path
        model_zip = path if path.suffix == ".zip" else path / "model.zip"
        if not model_zip.exists():
            raise ValueError(f"no model at {model_zip} (expected a run folder of flock train)")
        run = read_run(folder)
        try:
            self.model = PPO.load(model_zip, device="cpu")
        except (zipfile.BadZipFile, ValueError, KeyError, RuntimeError, EOFError) as e:
            raise ValueError(f"{model_zip} is not a readable stable-baselines3 model: {e}") from None
        self._bind(folder, run, config, self.model.observation_space.shape, model_zip)
        self.norm = None
        norm_path = folder / "vecnormalize.pkl"
        if norm_path.exists():
            with open(norm_path, "rb") as f:
                self.norm = pickle.load(f)

    def _act(self, x: np.ndarray) -> np.ndarray:
        if self.norm is not None:
            x = self.norm.normalize_obs(x)
        actions, _ = self.model.predict(x, deterministic=True)
        return actions


class RLlibPolicy(TrainedPolicy):
    """A policy trained by ``flock train --algo rllib-ppo``: the shared RLModule of its
    checkpoint, loaded without starting Ray, behind the observation filter it was
    trained with (the same :meth:`training.rllib.SharedObsFilter.normalize`), acting
    with the mean of its action distribution."""

    name = "rllib-ppo"

    def __init__(self, path, config: FlockConfig):
        folder = Path(path)
        run = read_run(folder)
        try:
            from ray.rllib.core.rl_module.rl_module import RLModule

            from flockenv.training.rllib import (CHECKPOINT, SharedObsFilter, filter_path, module_path,
                                        quiet_rllib)
        except ImportError as e:
            raise ValueError(f"{folder} is an RLlib run; loading it needs RLlib: "
                             f"pip install -e \".[rllib]\" ({e})") from None
        checkpoint = (folder / CHECKPOINT).resolve()   # RLlib takes absolute paths (or URIs)
        if not module_path(checkpoint).is_dir():
            raise ValueError(f"no RLlib checkpoint with a module at {module_path(checkpoint)} "
                             f"(expected a run folder of flock train --algo rllib-ppo)")
        try:  # unpickling arbitrary checkpoint files can fail in many ways; report them all
            with quiet_rllib():
                self.module = RLModule.from_checkpoint(module_path(checkpoint))
                self.filter = (SharedObsFilter.from_checkpoint(filter_path(checkpoint))
                               if run["args"].get("normalize", True) else None)
        except Exception as e:
            raise ValueError(f"{checkpoint} is not a readable RLlib checkpoint: "
                             f"{type(e).__name__}: {e}") from None
        self.module.eval()
        self._dist = self.module.get_inference_action_dist_cls()
        self._bind(folder, run, config, self.module.observation_space.shape, checkpoint)

    def _act(self, x: np.ndarray) -> np.ndarray:
        import torch
        from ray.rllib.core import Columns

        if self.filter is not None:
            x = self.filter.normalize(x)
        with torch.no_grad():
            out = self.module.forward_inference({Columns.OBS: torch.from_numpy(x)})
            dist = self._dist.from_logits(out[Columns.ACTION_DIST_INPUTS]).to_deterministic()
            return dist.sample().numpy()


def _flat_overrides(nested: dict) -> dict:
    """A config dict (``FlockConfig.to_dict``) back into flat overrides."""
    flat = {}
    for key, value in nested.items():
        if isinstance(value, dict):
            flat.update(value)
        elif key != "scenario":
            flat[key] = value
    return {k: _tuples(v) for k, v in flat.items()}


def _tuples(v):
    return tuple(_tuples(x) for x in v) if isinstance(v, list) else v
