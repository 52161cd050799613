"""Work items: how a loop across cores shares out a batch's flocks, or a flock's rows.

A loop over flocks (or broadcasts) runs :func:`items` work items of consecutive flocks,
item ``c`` taking :func:`part_rows` ``(c, n_items, n)``: one call of the loop's per-range
function an item, not a call a flock (at ten copters a flock, a call with a loop's
records costs a tenth of the flock's work).  A loop that shares a large flock's copters
out (``split`` > 1) runs one flock at a time, its rows in ``split`` parts, part ``p``
taking :func:`part_rows` ``(p, split, M)``.  Neither changes a result: flocks, and a
flock's parts, are independent, and the parts' sums are taken in part order.

Inside a loop across cores (a ``numba.prange`` body) a record is only passed on to
the function of the item, never read: numba's parfor lowering loses writes made
through a namedtuple's arrays in such a body (numba issues 5872, 7135 and 10338), and
reads only arrays, scalars and one level of tuples of them.
"""

from __future__ import annotations

from flockenv.jit import jit

__all__ = ["ITEMS", "ITEM_COPTERS", "items", "flock_items", "part_rows"]

#: Work items a loop shares a batch's flocks out in, at most (more than cores, for balance).
ITEMS = 64
#: Copters an item takes at least: a call with a loop's records costs about what a
#: flock of ten copters' work does, so small flocks go several to a call.
ITEM_COPTERS = 80


@jit(inline="always")
def items(n):
    """Work items for ``n`` flocks (or broadcasts, or a flock's parts)."""
    return min(n, ITEMS)


@jit(inline="always")
def flock_items(n, m):
    """Work items for ``n`` flocks of ``m`` copters, each whole: at least
    :data:`ITEM_COPTERS` copters an item (one flock when flocks are large), at most
    :data:`ITEMS` items."""
    return max(min(n * m // ITEM_COPTERS, n, ITEMS), 1)


@jit(inline="always")
def part_rows(part, split, n):
    """Rows ``i0 .. i1 - 1`` of ``n``: part ``part`` of ``split``."""
    return part * n // split, (part + 1) * n // split
