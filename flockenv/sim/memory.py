"""What a simulator will allocate, checked before it allocates it.

The largest arrays of a :class:`~flockenv.sim.core.Simulator` grow with products of
config values (flocks x copters x radio capacity x the broadcasts a delay keeps waiting),
so a valid-looking config can ask for more memory than the machine has.  :func:`check`
adds up what the state and the simulator's own buffers need, and what the interface
stepping it builds each step (an :class:`Interface`: the observations, and a PettingZoo
env's spaces and dicts per agent), and raises a ``ValueError`` that says how much, and
which parameters drive the largest part, instead of a ``MemoryError`` (or the machine
swapping) half-way through.  ``benchmarks/memory.py`` holds the sum to the peak memory
of real runs.

The limit is the machine's physical memory, or ``FLOCKENV_MAX_MEMORY`` (GiB) when set.
"""

from __future__ import annotations

import os
from typing import NamedTuple

import numpy as np

__all__ = ["Interface", "parts", "needed_bytes", "limit_bytes", "check"]

GIB = 1024 ** 3
#: the environment variable that sets the limit, in GiB
LIMIT_VAR = "FLOCKENV_MAX_MEMORY"
#: (batch, n_agents) float64 arrays a step builds besides the observations (rewards and
#: their terms, distances, masks, the step's pair results)
STEP_ARRAYS = 32
#: bytes an observation space takes per float (float32 bounds, and a bool each for
#: whether they are finite)
SPACE_BYTES = 10
#: Python objects of a PettingZoo env per agent: its spaces and its entries in a step's
#: dicts (observations, rewards, terminations, truncations, infos with the step metrics),
#: as benchmarks/memory.py measures them
AGENT_OBJECT_BYTES = 4096


class Interface(NamedTuple):
    """What the interface stepping a simulator holds besides it: each step builds a
    (batch, n_agents, ``obs_dim``) float32 observation while the last one is still held;
    with ``per_agent`` (a PettingZoo env) an observation space of ``obs_dim`` floats and
    Python objects per agent too."""

    obs_dim: int
    per_agent: bool = False


def parts(sim, interface: Interface | None = None) -> list:
    """``(bytes, what, drivers)`` of each large allocation of ``sim``, largest first, and of
    the ``interface`` stepping it, if given.

    ``sim`` is a :class:`~flockenv.sim.core.Simulator` whose sizes are set (``B``, ``M``,
    ``D``, ``capacity``, ``ring_slots``, ``merge_spread``, ``due_slots``, ``due_dtype``,
    ``pairwise``, ``late_decisions``)."""
    B, M, D, C, L = sim.B, sim.M, sim.D, sim.capacity, sim.ring_slots
    listed = 0 if sim.pairwise else M
    ring = L * B * (listed * (C + sim.merge_spread + 2) * 4 + M * 2 * D * 8 + 5 * 8)
    radio = "comm_delay, comm_jitter, comm_rate, n_agents, comm_capacity, batch size"
    out = [
        (ring, "broadcasts waiting to arrive", radio),
        (B * M * C * (2 * D + 1) * 8 + B * M * C * 4, "message tables",
         "n_agents, comm_capacity, batch size"),
        (B * sim.due_slots * (M if sim.pairwise else 0) * C * np.dtype(sim.due_dtype).itemsize,
         "per-pair arrivals",
         "comm_delay, comm_jitter, n_agents, batch size"),
        ((sim.late_decisions + 1) * B * M * D * 8, "commands not yet in force",
         "ctrl_latency, n_agents, batch size"),
        (B * M * D * 8 * 16, "positions, velocities, fixes and step buffers",
         "n_agents, batch size"),
    ]
    if interface is not None:
        N, size = sim.N, interface.obs_dim
        out.append((B * N * (2 * size * 4 + STEP_ARRAYS * 8),
                    "observations (the last one and the one being built) and rewards",
                    "n_agents, n_neighbors (by default comm_capacity), batch size"))
        if interface.per_agent:
            out.append((N * (size * SPACE_BYTES + AGENT_OBJECT_BYTES),
                        "observation spaces and step dicts of the agents",
                        "n_agents, n_neighbors (by default comm_capacity)"))
    return sorted(out, reverse=True)


def needed_bytes(sim, interface: Interface | None = None) -> int:
    """The bytes :func:`parts` adds up."""
    return int(sum(p[0] for p in parts(sim, interface)))


def limit_bytes() -> int:
    """``FLOCKENV_MAX_MEMORY`` GiB if set (a positive number), else physical memory."""
    given = os.environ.get(LIMIT_VAR)
    if given:
        try:
            gib = float(given)
        except ValueError:
            gib = -1.0
        if not gib > 0:
            raise ValueError(f"{LIMIT_VAR} must be a positive number of GiB (got {given!r})")
        return int(gib * GIB)
    try:
        return int(os.sysconf("SC_PAGE_SIZE") * os.sysconf("SC_PHYS_PAGES"))
    except (ValueError, OSError, AttributeError):  # not a POSIX system: no check
        return 1 << 62


def check(sim, interface: Interface | None = None) -> None:
    """Raise a ``ValueError`` if ``sim``, stepped by ``interface`` (if given), would need
    more memory than :func:`limit_bytes`."""
    need, limit = needed_bytes(sim, interface), limit_bytes()
    if need <= limit:
        return
    size, what, drivers = parts(sim, interface)[0]
    raise ValueError(
        f"this config needs about {need / GIB:.1f} GiB, more than the {limit / GIB:.1f} GiB "
        f"allowed ({LIMIT_VAR} or the machine's memory); the largest part, "
        f"{size / GIB:.1f} GiB, is the {what}, driven by {drivers}: lower one of these")
