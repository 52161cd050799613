"""Scripted policies with one interface: ``act(obs_dict) -> action_dict`` and the batched
``act_batch(obs (M, obs_dim)) -> actions (M, dim)``.  They see only observations.

    policy = baselines.make_policy("vasarhelyi", env)
"""

from __future__ import annotations

import difflib

from flockenv.baselines.base import Policy
from flockenv.baselines.simple import RandomPolicy, ZeroPolicy
from flockenv.baselines.vasarhelyi import VasarhelyiParams, VasarhelyiPolicy, circle_packing_radius, transfer
from flockenv.baselines.vasarhelyi2018 import Vasarhelyi2018Params, Vasarhelyi2018Policy, braking_curve

__all__ = ["Policy", "VasarhelyiPolicy", "VasarhelyiParams", "Vasarhelyi2018Policy", "Vasarhelyi2018Params",
           "RandomPolicy", "ZeroPolicy", "POLICIES", "make_policy", "circle_packing_radius", "transfer",
           "braking_curve"]

POLICIES = {p.name: p for p in (VasarhelyiPolicy, Vasarhelyi2018Policy, RandomPolicy, ZeroPolicy)}


def make_policy(name: str, env_or_config, **kwargs):
    """The scripted policy ``name`` (one of :data:`POLICIES`) for an env or config."""
    if name not in POLICIES:
        close = difflib.get_close_matches(str(name), POLICIES, n=1)
        hint = f"; did you mean {close[0]!r}?" if close else ""
        raise ValueError(f"unknown policy {name!r}{hint} (known: {', '.join(POLICIES)})")
    return POLICIES[name](env_or_config, **kwargs)
