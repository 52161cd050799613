"""A stable-baselines3 PPO policy as data, and back again.

Its architecture goes into ``run.json`` (``policy``), its weights, Adam state, update
count and VecNormalize statistics into groups of ``policy.npz``
(:mod:`flockenv.training.runfolder`); :func:`build_policy` rebuilds the
``ActorCriticPolicy`` from the record alone, and the ``load_*`` functions fill it (or
a new VecNormalize) after checking that every array fits.  Nothing here unpickles.
"""

from __future__ import annotations

import contextlib
import functools

import numpy as np

from flockenv.training.limits import MAX_ACTION_DIM, MAX_DEPTH, MAX_LAYER_WIDTH, MAX_OBS_WIDTH

__all__ = ["architecture", "set_layout", "build_policy", "snapshot_check", "policy_group",
           "load_policy_group", "optimizer_group", "load_optimizer_group", "normalize_group",
           "load_normalize_group", "read_pickled"]

_ACTIVATIONS = ("Tanh", "ReLU", "ELU", "LeakyReLU", "GELU", "SiLU")
_ARCH_KEYS = ("observation_shape", "action_low", "action_high", "net_arch", "activation_fn",
              "ortho_init", "log_std_init", "share_features_extractor")


def architecture(policy) -> dict:
    """What :func:`build_policy` needs to rebuild ``policy`` (a plain-JSON dict).  A set
    architecture (:mod:`flockenv.training.extractors`) adds ``features_extractor``: its
    kind (``deepsets``, ``attention``) and the keyword arguments that rebuild it, the
    observation's own-field layout among them."""
    from flockenv.training.extractors import SetExtractor

    act = policy.action_space
    arch = {"library": "stable-baselines3", "class": "ActorCriticPolicy",
            "observation_shape": list(policy.observation_space.shape),
            "action_low": act.low.astype(float).tolist(), "action_high": act.high.astype(float).tolist(),
            "net_arch": policy.net_arch, "activation_fn": policy.activation_fn.__name__,
            "ortho_init": bool(policy.ortho_init), "log_std_init": float(policy.log_std_init),
            "share_features_extractor": bool(policy.share_features_extractor)}
    extractor = policy.features_extractor
    if isinstance(extractor, SetExtractor):
        arch["features_extractor"] = {"kind": extractor.kind, **extractor.config()}
    return arch


def set_layout(arch: dict, source="run.json"):
    """The :class:`~flockenv.training.extractors.SetLayout` of a set architecture's
    record, or None for a flat (MLP) policy."""
    ext = arch.get("features_extractor")
    if ext is None:
        return None
    from flockenv.training.extractors import SetLayout

    if not isinstance(ext, dict) or "layout" not in ext:
        raise ValueError(f"{source}: invalid policy architecture: features_extractor must be an "
                         f"object with kind and layout")
    return SetLayout.from_json(ext["layout"], source)


def _check_architecture(arch, source) -> None:
    if not isinstance(arch, dict):
        raise ValueError(f"{source} has no policy architecture (a 'policy' object)")
    missing = [k for k in _ARCH_KEYS if k not in arch]
    if missing:
        raise ValueError(f"{source}: the policy architecture lacks {missing}")

    def ints(v, most, longest=MAX_DEPTH):
        return isinstance(v, list) and 0 < len(v) <= longest and all(
            isinstance(x, int) and not isinstance(x, bool) and 0 < x <= most for x in v)

    def floats(v):
        return isinstance(v, list) and 0 < len(v) <= MAX_ACTION_DIM and all(
            isinstance(x, (int, float)) and not isinstance(x, bool) and np.isfinite(x) for x in v)

    net = arch["net_arch"]
    good_net = ints(net, MAX_LAYER_WIDTH) or (isinstance(net, dict) and set(net) == {"pi", "vf"}
                                              and all(ints(v, MAX_LAYER_WIDTH) for v in net.values()))
    log_std = arch["log_std_init"]
    problems = [
        (ints(arch["observation_shape"], MAX_OBS_WIDTH, longest=1),
         f"observation_shape must be [size], size at most {MAX_OBS_WIDTH}"),
        (floats(arch["action_low"]) and floats(arch["action_high"])
         and len(arch["action_low"]) == len(arch["action_high"]),
         f"action_low and action_high must be lists of finite numbers of one length, at most "
         f"{MAX_ACTION_DIM}"),
        (good_net, f"net_arch must be a list of 1 to {MAX_DEPTH} layer sizes, each 1 to "
                   f"{MAX_LAYER_WIDTH}, or {{'pi': [...], 'vf': [...]}} of such lists"),
        (arch["activation_fn"] in _ACTIVATIONS, f"activation_fn must be one of {list(_ACTIVATIONS)}"),
        (isinstance(arch["ortho_init"], bool), "ortho_init must be true or false"),
        (isinstance(arch["share_features_extractor"], bool),
         "share_features_extractor must be true or false"),
        (isinstance(log_std, (int, float)) and not isinstance(log_std, bool) and np.isfinite(log_std),
         "log_std_init must be a finite number"),
    ]
    for ok, what in problems:
        if not ok:
            raise ValueError(f"{source}: invalid policy architecture: {what}")
    if arch.get("features_extractor") is not None:
        from flockenv.training.extractors import check_config

        check_config(arch["features_extractor"], source)


def build_policy(arch: dict, source="run.json", width: int | None = None, meta: bool = False):
    """A new ``ActorCriticPolicy`` of architecture ``arch`` (from :func:`architecture`).
    ``width``: a set architecture's observation width to build it for (any number of
    neighbour slots; None: the recorded one); a flat policy takes only its own.
    ``meta``: built on torch's ``meta`` device, shapes without data (no memory, no
    arithmetic), to check files against."""
    import gymnasium
    import torch
    from stable_baselines3.common.policies import ActorCriticPolicy

    policy_class = _meta_policy_class() if meta else ActorCriticPolicy

    _check_architecture(arch, source)
    shape = tuple(arch["observation_shape"])
    kwargs = {}
    layout = set_layout(arch, source)
    if layout is not None:
        from flockenv.training.extractors import check_config

        cls, ext = check_config(arch["features_extractor"], source)
        kwargs = {"features_extractor_class": cls, "features_extractor_kwargs": ext}
        if width is not None:
            layout.k_of(width)
            shape = (int(width),)
    elif width is not None and (int(width),) != shape:
        raise ValueError(f"{source}: the policy takes observations of shape {shape}, not "
                         f"({width},): a flat (mlp) network has a fixed input")
    obs_space = gymnasium.spaces.Box(-np.inf, np.inf, shape, np.float32)
    act_space = gymnasium.spaces.Box(np.array(arch["action_low"], np.float32),
                                     np.array(arch["action_high"], np.float32), dtype=np.float32)
    try:
        with torch.device("meta") if meta else contextlib.nullcontext():
            return policy_class(obs_space, act_space, lambda _progress: 0.0,
                                net_arch=arch["net_arch"],
                                activation_fn=getattr(torch.nn, arch["activation_fn"]),
                                ortho_init=arch["ortho_init"],
                                log_std_init=float(arch["log_std_init"]),
                                share_features_extractor=arch["share_features_extractor"],
                                **kwargs)
    except TypeError as e:   # a features extractor's keyword arguments that do not fit it
        raise ValueError(f"{source}: invalid policy architecture: {e}") from None


@functools.cache
def _meta_policy_class():
    """``ActorCriticPolicy`` that places its layers on the ``meta`` device (it would move
    those of a parameterless features extractor to the CPU)."""
    import torch
    from stable_baselines3.common.policies import ActorCriticPolicy

    class MetaPolicy(ActorCriticPolicy):
        device = property(lambda self: torch.device("meta"))

    return MetaPolicy


def snapshot_check(arch: dict, source, snapshot, width: int | None = None):
    """The ``check`` of :func:`~flockenv.training.runfolder.read_snapshot` for a
    ``policy.npz`` (``snapshot``) of the policy ``arch`` (from ``run.json``, ``source``),
    built for ``width``: it compares the arrays' headers with the architecture before any
    weight is read.  ``policy/*`` must be its parameters, shape for shape;
    ``optimizer/*`` of their shapes (or single numbers); every other array at most as
    long as the observation is wide.  The expected shapes come from the policy built on
    torch's ``meta`` device, which allocates no memory and computes nothing."""
    policy = build_policy(arch, source, width=width, meta=True)
    expected = {k: tuple(v.shape) for k, v in policy.state_dict().items()}
    params = [tuple(p.shape) for p in policy.parameters()]
    longest = max(arch["observation_shape"][0], width or 0)

    def check(headers: dict) -> None:
        stored = {k[len("policy/"):]: shape for k, (shape, _) in headers.items()
                  if k.startswith("policy/")}
        if stored:
            _fit(expected, stored, snapshot)
        for name, (shape, dtype) in headers.items():
            group, _, key = name.partition("/")
            index, _, _ = key.partition(".")
            if group == "policy":
                if dtype.kind != "f":
                    raise ValueError(f"{snapshot}: {name} has dtype {dtype}, not floats")
            elif group == "optimizer" and index.isdigit() and int(index) < len(params):
                if shape not in ((), params[int(index)]):
                    raise ValueError(f"{snapshot}: {name} has shape {shape}, its parameter "
                                     f"{params[int(index)]}")
            elif int(np.prod(shape, dtype=object)) > longest:
                raise ValueError(f"{snapshot}: {name} has shape {shape}, more numbers than the "
                                 f"{longest} inputs of the policy in {source}")

    return check


def _fit(expected: dict, stored: dict, source) -> None:
    """The ``policy/*`` arrays of shapes ``stored`` must be those ``expected`` (both
    {state dict key: shape})."""
    missing, extra = sorted(set(expected) - set(stored)), sorted(set(stored) - set(expected))
    if missing or extra:
        raise ValueError(f"{source}: the weights do not fit the architecture in run.json "
                         f"(missing {missing}, unexpected {extra}): the files do not belong together")
    for key, shape in expected.items():
        if tuple(stored[key]) != tuple(shape):
            raise ValueError(f"{source}: policy/{key} has shape {tuple(stored[key])}, the "
                             f"architecture in run.json needs {tuple(shape)}: the files do not "
                             f"belong together")


def policy_group(policy) -> dict:
    return {k: v.detach().cpu().numpy() for k, v in policy.state_dict().items()}


def load_policy_group(policy, arrays: dict, source) -> None:
    """Fill ``policy`` with ``arrays`` (its state dict), which must fit it exactly."""
    import torch

    expected = policy.state_dict()
    _fit({k: v.shape for k, v in expected.items()}, {k: v.shape for k, v in arrays.items()},
         source)
    policy.load_state_dict({k: torch.as_tensor(np.array(arrays[k])).to(expected[k].dtype)
                            for k in expected}, strict=True)


def optimizer_group(optimizer) -> dict:
    """Adam's per-parameter state as ``INDEX.NAME`` arrays (``0.exp_avg``, ...)."""
    out = {}
    for index, state in optimizer.state_dict()["state"].items():
        for name, value in state.items():
            out[f"{index}.{name}"] = (value.detach().cpu().numpy() if hasattr(value, "detach")
                                      else np.asarray(value))
    return out


def load_optimizer_group(optimizer, arrays: dict, source) -> None:
    import torch

    params = [p for group in optimizer.param_groups for p in group["params"]]
    state: dict[int, dict] = {}
    for key, value in arrays.items():
        index, _, name = key.partition(".")
        if not index.isdigit() or int(index) >= len(params) or not name:
            raise ValueError(f"{source}: optimizer/{key} names no parameter of the policy")
        if name in ("exp_avg", "exp_avg_sq", "max_exp_avg_sq") and \
                value.shape != tuple(params[int(index)].shape):
            raise ValueError(f"{source}: optimizer/{key} has shape {value.shape}, its parameter "
                             f"{tuple(params[int(index)].shape)}")
        state.setdefault(int(index), {})[name] = torch.as_tensor(np.array(value))
    try:
        optimizer.load_state_dict({"state": state,
                                   "param_groups": optimizer.state_dict()["param_groups"]})
    except (ValueError, KeyError, RuntimeError) as e:
        raise ValueError(f"{source}: the optimizer state does not fit: {e}") from None


_NORMALIZE = ("obs_mean", "obs_var", "obs_count", "ret_mean", "ret_var", "ret_count",
              "clip_obs", "clip_reward", "epsilon", "gamma", "norm_obs", "norm_reward")


def normalize_group(venv) -> dict:
    """VecNormalize's statistics and settings (what its pickle would hold that matters);
    without observation normalisation its observation statistics are the identity's
    (mean 0, variance 1, count 0), which nothing applies."""
    if venv.norm_obs:
        obs = {"obs_mean": venv.obs_rms.mean, "obs_var": venv.obs_rms.var,
               "obs_count": venv.obs_rms.count}
    else:
        shape = venv.observation_space.shape
        obs = {"obs_mean": np.zeros(shape), "obs_var": np.ones(shape), "obs_count": 0.0}
    return {**obs, "ret_mean": venv.ret_rms.mean,
            "ret_var": venv.ret_rms.var, "ret_count": venv.ret_rms.count,
            "clip_obs": venv.clip_obs, "clip_reward": venv.clip_reward, "epsilon": venv.epsilon,
            "gamma": venv.gamma, "norm_obs": venv.norm_obs, "norm_reward": venv.norm_reward}


def load_normalize_group(venv_class, env, arrays: dict, source):
    """A new ``venv_class`` (VecNormalize) over ``env`` with the statistics ``arrays``."""
    missing = [k for k in _NORMALIZE if k not in arrays]
    if missing:
        raise ValueError(f"{source}: the normalisation lacks {missing}")
    size = env.observation_space.shape
    if arrays["obs_mean"].shape != size or arrays["obs_var"].shape != size:
        raise ValueError(f"{source}: the normalisation statistics have shape "
                         f"{arrays['obs_mean'].shape}, the environment's observations {size}")
    venv = venv_class(env, norm_obs=bool(arrays["norm_obs"]), norm_reward=bool(arrays["norm_reward"]),
                      clip_obs=float(arrays["clip_obs"]), clip_reward=float(arrays["clip_reward"]),
                      gamma=float(arrays["gamma"]), epsilon=float(arrays["epsilon"]))
    if venv.norm_obs:
        venv.obs_rms.mean, venv.obs_rms.var = (np.array(arrays[k], np.float64)
                                               for k in ("obs_mean", "obs_var"))
        venv.obs_rms.count = float(arrays["obs_count"])
    venv.ret_rms.mean, venv.ret_rms.var = (np.array(arrays[k], np.float64) for k in ("ret_mean", "ret_var"))
    venv.ret_rms.count = float(arrays["ret_count"])
    return venv


def read_pickled(model_zip, norm_path, why: str):
    """``(model, venv)``: the PPO model of ``model_zip`` and the ``VecNormalize`` of
    ``norm_path`` (None where there is no such file), unpickled; the caller has made sure
    the user trusts them (``why`` says who reads them, in the warning).  A file that does
    not unpickle to what it should is a ``ValueError`` naming it."""
    import pickle
    from pathlib import Path

    from stable_baselines3 import PPO
    from stable_baselines3.common.vec_env import VecNormalize

    from flockenv.training.runfolder import warn_pickle

    model_zip = Path(model_zip)
    norm_path = Path(norm_path) if norm_path is not None and Path(norm_path).exists() else None
    warn_pickle([model_zip] + ([norm_path] if norm_path else []), why)
    try:
        model = PPO.load(model_zip, device="cpu")
    except Exception as e:   # unpickling a foreign file can fail in any way
        raise ValueError(f"{model_zip} is not a readable stable-baselines3 model: "
                         f"{type(e).__name__}: {e}") from None
    if norm_path is None:
        return model, None
    try:
        with open(norm_path, "rb") as f:
            venv = pickle.load(f)
    except Exception as e:
        raise ValueError(f"{norm_path} is not a readable VecNormalize: "
                         f"{type(e).__name__}: {e}") from None
    if not isinstance(venv, VecNormalize):
        raise ValueError(f"{norm_path} holds a {type(venv).__name__}, not a VecNormalize")
    return model, venv
