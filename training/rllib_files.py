"""An RLlib PPO module as data, and back again, without RLlib.

``flockenv train --algo rllib-ppo`` records the shared module's architecture in
``run.json`` (``policy``: :func:`architecture`) and its weights in ``policy.npz``
(group ``module``: the module's state dict under RLlib's own names,
:mod:`flockenv.training.runfolder`).  :func:`build_actor` rebuilds from those two
alone, with torch and numpy, the part of the module that flies: the actor's MLP
encoder and the policy head, whose output is the mean of the action distribution
(the first half of it when the log-std is not a free parameter).  The value network
and the log-std are not needed to fly and are left out.  So a run folder of RLlib
flies where RLlib is not installed, and nothing is unpickled.
"""

from __future__ import annotations

import numpy as np

__all__ = ["ACTIVATIONS", "architecture", "check_architecture", "build_actor", "Actor"]

#: RLlib's names of the hidden layers' activation (``fcnet_activation``) -> torch's module
#: (``None``: no activation, RLlib's ``linear``).
ACTIVATIONS = {"tanh": "Tanh", "relu": "ReLU", "linear": None, "silu": "SiLU", "elu": "ELU"}
_KEYS = ("observation_shape", "action_low", "action_high", "fcnet_hiddens", "fcnet_activation",
         "vf_share_layers", "free_log_std")
#: Where RLlib's DefaultPPOTorchRLModule keeps the actor's layers and the policy head.
_ENCODER = {False: "encoder.actor_encoder.net.mlp.", True: "encoder.encoder.net.mlp."}
_HEAD = "pi.net.mlp."
#: Arrays of the module that flying does not use: the value network, the log-std.
_UNUSED = ("encoder.critic_encoder.", "vf.", "pi.log_std")


def architecture(config, net_arch, normalize: bool) -> dict:
    """The ``policy`` record of a module with hidden layers ``net_arch`` that flies flocks
    of ``config`` (plain JSON); ``normalize``: it sees normalised observations."""
    from flockenv.observation import obs_layout

    dim = config.physics.dim
    return {"library": "ray.rllib", "class": "DefaultPPOTorchRLModule",
            "observation_shape": [next(reversed(obs_layout(config).values())).stop],
            "action_low": [-1.0] * dim, "action_high": [1.0] * dim,
            "fcnet_hiddens": [int(h) for h in net_arch], "fcnet_activation": "tanh",
            "vf_share_layers": False, "free_log_std": True, "normalize": bool(normalize)}


def check_architecture(arch, source="run.json") -> None:
    """A ValueError naming ``source`` unless ``arch`` is a valid ``policy`` record."""
    if not isinstance(arch, dict) or any(k not in arch for k in _KEYS):
        raise ValueError(f"{source}: the policy architecture must have {list(_KEYS)}")

    def ints(v):
        return isinstance(v, list) and all(isinstance(x, int) and not isinstance(x, bool)
                                           and x > 0 for x in v)

    def floats(v):
        return isinstance(v, list) and v and all(isinstance(x, (int, float))
                                                 and not isinstance(x, bool) for x in v)

    shape, hidden = arch["observation_shape"], arch["fcnet_hiddens"]
    ok = (ints(shape) and len(shape) == 1 and ints(hidden)
          and isinstance(arch["fcnet_activation"], str) and arch["fcnet_activation"] in ACTIVATIONS
          and isinstance(arch["vf_share_layers"], bool) and isinstance(arch["free_log_std"], bool)
          and floats(arch["action_low"]) and floats(arch["action_high"])
          and len(arch["action_low"]) == len(arch["action_high"]))
    if not ok:
        raise ValueError(f"{source}: invalid policy architecture {arch!r} (observation_shape "
                         f"[size], fcnet_hiddens a list of sizes > 0, fcnet_activation one of "
                         f"{list(ACTIVATIONS)}, vf_share_layers and free_log_std true or false, "
                         f"action_low and action_high lists of numbers of one length)")


class Actor:
    """The deterministic actor of an RLlib PPO module: (M, obs) float32 observations ->
    (M, dim) mean actions, as RLlib's ``forward_inference`` and the deterministic
    distribution give them."""

    def __init__(self, net, observation_size: int, action_size: int):
        self.net, self.observation_size, self.action_size = net, observation_size, action_size

    def __call__(self, x: np.ndarray) -> np.ndarray:
        import torch

        with torch.no_grad():
            out = self.net(torch.from_numpy(np.ascontiguousarray(x, dtype=np.float32)))
        return out[:, :self.action_size].numpy()


def build_actor(arch, arrays: dict, *, record="run.json", weights="policy.npz") -> Actor:
    """The :class:`Actor` of the ``policy`` record ``arch``, filled from the module's
    arrays (``policy.npz``'s group ``module``); ``record`` and ``weights`` name the two
    files in errors."""
    import torch
    from torch import nn

    check_architecture(arch, record)
    sizes = [arch["observation_shape"][0], *arch["fcnet_hiddens"]]
    dim = len(arch["action_low"])
    activation = ACTIVATIONS[arch["fcnet_activation"]]
    layers, names = [], {}                       # torch's name -> RLlib's name
    for a, b in zip(sizes, sizes[1:]):           # RLlib's TorchMLP: Linear (+ activation) each
        for p in ("weight", "bias"):
            names[f"{len(layers)}.{p}"] = f"{_ENCODER[arch['vf_share_layers']]}{len(layers)}.{p}"
        layers.append(nn.Linear(a, b))
        if activation is not None:
            layers.append(getattr(nn, activation)())
    for p in ("weight", "bias"):
        names[f"{len(layers)}.{p}"] = f"{_HEAD}0.{p}"
    layers.append(nn.Linear(sizes[-1], dim if arch["free_log_std"] else 2 * dim))
    net = nn.Sequential(*layers)
    expected = net.state_dict()
    used = set(names.values())
    missing = sorted(n for n in used if n not in arrays)
    extra = sorted(k for k in arrays if k not in used and not k.startswith(_UNUSED))
    bad = [names[t] for t, v in expected.items()
           if names[t] in arrays and np.shape(arrays[names[t]]) != tuple(v.shape)]
    if missing or extra or bad:
        raise ValueError(f"{weights}: the weights do not fit the architecture in {record} "
                         f"(missing {missing}, unexpected {extra}, other shapes {bad}): the "
                         f"files do not belong together")
    net.load_state_dict({t: torch.as_tensor(np.array(arrays[r]), dtype=expected[t].dtype)
                         for t, r in names.items()}, strict=True)
    net.eval()
    return Actor(net, sizes[0], dim)
