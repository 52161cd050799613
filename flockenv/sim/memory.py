"""What a simulator will allocate, checked before it allocates it.

The largest arrays of a :class:`~flockenv.sim.core.Simulator` grow with products of
config values (flocks x copters x radio capacity x the broadcasts a delay keeps waiting),
so a valid-looking config can ask for more memory than the machine has.  :func:`check`
adds up what the state and the simulator's own buffers need and raises a ``ValueError``
that says how much, and which parameters drive the largest part, instead of a
``MemoryError`` (or the machine swapping) half-way through.

The limit is the machine's physical memory, or ``FLOCKENV_MAX_MEMORY`` (GiB) when set.
"""

from __future__ import annotations

import os

import numpy as np

__all__ = ["parts", "needed_bytes", "limit_bytes", "check"]

GIB = 1024 ** 3
#: the environment variable that sets the limit, in GiB
LIMIT_VAR = "FLOCKENV_MAX_MEMORY"


def parts(sim) -> list:
    """``(bytes, what, drivers)`` of each large allocation of ``sim``, largest first.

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
    return sorted(out, reverse=True)


def needed_bytes(sim) -> int:
    return int(sum(p[0] for p in parts(sim)))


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


def check(sim) -> None:
    """Raise a ``ValueError`` if ``sim`` would need more memory than :func:`limit_bytes`."""
    need, limit = needed_bytes(sim), limit_bytes()
    if need <= limit:
        return
    size, what, drivers = parts(sim)[0]
    raise ValueError(
        f"this config needs about {need / GIB:.1f} GiB, more than the {limit / GIB:.1f} GiB "
        f"allowed ({LIMIT_VAR} or the machine's memory); the largest part, "
        f"{size / GIB:.1f} GiB, is the {what}, driven by {drivers}: lower one of these")
