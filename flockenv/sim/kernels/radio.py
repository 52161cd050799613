"""The radio's law, shared by both ways of keeping it (lists and pairs): when a receiver
hears a broadcast, and which decision's merge takes the arrival in.

Receiver i hears sender j if it is within ``range`` when the broadcast is sent and the
packet is not lost (a uniform below ``loss * (d / loss_distance) ** loss_exponent``); the
message arrives at ``fix_time + delay + (2u - 1) jitter``, never before it was sent.
The two uniforms of pair (i, j) are words ``2 (i M + j)`` and ``+ 1`` of the broadcast's
block of the flock's stream, so they do not depend on the order in which pairs are
found.
"""

from __future__ import annotations

import math

import numpy as np

from flockenv.jit import jit
from flockenv.sim.kernels.streams import unit_float, word

__all__ = ["arrival", "out_of_range", "jitter_uniform", "delivery", "pair_word", "block_word",
           "merge_index", "merge_count", "merge_bounds", "n_merges"]


@jit(inline="always")
def block_word(first_word, p):
    """The first of the two words of pair ``p = i M + j`` (receiver i, sender j) in a
    broadcast's block."""
    return first_word + np.uint64(2 * p)


@jit(inline="always")
def pair_word(first_word, i, j, M):
    """The first of the two words of pair (receiver i, sender j) in a broadcast's block."""
    return block_word(first_word, i * M + j)


@jit(inline="always")
def out_of_range(d2, radio, range_margins):
    """Is a receiver at squared distance ``d2`` from the sender out of range?
    ``range_margins``: :func:`~flockenv.sim.kernels.cells.squared_margins` of the range,
    inside which the distance itself is compared."""
    return d2 > range_margins[1] or (d2 > range_margins[0] and math.sqrt(d2) > radio.range)


@jit(inline="always")
def jitter_uniform(stream, w, radio):
    """The uniform of the pair's jitter, from its word ``w + 1`` of stream ``stream``."""
    return unit_float(word(stream, w + np.uint64(1))) if radio.jitter > 0.0 else 0.5


@jit(inline="always")
def delivery(u, t, fix_time, radio):
    """When a broadcast sent at ``t`` carrying a fix of time ``fix_time`` arrives, if it
    is heard, for the jitter uniform ``u``: rising with u (each operation rounds
    monotonically), so ``u = 0`` gives the earliest."""
    return max(fix_time + radio.delay + (2.0 * u - 1.0) * radio.jitter, t)


@jit(inline="always")
def arrival(d2, stream, w, t, fix_time, radio, range_margins):
    """When a receiver at squared distance ``d2`` from the sender hears a broadcast sent at
    ``t`` carrying a fix of time ``fix_time`` (-inf: never, :func:`out_of_range` or lost),
    from the pair's words ``w`` (loss) and ``w + 1`` (jitter: :func:`jitter_uniform`,
    :func:`delivery`) of stream ``stream``."""
    if out_of_range(d2, radio, range_margins):
        return -math.inf
    if radio.loss > 0.0:
        p = radio.loss
        if radio.loss_exponent != 0.0:
            p *= (math.sqrt(d2) / max(radio.loss_distance, 1e-9)) ** radio.loss_exponent
        if unit_float(word(stream, w)) < p:
            return -math.inf
    return delivery(jitter_uniform(stream, w, radio), t, fix_time, radio)


@jit(inline="always")
def merge_index(a, clock):
    """The first decision k whose merge takes in an arrival at ``a``: the first with
    ``a <= k ticks dt + tolerance``, in the float arithmetic of the simulator's clock
    (``tick * dt``)."""
    dt, ticks, tol = clock.dt, clock.ticks, clock.tolerance
    k = max(int(math.ceil((a - tol) / (ticks * dt))), 0)
    while k > 0 and a <= float((k - 1) * ticks) * dt + tol:
        k -= 1
    while a > float(k * ticks) * dt + tol:
        k += 1
    return k


@jit(inline="always")
def merge_count(k0, t, fix_time, clock, radio):
    """How many merges, from decision ``k0``'s on, take in arrivals of a broadcast sent at
    ``t`` carrying fixes of time ``fix_time``."""
    return merge_index(max(fix_time + radio.delay + radio.jitter, t), clock) - k0 + 1


@jit(inline="always")
def merge_bounds(k0, n, clock, bounds):
    """``bounds[g]``: the last arrival time merge ``k0 + g`` takes in (g < n)."""
    for g in range(n):
        bounds[g] = float((k0 + g) * clock.ticks) * clock.dt + clock.tolerance


@jit
def n_merges(delay, jitter, dt, ticks):
    """How many decisions' merges the arrivals of one broadcast can spread over, at most
    (plus slack): the size of the groups lists are sorted into (``RingLists.upto``)."""
    return int(math.ceil((delay + jitter) / (ticks * dt))) + 5
