"""The faults of a flock (``config.faults``): drawn at reset, stored in the state's padded
fault arrays, and in force by time.

A fault is ``(agent, kind, start, end, jump)``, ``kind`` an index into
:data:`flockenv.config.FAULT_KINDS`: a lost copter lands for good, a silent radio sends
nothing, a frozen GPS holds its fix, a GPS jump offsets the fix by ``jump``.
"""

from __future__ import annotations

import math

import numpy as np

from flockenv.config import FAULT_KINDS, FlockConfig
from flockenv.sim.state import SimState

__all__ = ["no_faults", "draw_faults", "store_faults", "fault_masks"]


def no_faults(B: int, M: int) -> dict:
    """The fault masks of flocks without faults (read-only)."""
    none = np.zeros((B, M), bool)
    none.flags.writeable = False
    return {**{k: none for k in FAULT_KINDS}, "jump": None}


def draw_faults(cfg: FlockConfig, rng: np.random.Generator) -> list:
    """One flock's faults: the scheduled ones, then the random ones (drawn only when
    asked for, so flocks without random faults keep their random streams)."""
    faults, N, D = cfg.faults, cfg.n_agents, cfg.physics.dim
    kind_of = {k: i for i, k in enumerate(FAULT_KINDS)}
    out = [(agent, kind_of[kind], start, end) for agent, kind, start, end in faults.faults]
    n_lost = int(round(faults.fault_lost_fraction * N))
    if n_lost:
        out += [(int(agent), kind_of["lost"], faults.fault_lost_at, math.inf)
                for agent in rng.permutation(N)[:n_lost]]
    horizon = cfg.max_seconds
    for name, rate in (("radio_off", faults.fault_rate_radio), ("gps", faults.fault_rate_gps),
                       ("lost", faults.fault_rate_lost)):
        if rate <= 0:
            continue
        counts = rng.poisson(rate * horizon, N)
        agents = np.repeat(np.arange(N), counts)
        starts = rng.uniform(0.0, horizon, agents.size)
        ends = starts + rng.exponential(faults.fault_duration, agents.size)
        if name == "lost":
            first = {}
            for agent, start in zip(agents, starts):
                first[agent] = min(first.get(agent, math.inf), start)
            out += [(int(agent), kind_of["lost"], float(start), math.inf)
                    for agent, start in first.items()]
            continue
        kinds = ([kind_of["radio_off"]] * agents.size if name == "radio_off" else
                 np.where(rng.random(agents.size) < 0.5, kind_of["gps_jump"],
                          kind_of["gps_freeze"]))
        out += [(int(agent), int(kind), float(start), float(end))
                for agent, kind, start, end in zip(agents, kinds, starts, ends)]
    jumping = any(kind == kind_of["gps_jump"] for _, kind, _, _ in out)
    jumps = rng.standard_normal((len(out), D)) if jumping else np.zeros((len(out), D))
    jumps *= faults.gps_jump_size / np.maximum(np.linalg.norm(jumps, axis=-1, keepdims=True),
                                               1e-12)
    return [(agent, kind, start, end, jump)
            for (agent, kind, start, end), jump in zip(out, jumps)]


def store_faults(st: SimState, b: int, faults: list) -> None:
    """Store flock ``b``'s faults, growing the padded fault arrays when needed."""
    held = st.fault_start.shape[1]
    if len(faults) > held:
        grow = len(faults) - held
        st.fault_agent = np.pad(st.fault_agent, ((0, 0), (0, grow)))
        st.fault_kind = np.pad(st.fault_kind, ((0, 0), (0, grow)))
        st.fault_start = np.pad(st.fault_start, ((0, 0), (0, grow)), constant_values=np.inf)
        st.fault_end = np.pad(st.fault_end, ((0, 0), (0, grow)), constant_values=np.inf)
        st.fault_jump = np.pad(st.fault_jump, ((0, 0), (0, grow), (0, 0)))
    st.fault_start[b] = np.inf  # padding: never starts
    st.fault_end[b] = np.inf
    for i, (agent, kind, start, end, jump) in enumerate(faults):
        st.fault_agent[b, i], st.fault_kind[b, i] = agent, kind
        st.fault_start[b, i], st.fault_end[b, i], st.fault_jump[b, i] = start, end, jump


def fault_masks(st: SimState, t: np.ndarray, none: dict) -> dict:
    """Per kind, (B, M) bool of the copters with that fault active at times ``t`` (B,);
    and ``"jump"``, the (B, M, D) GPS offset in force (None: no jump).  ``none`` is
    :func:`no_faults` of the batch, returned when no flock has faults."""
    B, M = st.pos.shape[:2]
    if st.faultless:
        return none if none["lost"].shape == (B, M) else no_faults(B, M)
    now = t[:, None] + 1e-9
    active = (st.fault_start <= now) & (now < st.fault_end)                # (B, F)
    onehot = st.fault_agent[..., None] == np.arange(M)                      # (B, F, M)
    out = {k: (onehot & (active & (st.fault_kind == i))[..., None]).any(1)
           for i, k in enumerate(FAULT_KINDS)}
    jumping = onehot & (active & (st.fault_kind == FAULT_KINDS.index("gps_jump")))[..., None]
    out["jump"] = np.einsum("bfm,bfd->bmd", jumping.astype(float), st.fault_jump) \
        if jumping.any() else None
    return out
