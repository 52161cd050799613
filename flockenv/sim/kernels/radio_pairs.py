"""The radio of small flocks, kept per receiver-sender pair.

When every receiver keeps every sender (``comm_capacity >= M - 1``) and the flock has at
most :data:`PAIRS_MAX` copters, each pair notes, for each merge to come, the newest
broadcast due: the same messages as the lists of :mod:`~flockenv.sim.kernels.radio_lists`
(the tests hold both ways to the same messages), with no lists to sort.  A decision's
radio is one pass per flock, hearing and merging (:func:`listen_pairs`): at these flock
sizes the cost of a call into compiled code is a good part of a step's.  With a lossless
radio (nearly always) a broadcast is heard in two loops: the merge of every pair, in range
or not, in one flat loop with no branch that the compiler vectorizes (:func:`_pair_merges`),
then the pairs that heard it noted; a lossy one, pair by pair.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numba
import numpy as np

from flockenv.jit import jit
from flockenv.sim.kernels.cells import GRID_MIN, squared_distance, squared_margins
from flockenv.sim.kernels.parts import flock_items, part_rows
from flockenv.sim.kernels.radio import (arrival, block_word, delivery, jitter_uniform, merge_bounds,
                                        merge_count, merge_index, out_of_range, pair_word)
from flockenv.sim.kernels.records import Clock, Messages, Radio, Ring, Sent

__all__ = ["PAIRS_MAX", "listen_pairs"]

#: Largest flock whose radio is kept per pair (:func:`listen_pairs`), when no table is
#: limited (``comm_capacity >= M - 1``); larger flocks keep lists.
PAIRS_MAX = GRID_MIN - 1


class _Silence(NamedTuple):
    silent: np.ndarray        # (B, M) bool: copters that neither send nor receive
    outage_until: np.ndarray  # (B, M) a sender's radio is out while t < outage_until


@jit(inline="always")
def _four_bounds(k0, n, clock, bounds):
    """:func:`merge_bounds` of merges ``k0 .. k0 + n - 1``, padded to four past the last
    (+inf), so that an arrival is compared with four scalars; returns them."""
    merge_bounds(k0, n, clock, bounds)
    for f in range(n, 4):
        bounds[f] = math.inf
    return bounds[0], bounds[1], bounds[2], bounds[3]


@jit(inline="always")
def _pair_merges(x, stream, first_word, t, fix_time, k0, four, radio, range_margins, scratch):
    """``merges[i M + j]``: the merge that takes in what receiver i hears of sender j's
    broadcast (positions ``x``, sent at ``t`` with fixes of time ``fix_time``), -1 if it is
    out of range, for every pair, the receiver itself and silent copters too, with a
    lossless radio whose arrivals can go to at most four merges, ``k0`` and on (``four``,
    their bounds, the rest +inf: the arrival is compared with each).  First the squared
    distances into ``d2``, then one flat loop with no branch that the compiler takes four
    pairs at a time: the words of pair p are 2p and 2p + 1 of the block, whether or not it is
    heard.  ``scratch``: ``(bounds, d2, merges)``, the last two of M * M."""
    _, d2, merges = scratch
    M = x.shape[0]
    b0, b1, b2, b3 = four
    for i in range(M):
        for j in range(M):
            d2[i * M + j] = squared_distance(x, i, j)
    for p in range(M * M):
        a = delivery(jitter_uniform(stream, block_word(first_word, p), radio), t, fix_time, radio)
        k = k0 + (a > b0) + (a > b1) + (a > b2) + (a > b3)
        merges[p] = -1 if out_of_range(d2[p], radio, range_margins) else k


@jit(inline="always")
def _hear_flock(b, sent, ring_time, due, silence, clock, radio, scratch):
    """Who heard flock ``b``'s broadcasts of the decision, in the order sent, noted per
    pair and merge in ``due`` (``scratch``: the merges' bounds, and :func:`_pair_merges`'s
    distances and merges)."""
    bounds, merges = scratch[0], scratch[2]
    silent, outage_until = silence.silent, silence.outage_until
    M = sent.positions.shape[2]
    mask = due.shape[1] - 1  # due_slots - 1 (a power of 2)
    stream = sent.stream[b]
    range_margins = squared_margins(radio.range)
    for e in range(sent.count[b]):
        slot, t, first_word = sent.slot[e, b], sent.time[e, b], sent.first_word[e, b]
        x = sent.positions[e, b]
        fix_time = ring_time[slot, b]
        k0 = merge_index(t, clock)
        n_bounds = merge_count(k0, t, fix_time, clock, radio)
        if n_bounds > mask + 1:  # (never: the simulator sizes the table for the arrival spread)
            raise ValueError("listen_pairs: pair_due too small for the arrival spread")
        # the merges an arrival can go to: from the earliest's (jitter uniform 0) to the latest's
        k_lo = merge_index(delivery(0.0, t, fix_time, radio), clock)
        n_window = k0 + n_bounds - k_lo
        if radio.loss == 0.0 and n_window <= 4:  # (nearly always) every pair's merge at once
            four = _four_bounds(k_lo, n_window, clock, bounds)
            _pair_merges(x, stream, first_word, t, fix_time, k_lo, four, radio, range_margins,
                         scratch)
            for i in range(M):
                if silent[b, i]:
                    continue
                for c in range(M - 1):  # the other senders, as the columns of the table
                    j = c + (c >= i)
                    k = merges[i * M + j]
                    if k < 0 or silent[b, j] or outage_until[b, j] > t:
                        continue
                    due[b, k & mask, i, c] = slot  # no older than what it replaces
            continue
        # a lossy radio, or arrivals spread over more merges: pair by pair, a fifth merge and
        # more in a loop
        b0, b1, b2, b3 = _four_bounds(k0, n_bounds, clock, bounds)
        for i in range(M):
            if silent[b, i]:
                continue
            for c in range(M - 1):  # the other senders, as the columns of the table
                j = c + (c >= i)
                if silent[b, j] or outage_until[b, j] > t:
                    continue
                a = arrival(squared_distance(x, i, j), stream, pair_word(first_word, i, j, M), t,
                            fix_time, radio, range_margins)
                if a == -math.inf:
                    continue
                # the merge that takes it in (no branches)
                k = k0 + (a > b0) + (a > b1) + (a > b2) + (a > b3)
                for f in range(4, n_bounds):
                    k += a > bounds[f]
                due[b, k & mask, i, c] = slot  # no older than what it replaces


@jit(inline="always")
def _merge_flock(b, tick, ring, messages, due, clock):
    """Each receiver of flock ``b`` takes in what its merge of this decision has due."""
    _, due_slots, M, capacity = due.shape
    ring_pos, ring_vel, ring_time, ring_src = ring.pos, ring.vel, ring.time, ring.src
    msg_pos, msg_vel, msg_time = messages.pos, messages.vel, messages.time
    D = ring_pos.shape[3]
    g = (tick[b] // clock.ticks) & (due_slots - 1)
    for i in range(M):
        for c in range(capacity):
            s = due[b, g, i, c]
            if s < 0:
                continue
            due[b, g, i, c] = -1
            fix_time = ring_time[s, b]
            if fix_time > msg_time[b, i, c]:
                j, src = c + (c >= i), ring_src[s, b]
                msg_time[b, i, c] = fix_time
                for k in range(D):
                    msg_pos[b, i, c, k] = ring_pos[src, b, j, k]
                    msg_vel[b, i, c, k] = ring_vel[src, b, j, k]


class _Merging(NamedTuple):
    flocks: np.ndarray  # the flocks that listen
    tick: np.ndarray    # (B,) the flocks' clocks
    due: np.ndarray     # (B, due_slots, M, capacity) signed ints: what each pair's merges have due


@jit
def _listen(q0, q1, sent, ring, messages, merging, silence, clock, radio):
    """:func:`listen_pairs` of flocks ``merging.flocks[q0:q1]``."""
    sent, ring, messages = Sent(*sent), Ring(*ring), Messages(*messages)
    merging = _Merging(*merging)
    silence, clock, radio = _Silence(*silence), Clock(*clock), Radio(*radio)
    M = sent.positions.shape[2]
    scratch = (np.empty(max(merging.due.shape[1], 4)), np.empty(M * M), np.empty(M * M, np.int64))
    for q in range(q0, q1):
        b = merging.flocks[q]
        _hear_flock(b, sent, ring.time, merging.due, silence, clock, radio, scratch)
        _merge_flock(b, merging.tick, ring, messages, merging.due, clock)


def listen_pairs(flocks, tick, sent, ring, messages, due, silent, outage_until, clock, radio):
    """The radio of a decision, for flocks kept per pair: each of the ``flocks`` hears its
    broadcasts noted in ``sent`` (the others must have sent none), then merges.

    Who hears what, and when, is decided as :func:`~flockenv.sim.kernels.hear` decides it
    (from the same words of stream), but each receiver-sender pair notes only, for each
    merge to come, the newest broadcast that merge takes in:
    ``due[b, k % due_slots, i, c]``, its ring slot (-1: none) for the merge of decision k.
    Column ``c`` of receiver i is sender ``c + (c >= i)``.  Broadcasts are heard in the
    order sent, so a later one replaces what an earlier one left for the same merge.
    ``due_slots`` (a power of 2) exceeds the merges an arrival can wait for.  Copters
    ``silent`` (B, M) neither send nor receive; a sender in an outage (``outage_until`` >
    t) does not send.  Then at decision k = ``tick[b] // clock.ticks`` each pair takes
    into ``messages`` the broadcast ``due[b, k % due_slots, i, c]`` if its fix is newer
    than the one held, and clears the entry: merges run at every decision, so each entry
    is read once.
    """
    merging = _Merging(flocks=flocks, tick=tick, due=due)
    silence = _Silence(silent=silent, outage_until=outage_until)
    n_flocks = len(flocks)
    n_items = flock_items(n_flocks, silent.shape[1])
    for item in numba.prange(n_items):
        q0, q1 = part_rows(item, n_items, n_flocks)
        _listen(q0, q1, sent, ring, messages, merging, silence, clock, radio)
