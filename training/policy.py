"""Policies by name or path: the scripted baselines and trained models, one interface.

``load_policy(spec, config)`` accepts ``package.module:factory`` (a policy written outside
the package: ``factory(config, layout)`` returns an object with ``act_batch``), a built-in name (:func:`flockenv.baselines.built_in_names`:
``vasarhelyi``, ``vasarhelyi2018``, ``random``, ``zero``, ``pretrained``, the PPO policy
shipped with the package, and the shipped tuned parameter sets), the folder of a tuned
parameter set written by ``flockenv tune`` (:func:`read_tuned`: the scripted law with the
parameters of its ``params.json``, plain data) or the path of a run
folder written by ``flockenv train`` (or of a ``policy.npz`` in it or in its
``checkpoints/``): its ``run.json`` says which algorithm made it,
stable-baselines3 (:class:`LearnedPolicy`) or RLlib (``--algo rllib-ppo``,
:class:`RLlibPolicy`).  Both rebuild the network from the architecture in
``run.json`` and fill it from ``policy.npz`` (:mod:`flockenv.training.runfolder`):
nothing is unpickled, and an RLlib run flies without RLlib.  A folder with only
stable-baselines3's ``model.zip`` (and ``vecnormalize.pkl``) or an RLlib checkpoint
holds pickles, which can run any code when loaded: it is loaded only with
``trust=True`` (``--trust-pickles``), with a warning; ``flockenv convert`` turns it
into the safe format once.

A trained model can fly a flock of another size.  A flat (``mlp``) model's observation
has K neighbour slots (nearest first), and :class:`TrainedPolicy` maps the evaluated
flock's observation onto them, keeping the K nearest neighbours when more are heard and
leaving slots empty (mask 0) when fewer are.  A set architecture (``deepsets``,
``attention``: :mod:`flockenv.training.extractors`) has no K of its own: it is rebuilt for
the evaluated flock's slots and reads every one of them, its own fields found by the
layout recorded in ``run.json``.  A model trained in its heading frame
(:mod:`flockenv.training.heading`) is flown in it.  Every other field must exist in
both scenarios with the same size.  A field the evaluated flock has and the model was
never trained with (a model trained before the observation contract has no masks, r0 or
v_flock) is refused by default; ``unseen="drop"`` leaves such fields out of the model's
input instead (:attr:`TrainedPolicy.unseen_fields` names them), which ``flockenv benchmark``
uses so that older models fly every condition, and says so on its scorecard.
"""

from __future__ import annotations

import importlib
from abc import abstractmethod
from pathlib import Path

import numpy as np

from flockenv.baselines import (TRAINED, TUNED_FILE, built_in_folder, built_in_names,
                                make_policy)
from flockenv.baselines.base import Policy
from flockenv.config import FlockConfig, make_config
from flockenv.observation import obs_layout
from flockenv.threads import limit_torch
from flockenv.training.runfolder import (CHECKPOINTS, POLICY_FILE, RUN_JSON, ObsNormalization,
                                         read_json, read_snapshot, untrusted, warn_pickle)

__all__ = ["PRETRAINED", "TrainedPolicy", "LearnedPolicy", "RLlibPolicy", "load_policy",
           "is_outside", "outside_factory", "from_factory", "OutsidePolicy",
           "flight_overrides", "policy_label", "read_run", "run_files", "TUNED_FORMAT",
           "TUNED_LAWS", "is_tuned", "read_tuned"]

PRETRAINED = TRAINED["pretrained"]
#: The format tag of a tuned parameter set's ``params.json``.
TUNED_FORMAT = "flockenv-tuned/1"
#: The scripted laws a tuned parameter set may name, and their parameters' dataclass
#: (module of :mod:`flockenv.baselines`, class).
TUNED_LAWS = {"vasarhelyi": ("vasarhelyi", "VasarhelyiParams"),
              "vasarhelyi2018": ("vasarhelyi2018", "Vasarhelyi2018Params")}
_NEIGHBOR_FIELDS = ("neighbor_rel_pos", "neighbor_rel_vel", "neighbor_age", "neighbor_mask")
RLLIB_HINT = 'pip install "flockenv[rllib]"'
#: What a trained model does with observation fields it never saw (:func:`_remap`).
UNSEEN = ("error", "drop")


def run_files(path) -> tuple[Path, Path | None]:
    """(run folder, the file asked for or None) of a path given as a policy: a folder,
    its ``policy.npz`` or ``model.zip``, or a ``checkpoints/policy_*_steps.npz``."""
    p = Path(path)
    if p.suffix in (".npz", ".zip"):
        folder = p.parent.parent if p.parent.name == CHECKPOINTS else p.parent
        return folder, p
    return p, None


def is_outside(spec: str) -> bool:
    """Whether ``spec`` names a policy written outside the package, ``package.module:factory``
    (not a built-in name, not an existing path, and with a colon)."""
    return spec not in built_in_names() and not Path(spec).exists() and ":" in spec


def outside_factory(spec: str):
    """The factory ``package.module:factory`` names, imported (from PYTHONPATH)."""
    module_name, _, attr = spec.partition(":")
    if not module_name or not attr:
        raise ValueError(f"policy {spec!r}: an outside policy is given as package.module:factory")
    try:
        module = importlib.import_module(module_name)
    except ImportError as e:
        raise ValueError(f"policy {spec!r}: cannot import {module_name} ({e}); is its folder on "
                         "PYTHONPATH?") from None
    try:
        obj = module
        for part in attr.split("."):
            obj = getattr(obj, part)
    except AttributeError:
        raise ValueError(f"policy {spec!r}: {module_name} has no {attr}") from None
    if not callable(obj):
        raise ValueError(f"policy {spec!r}: {attr} is not callable")
    return obj


class OutsidePolicy(Policy):
    """A policy written outside the package, with the interface every policy has: its own
    ``act_batch`` (and ``reset``, if it has one), and ``act`` over them."""

    def __init__(self, inner, source: str):
        self.inner, self.name = inner, source

    def reset(self, seeds) -> None:
        if callable(getattr(self.inner, "reset", None)):
            self.inner.reset(seeds)

    def act_batch(self, obs: np.ndarray) -> np.ndarray:
        return self.inner.act_batch(obs)


def from_factory(factory, config: FlockConfig, source: str):
    """The policy ``factory(config, layout)`` makes for flocks of ``config`` (``layout``:
    :func:`flockenv.observation.obs_layout`), checked to have ``act_batch``; whatever the
    factory raises is a ValueError naming ``source``."""
    try:
        policy = factory(config, obs_layout(config))
    except ValueError:
        raise
    except Exception as e:   # the policy's own code: report it, whatever it raised
        raise ValueError(f"policy {source}: its factory failed: {type(e).__name__}: {e}") from None
    if not callable(getattr(policy, "act_batch", None)):
        raise ValueError(f"policy {source}: the factory returned {type(policy).__name__}, "
                         "which has no act_batch(obs) method")
    return OutsidePolicy(policy, source)


def policy_label(spec: str) -> str:
    """The name a policy is shown under: a built-in name itself, ``tuned:<folder>`` for a
    tuned parameter set, ``ppo:<folder>`` or ``rllib:<folder>`` for a run folder, the spec
    itself for ``package.module:factory``."""
    if spec in built_in_names() or is_outside(spec):
        return spec
    if is_tuned(spec):
        return f"tuned:{Path(spec).name}"
    folder, _ = run_files(spec)
    try:
        algo = read_json(folder / RUN_JSON, "run record")["args"]["algo"]
    except (ValueError, KeyError, TypeError):
        algo = "ppo"
    return f"{'rllib' if algo == 'rllib-ppo' else 'ppo'}:{folder.name}"


def load_policy(spec: str, config: FlockConfig, seed: int = 0, trust: bool = False,
                unseen: str = "error"):
    """The policy ``spec`` for flocks of ``config`` (see the module docstring);
    ``trust`` allows unpickling a folder's foreign files (a warning says so); ``unseen``
    (trained models only): ``"error"`` refuses a flock whose observation has fields the
    model never saw, ``"drop"`` leaves them out of its input."""
    from flockenv.baselines import POLICIES

    if spec in POLICIES:
        return make_policy(spec, config, **({"seed": seed} if spec == "random" else {}))
    if is_outside(spec):
        return from_factory(outside_factory(spec), config, spec)
    path = _spec_path(spec)
    if not path.exists():
        raise ValueError(f"policy {spec!r} is neither one of {', '.join(built_in_names())}, "
                         f"an existing model path, nor package.module:factory")
    if is_tuned(path):
        law, params = read_tuned(path)
        return make_policy(law, config, **params)
    folder, _ = run_files(path)
    limit_torch()   # the thread policy's count, else one: the simulator's loops take the cores
    if read_run(folder)["args"]["algo"] == "rllib-ppo":
        return RLlibPolicy(path, config, trust=trust, unseen=unseen)
    return LearnedPolicy(path, config, trust=trust, unseen=unseen)


def _spec_path(spec: str) -> Path:
    """Where the policy ``spec`` (a built-in model or tuned set, or a path) lives."""
    return built_in_folder(spec) or Path(spec)


def is_tuned(spec) -> bool:
    """Whether ``spec`` (a built-in name or a path) is a tuned parameter set: a folder
    holding a ``params.json``."""
    path = _spec_path(str(spec))
    return path.is_dir() and (path / TUNED_FILE).is_file()


def read_tuned(folder) -> tuple[str, dict]:
    """``(law, params)`` of the tuned parameter set in ``folder``: its ``params.json``
    (``{"format": TUNED_FORMAT, "policy": law, "params": {name: number}}``), read as
    data only and capped in size (:func:`~flockenv.training.runfolder.read_json`), every
    parameter checked by the law's own dataclass.  A defect is a ValueError naming the
    file and the parameter."""
    import dataclasses
    import importlib
    import math

    path = Path(folder) / TUNED_FILE
    doc = read_json(path, "tuned parameter set")
    bad = f"{path} is not a valid tuned parameter set"
    if not isinstance(doc, dict) or doc.get("format") != TUNED_FORMAT:
        raise ValueError(f"{bad}: its format must be {TUNED_FORMAT!r}")
    law = doc.get("policy")
    if law not in TUNED_LAWS:
        raise ValueError(f"{bad}: policy must be one of {list(TUNED_LAWS)} (got {law!r})")
    params = doc.get("params")
    if not isinstance(params, dict):
        raise ValueError(f"{bad}: params must be an object of parameter names and numbers")
    module, cls = TUNED_LAWS[law]
    dataclass = getattr(importlib.import_module(f"flockenv.baselines.{module}"), cls)
    known = {f.name for f in dataclasses.fields(dataclass)}
    for name, value in params.items():
        if name not in known:
            raise ValueError(f"{bad}: {name!r} is no parameter of {law} "
                             f"(known: {', '.join(sorted(known))})")
        if isinstance(value, bool) or not isinstance(value, (int, float)) \
                or not math.isfinite(value):
            raise ValueError(f"{bad}: parameter {name} must be a finite number (got {value!r})")
    try:
        dataclass(**params)
    except ValueError as e:
        raise ValueError(f"{bad}: {e}") from None
    return law, dict(params)


def read_run(folder) -> dict:
    """The ``run.json`` of a run folder, checked: it holds the scenario and config the
    model was trained on (``model_config``, a :class:`FlockConfig`, is added) and the
    training algorithm (``args.algo``: ``ppo`` when the record predates the field)."""
    run_json = Path(folder) / RUN_JSON
    if not run_json.exists():
        raise ValueError(f"{run_json} is missing: it records the config the model was trained on")
    run = read_json(run_json, "run record")
    try:
        if not isinstance(run, dict):
            raise TypeError("it is not an object")
        run["model_config"] = make_config(run["scenario"], **_flat_overrides(run["config"]))
        run.setdefault("args", {}).setdefault("algo", "ppo")
        if run["args"]["algo"] not in ("ppo", "rllib-ppo"):
            raise ValueError(f"unknown algo {run['args']['algo']!r}")
    except Exception as e:   # any defect of the record's data, which is checked by building it
        raise ValueError(f"{run_json} is not a valid run record: {type(e).__name__}: {e}") from None
    return run


def _hint(eval_cfg: FlockConfig) -> str:
    return ("" if eval_cfg.obs.obs_contract else
            " (a model trained under the observation contract flies with obs_contract=True)")


def flight_overrides(specs, overrides: dict) -> dict:
    """What a flight of the policies ``specs`` must set besides ``overrides``: a run folder
    trained under the observation contract (every field present whatever the config) is
    flown with ``obs_contract=True``, unless ``overrides`` says otherwise.  Every policy of
    a comparison flies that same config: the contract changes the observation's layout,
    not the flight."""
    from flockenv.baselines import POLICIES

    if "obs_contract" in overrides:
        return {}
    for spec in specs:
        path = _spec_path(spec)
        if spec in POLICIES or not path.exists() or is_tuned(spec):
            continue
        try:
            run = read_run(run_files(path)[0])
        except ValueError:
            continue  # loading it names the defect
        if run["model_config"].obs.obs_contract:
            return {"obs_contract": True}
    return {}


def _remap(model_cfg: FlockConfig, eval_cfg: FlockConfig, unseen: str = "error") -> np.ndarray:
    """Index into the evaluated observation for each model input (-1: fill with 0).

    Fields of the evaluated observation that the model never saw raise a ``ValueError``
    (``unseen="error"``) or are left out of the model's input (``unseen="drop"``)."""
    if unseen not in UNSEEN:
        raise ValueError(f"unseen must be one of {list(UNSEEN)} (got {unseen!r})")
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
                             f"scenario {eval_cfg.scenario!r} does not have{_hint(eval_cfg)}")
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
    if extra and unseen == "error":
        raise ValueError(f"scenario {eval_cfg.scenario!r} has observation fields the model never "
                         f"saw: {sorted(extra)}")
    return index


def _set_remap(layout, eval_cfg: FlockConfig, unseen: str = "error") -> np.ndarray:
    """Index into the evaluated observation for each input of a set architecture: its own
    fields (by name, in the recorded order) and every neighbour slot of ``eval_cfg``."""
    if unseen not in UNSEEN:
        raise ValueError(f"unseen must be one of {list(UNSEEN)} (got {unseen!r})")
    if eval_cfg.physics.dim != layout.dim:
        raise ValueError(f"the model flies dim={layout.dim}; the scenario has "
                         f"dim={eval_cfg.physics.dim}")
    src = obs_layout(eval_cfg)
    dst = layout.layout(eval_cfg.n_neighbors)
    index = np.full(next(reversed(dst.values())).stop, -1, dtype=np.int64)
    for name, d in dst.items():
        if name not in src:
            raise ValueError(f"the model was trained with observation field {name!r}, which "
                             f"scenario {eval_cfg.scenario!r} does not have{_hint(eval_cfg)}")
        if src[name].stop - src[name].start != d.stop - d.start:
            raise ValueError(f"observation field {name!r} differs in size between the model "
                             f"and scenario {eval_cfg.scenario!r}")
        index[d] = np.arange(src[name].start, src[name].stop)
    extra = set(src) - set(dst)
    if extra and unseen == "error":
        raise ValueError(f"scenario {eval_cfg.scenario!r} has observation fields the model never "
                         f"saw: {sorted(extra)}")
    return index


class TrainedPolicy(Policy):
    """What every policy of a run folder shares: the run record, the config the model
    was trained on, and the mapping of the evaluated flock's observation onto the
    model's input.  Subclasses load the model and turn model inputs into actions
    (:meth:`_act`)."""

    #: Fields of the evaluated observation left out of the model's input (``unseen="drop"``).
    unseen_fields: tuple = ()

    def _bind(self, folder: Path, run: dict, config: FlockConfig, input_shape, source,
              unseen: str = "error", set_layout=None) -> None:
        """``set_layout``: a set architecture's :class:`~flockenv.training.extractors.
        SetLayout`, whose network takes every neighbour slot of ``config`` (no remapping
        onto K slots of its own)."""
        model_cfg = run["model_config"]
        self.run, self.model_config, self.config = run, model_cfg, config
        if set_layout is not None:
            self.index = _set_remap(set_layout, config, unseen)
            seen = {n for n, _ in set_layout.own} | set(_NEIGHBOR_FIELDS)
        else:
            expected = (next(reversed(obs_layout(model_cfg).values())).stop,)
            if tuple(input_shape) != expected:
                raise ValueError(f"{source} takes observations of shape {tuple(input_shape)} but "
                                 f"its run.json describes {expected}: the files do not belong "
                                 f"together")
            self.index = _remap(model_cfg, config, unseen)
            seen = set(obs_layout(model_cfg))
        self.unseen_fields = tuple(n for n in obs_layout(config) if n not in seen)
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


def _heading_frame(run: dict, layout, config: FlockConfig, source):
    """The :class:`~flockenv.training.heading.HeadingFrame` of a model that sees and acts in
    its heading frame (``run.json``'s ``policy.frame``), over its input layout; else None."""
    frame = run["policy"].get("frame")
    if frame is None:
        return None
    if not isinstance(frame, dict) or frame.get("kind") != "heading" \
            or not isinstance(frame.get("vectors"), list):
        raise ValueError(f"{source}: invalid policy frame {frame!r} "
                         f"(expected {{'kind': 'heading', 'vectors': [...]}})")
    from flockenv.training.heading import HeadingFrame

    inputs = layout.layout(config.n_neighbors) if layout is not None else obs_layout(run["model_config"])
    return HeadingFrame(inputs, frame["vectors"], config.physics.dim)


def _snapshot_path(folder: Path, asked: Path | None) -> Path | None:
    """The ``policy.npz`` to load: the one asked for, else the folder's; None if none."""
    if asked is not None and asked.suffix == ".npz":
        return asked
    path = folder / POLICY_FILE
    return path if path.exists() else None


def _snapshot_of(folder: Path, asked: Path | None):
    """The ``policy.npz`` to load (:func:`_snapshot_path`), read; None if none."""
    path = _snapshot_path(folder, asked)
    return None if path is None else read_snapshot(path)


class LearnedPolicy(TrainedPolicy):
    """A model trained by ``flockenv train`` (stable-baselines3), with its observation
    normalisation: the ``ActorCriticPolicy`` rebuilt from ``run.json`` and filled from
    ``policy.npz``; or, with ``trust``, stable-baselines3's own ``model.zip`` and
    ``vecnormalize.pkl``."""

    name = "ppo"

    def __init__(self, path, config: FlockConfig, trust: bool = False, unseen: str = "error"):
        folder, asked = run_files(path)
        run = read_run(folder)
        snapshot = None if asked is not None and asked.suffix == ".zip" else _snapshot_path(folder, asked)
        layout = None
        if snapshot is not None:
            layout = self._load_safe(folder, run, snapshot, config)
        else:
            self._load_pickles(folder, asked or folder / "model.zip", trust)
        self._bind(folder, run, config, self.policy.observation_space.shape, self.source, unseen,
                   set_layout=layout)
        self.frame = (_heading_frame(run, layout, config, folder / RUN_JSON)
                      if snapshot is not None else None)

    def _load_safe(self, folder: Path, run: dict, path: Path, config: FlockConfig):
        """Rebuild the policy and fill it from the ``policy.npz`` at ``path``; returns its
        set layout (None: a flat network).  A set architecture is built for ``config``'s
        neighbour slots.  The architecture is checked against its caps and the arrays'
        headers against the architecture before any weight is read or any layer built."""
        from flockenv.training.sb3_files import (build_policy, load_policy_group, set_layout,
                                                 snapshot_check)

        arch = run.get("policy")
        if not isinstance(arch, dict) or arch.get("library") != "stable-baselines3":
            raise ValueError(f"{folder / RUN_JSON} has no stable-baselines3 policy architecture "
                             f"('policy'), which {path.name} needs to be rebuilt")
        layout = set_layout(arch, folder / RUN_JSON)
        width = None
        if layout is not None:
            width = next(reversed(layout.layout(config.n_neighbors).values())).stop
        check = snapshot_check(arch, folder / RUN_JSON, path, width=width)
        snapshot = read_snapshot(path, check=check)
        self.policy = build_policy(arch, folder / RUN_JSON, width=width)
        load_policy_group(self.policy, snapshot.group("policy"), snapshot.path)
        self.policy.set_training_mode(False)
        size = self.policy.observation_space.shape[0]
        norm = snapshot.groups.get("normalize")
        if arch.get("normalize", True) and norm is None:
            raise ValueError(f"{snapshot.path} has no normalize/* statistics, which the policy "
                             f"of {folder / RUN_JSON} was trained with")
        use = norm is not None and bool(norm.get("norm_obs", True))
        if use and layout is not None:
            raise ValueError(f"{snapshot.path} normalises observations per input, which a set "
                             f"architecture (any number of neighbour slots) cannot use")
        self.norm = ObsNormalization.from_group(norm, snapshot.path, size) if use else None
        self.source, self.timesteps = snapshot.path, snapshot.timesteps
        return layout

    def _load_pickles(self, folder: Path, model_zip: Path, trust: bool) -> None:
        from flockenv.training.sb3_files import read_pickled

        if not model_zip.exists():
            raise ValueError(f"no model in {folder}: no {POLICY_FILE} (nor model.zip); expected "
                             f"a run folder of flockenv train")
        norm_path = folder / "vecnormalize.pkl"
        pickles = [model_zip] + ([norm_path] if norm_path.exists() else [])
        if not trust:
            raise untrusted(pickles, "stable-baselines3's model format")
        model, venv = read_pickled(model_zip, norm_path, "stable-baselines3's model format")
        self.policy, self.norm, self.source = model.policy, None, model_zip
        self.timesteps = int(model.num_timesteps)
        if venv is not None:
            size = self.policy.observation_space.shape[0]
            self.norm = ObsNormalization.from_group(
                {"obs_mean": venv.obs_rms.mean, "obs_var": venv.obs_rms.var,
                 "obs_count": venv.obs_rms.count, "clip_obs": venv.clip_obs,
                 "epsilon": venv.epsilon}, norm_path, size) if venv.norm_obs else None

    def _act(self, x: np.ndarray) -> np.ndarray:
        if self.frame is not None:
            x, R = self.frame.observe(x)
        if self.norm is not None:
            x = self.norm.normalize(x)
        actions, _ = self.policy.predict(x, deterministic=True)
        return actions if self.frame is None else self.frame.act(actions, R)


class RLlibPolicy(TrainedPolicy):
    """A policy trained by ``flockenv train --algo rllib-ppo``, behind the observation
    normalisation it was trained with, acting with the mean of its action distribution:
    the module's actor rebuilt from ``run.json`` and filled from ``policy.npz`` with torch
    alone (:mod:`flockenv.training.rllib_files`: RLlib need not be installed), or, with
    ``trust``, RLlib's own module read from the pickled checkpoint (without starting Ray)."""

    name = "rllib-ppo"

    def __init__(self, path, config: FlockConfig, trust: bool = False, unseen: str = "error"):
        folder, asked = run_files(path)
        run = read_run(folder)
        snapshot = _snapshot_of(folder, asked)
        if snapshot is not None:
            shape = self._load_safe(folder, run, snapshot)
        else:
            shape = self._load_checkpoint(folder, run, trust)
        self._bind(folder, run, config, shape, self.source, unseen)

    def _load_safe(self, folder: Path, run: dict, snapshot) -> tuple:
        """The actor and the normalisation from ``policy.npz``; returns the input shape."""
        from flockenv.training.rllib_files import build_actor

        self.actor = build_actor(run.get("policy"), snapshot.group("module"),
                                 record=folder / RUN_JSON, weights=snapshot.path)
        norm = snapshot.groups.get("normalize")
        if run["args"].get("normalize", True) and norm is None:
            raise ValueError(f"{snapshot.path} has no normalize/* statistics, which the "
                             f"policy of {folder / RUN_JSON} was trained with")
        size = self.actor.observation_size
        self.filter = ObsNormalization.from_group(norm, snapshot.path, size) if norm else None
        self.source = snapshot.path
        return (size,)

    def _load_checkpoint(self, folder: Path, run: dict, trust: bool) -> tuple:
        """RLlib's module and filter from the pickled checkpoint; returns the input shape."""
        try:
            from flockenv.training.rllib import (CHECKPOINT, SharedObsFilter, filter_path,
                                                 mean_action, module_path, quiet_rllib)
        except ImportError as e:
            raise ValueError(f"{folder} is an RLlib run without {POLICY_FILE}; loading its "
                             f"checkpoint needs RLlib: {RLLIB_HINT} ({e}), or convert it once "
                             f"where RLlib is installed (flockenv convert)") from None
        checkpoint = (folder / CHECKPOINT).resolve()   # RLlib takes absolute paths (or URIs)
        if not module_path(checkpoint).is_dir():
            raise ValueError(f"no model in {folder}: no {POLICY_FILE} and no RLlib checkpoint "
                             f"with a module at {module_path(checkpoint)} (expected a run "
                             f"folder of flockenv train --algo rllib-ppo)")
        if not trust:
            raise untrusted([folder / CHECKPOINT], "an RLlib checkpoint")
        warn_pickle([folder / CHECKPOINT], "an RLlib checkpoint")
        from ray.rllib.core.rl_module.rl_module import RLModule

        try:  # unpickling arbitrary checkpoint files can fail in many ways; report them all
            with quiet_rllib():
                self.module = RLModule.from_checkpoint(module_path(checkpoint))
                self.filter = (SharedObsFilter.from_checkpoint(filter_path(checkpoint))
                               if run["args"].get("normalize", True) else None)
        except Exception as e:
            raise ValueError(f"{checkpoint} is not a readable RLlib checkpoint: "
                             f"{type(e).__name__}: {e}") from None
        self.actor, self.source = mean_action(self.module), checkpoint
        return self.module.observation_space.shape

    def _act(self, x: np.ndarray) -> np.ndarray:
        if self.filter is not None:
            x = self.filter.normalize(x)
        return self.actor(x)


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
