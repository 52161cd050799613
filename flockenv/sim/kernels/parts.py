"""Sharing a flock's rows (its copters) out among cores.

A loop that runs in parts has one shape (see :mod:`~flockenv.sim.kernels.dispatch` for
why it is written out in each such loop rather than once): with ``split`` 1 the groups
(flocks, or the broadcasts of flocks) run across cores, each whole; with ``split`` > 1
(large flocks) they run one at a time, each group's per-group work done once and its
rows shared out in ``split`` parts across cores, part ``p`` taking rows
:func:`part_rows`.

Inside a loop across cores (a ``numba.prange`` body) numba reads only arrays, scalars
and tuples of them, and a namedtuple only where it was built by its class in the same
function or came in as an argument: a record made by another function crosses into
such a body as its plain tuple (``record[:]``) and is named again on the other side.
"""

from __future__ import annotations

from flockenv.jit import jit

__all__ = ["part_rows"]


@jit(inline="always")
def part_rows(part, split, n):
    """Rows ``i0 .. i1 - 1`` of ``n``: part ``part`` of ``split``."""
    return part * n // split, (part + 1) * n // split
