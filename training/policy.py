"""Policies by name or path: the scripted baselines and trained models, one interface.

``load_policy(spec, config)`` accepts ``vasarhelyi``, ``random``, ``zero``,
``pretrained`` (the PPO policy shipped with the package) or the path of a run
folder written by ``flock train`` (or of its ``model.zip``).

A trained model can fly a flock of another size: its observation has K neighbour
slots (nearest first), and :class:`LearnedPolicy` maps the evaluated flock's
observation onto them, keeping the K nearest neighbours when more are heard and
leaving slots empty (mask 0) when fewer are.  Every other field must exist in
both scenarios with the same size.
"""

from __future__ import annotations

import json
import pickle
import zipfile
from pathlib import Path

import numpy as np

import flockenv
from baselines.base import Policy
from flockenv.config import FlockConfig
from flockenv.observation import obs_layout
from flockenv.scenarios import make_config

__all__ = ["PRETRAINED", "LearnedPolicy", "load_policy", "policy_label"]

PRETRAINED = Path(flockenv.__file__).resolve().parent / "pretrained" / "ppo-flocking"
_NEIGHBOR_FIELDS = ("neighbor_rel_pos", "neighbor_rel_vel", "neighbor_age", "neighbor_mask")


def policy_label(spec: str) -> str:
    if spec in ("vasarhelyi", "random", "zero", "pretrained"):
        return spec
    p = Path(spec)
    return f"ppo:{p.parent.name if p.suffix == '.zip' else p.name}"


def load_policy(spec: str, config: FlockConfig, seed: int = 0):
    """The policy ``spec`` for flocks of ``config`` (see the module docstring)."""
    from baselines import POLICIES, make_policy

    if spec in POLICIES:
        return make_policy(spec, config, **({"seed": seed} if spec == "random" else {}))
    path = PRETRAINED if spec == "pretrained" else Path(spec)
    if not path.exists():
        raise ValueError(f"policy {spec!r} is neither one of {', '.join([*POLICIES, 'pretrained'])} "
                         f"nor an existing model path")
    return LearnedPolicy(path, config)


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


class LearnedPolicy(Policy):
    """A model trained by ``flock train``, with its observation normalisation."""

    name = "ppo"

    def __init__(self, path, config: FlockConfig):
        from stable_baselines3 import PPO

        path = Path(path)
        folder = path.parent if path.suffix == ".zip" else path
        model_zip = path if path.suffix == ".zip" else path / "model.zip"
        run_json = folder / "run.json"
        if not model_zip.exists():
            raise ValueError(f"no model at {model_zip} (expected a run folder of flock train)")
        if not run_json.exists():
            raise ValueError(f"{run_json} is missing: it records the config the model was trained on")
        try:
            run = json.loads(run_json.read_text())
            model_cfg = make_config(run["scenario"], **_flat_overrides(run["config"]))
        except (json.JSONDecodeError, KeyError, TypeError, ValueError) as e:
            raise ValueError(f"{run_json} is not a valid run record: {e}") from None
        try:
            self.model = PPO.load(model_zip, device="cpu")
        except (zipfile.BadZipFile, ValueError, KeyError, RuntimeError, EOFError) as e:
            raise ValueError(f"{model_zip} is not a readable stable-baselines3 model: {e}") from None
        expected = (next(reversed(obs_layout(model_cfg).values())).stop,)
        if self.model.observation_space.shape != expected:
            raise ValueError(f"{model_zip} takes observations of shape {self.model.observation_space.shape}"
                             f" but its run.json describes {expected}: the files do not belong together")
        self.norm = None
        norm_path = folder / "vecnormalize.pkl"
        if norm_path.exists():
            with open(norm_path, "rb") as f:
                self.norm = pickle.load(f)
        self.model_config, self.config = model_cfg, config
        self.index = _remap(model_cfg, config)
        self.obs_dim = next(reversed(obs_layout(config).values())).stop
        self.path = folder

    def act_batch(self, obs: np.ndarray) -> np.ndarray:
        obs = np.asarray(obs, dtype=np.float32)
        if obs.ndim != 2 or obs.shape[1] != self.obs_dim:
            raise ValueError(f"obs must have shape (M, {self.obs_dim}) (got {obs.shape})")
        x = np.where(self.index >= 0, obs[:, np.maximum(self.index, 0)], 0.0).astype(np.float32)
        if self.norm is not None:
            x = self.norm.normalize_obs(x)
        actions, _ = self.model.predict(x, deterministic=True)
        return np.clip(actions, -1.0, 1.0)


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
