"""The radio of large flocks (and of limited tables), kept in lists per broadcast.

Message storage grows with neighbours, not with M squared: a broadcast keeps, per
receiver, the list of senders it heard (at most ``capacity``, the nearest), and each
receiver keeps the latest message of at most ``capacity`` senders (the most recently
heard).  With ``capacity >= M - 1`` this is exactly "every receiver keeps the newest
message of every sender".  Each list is ordered by the merge that will take it in, so a
merge reads each arrival once and no arrival time needs keeping.  Work items
(:mod:`~flockenv.sim.kernels.parts`): ranges of broadcasts (:func:`hear`) or flocks
(:func:`merge`), or the parts of a large flock's receivers (:func:`hear_parts`,
:func:`merge_parts`).
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numba
import numpy as np

from flockenv.jit import jit
from flockenv.sim.kernels.cells import (CELLS, RUNS, Grid, cell_list, cell_runs, no_cells,
                                        squared_distance, squared_margins)
from flockenv.sim.kernels.parts import items, part_rows
from flockenv.sim.kernels.radio import (arrival, merge_bounds, merge_count, merge_index,
                                        n_merges, pair_word)
from flockenv.sim.kernels.records import Clock, Messages, Radio, Ring, RingLists, Sent

__all__ = ["hear", "hear_parts", "merge", "merge_parts"]


@jit
def _order_by(keys, ids, n, by):
    """``by[:n]`` = the indices 0..n-1 in ascending order of ``(keys, ids)`` (``ids``
    distinct); an insertion sort for short lists (no allocation), merge sorts for long ones."""
    if n > 48:
        o = np.argsort(ids[:n])
        by[:n] = o[np.argsort(keys[:n][o], kind="mergesort")]
        return
    for q in range(n):
        e = q
        while e > 0 and (keys[by[e - 1]] > keys[q] or
                         (keys[by[e - 1]] == keys[q] and ids[by[e - 1]] > ids[q])):
            by[e] = by[e - 1]
            e -= 1
        by[e] = q


# -------------------------------------------------------------------------- hear
class _Broadcast(NamedTuple):
    """One broadcast, as its receivers hear it."""

    b: int                    # its flock
    slot: int                 # its ring slot
    t: float                  # sent at
    k0: int                   # the first decision whose merge can take any of it in
    fix_time: float           # of the fixes it carries
    first_word: np.uint64     # of its block of the flock's stream
    stream: np.uint64         # the flock's stream
    x: np.ndarray             # (M, D) true positions at sending
    silent: np.ndarray        # (M,) bool: the flock's copters that neither send nor receive
    outage_until: np.ndarray  # (M,) a sender's radio is out while t < outage_until
    cells: bool               # who hears whom found with the cell list


class _Silence(NamedTuple):
    silent: np.ndarray        # (B, M) bool: copters that neither send nor receive
    outage_until: np.ndarray  # (B, M) a sender's radio is out while t < outage_until


class _HearScratch(NamedTuple):
    ints: np.ndarray    # (slots, 5, width) int64: run bounds, senders heard, order, groups
    floats: np.ndarray  # (slots, 3, width): distances, arrivals, merge bounds
    first: np.ndarray   # (slots,) int64: the first merge with arrivals of a part's receivers
    last: np.ndarray    # (slots,) int64: the last (-1: none)


@jit
def _hear_active(g, sent):
    """Broadcast g (flock g // max_broadcasts) was sent this decision."""
    sent = Sent(*sent)
    max_broadcasts = sent.slot.shape[0]
    return g % max_broadcasts < sent.count[g // max_broadcasts]


@jit
def _able(b, t, silent, outage_until):
    """(M,) bool: the copters of flock ``b`` whose radio sends at time ``t``."""
    M = silent.shape[1]
    able = np.empty(M, np.bool_)
    for j in range(M):
        able[j] = not silent[b, j] and outage_until[b, j] <= t
    return able


@jit
def _hear_setup(g, sent, ring_time, lists, silence, clock, radio, no_grid):
    """Broadcast g, and the cell list of the senders able to send (``no_grid``, empty:
    all pairs)."""
    sent, lists, silence = Sent(*sent), RingLists(*lists), _Silence(*silence)
    clock, radio = Clock(*clock), Radio(*radio)
    silent, outage_until = silence.silent, silence.outage_until
    max_broadcasts, _, M, _ = sent.positions.shape
    b, e = g // max_broadcasts, g % max_broadcasts
    slot, t, x = sent.slot[e, b], sent.time[e, b], sent.positions[e, b]
    cells = M >= radio.grid_from and radio.range < np.inf
    grid = cell_list(x, radio.range / CELLS, _able(b, t, silent, outage_until)) if cells \
        else Grid(*no_grid)
    k0 = merge_index(t, clock)
    lists.k0[slot, b] = k0
    cast = _Broadcast(b=b, slot=slot, t=t, k0=k0, fix_time=ring_time[slot, b],
                      first_word=sent.first_word[e, b], stream=sent.stream[b], x=x,
                      silent=silent[b], outage_until=outage_until[b], cells=cells)
    return cast, grid


@jit(inline="always")
def _hear_rows(cast, grid, i0, i1, part, clock, radio, lists, scratch):
    """Receivers ``i0 .. i1 - 1`` hear the broadcast ``cast``: their lists of senders
    heard, grouped by the merge that takes each in, counted from decision ``cast.k0``.
    Notes in ``scratch`` (at ``part``) the first and last decision whose merge takes
    anything in (last -1: none)."""
    cast, grid, clock, radio = _Broadcast(*cast), Grid(*grid), Clock(*clock), Radio(*radio)
    lists, scratch = RingLists(*lists), _HearScratch(*scratch)
    b, slot, t, k0, x = cast.b, cast.slot, cast.t, cast.k0, cast.x
    silent, outage_until = cast.silent, cast.outage_until
    M, D = x.shape
    capacity, merge_spread = lists.senders.shape[3], lists.upto.shape[3]
    work_i, work_f = scratch.ints[part], scratch.floats[part]
    run_lo, heard, run_hi, by, when = work_i[0], work_i[1], work_i[2], work_i[3], work_i[4]
    dist, arrive, bounds = work_f[0], work_f[1], work_f[2]
    # the merges (at decisions k0, k0 + 1, ...) that will take the arrivals in
    n_bounds = merge_count(k0, t, cast.fix_time, clock, radio)
    if n_bounds + 2 > min(len(bounds), merge_spread):  # (never: n_merges leaves room)
        raise ValueError("hear: scratch too small for the arrival spread")
    merge_bounds(k0, n_bounds, clock, bounds)
    range_margins = squared_margins(radio.range)
    first, last = 1 << 62, -1
    for i in range(i0, i1):
        n = 0
        if silent[i]:
            n_runs = 0
        elif cast.cells:
            n_runs = cell_runs(i, grid, run_lo, run_hi)
        else:
            run_lo[0], run_hi[0], n_runs = 0, M, 1
        for r in range(n_runs):
            for e in range(run_lo[r], run_hi[r]):
                if cast.cells:
                    j = grid.order[e]
                    if j == i or not grid.able[e]:
                        continue
                    d2 = 0.0
                    for k in range(D):
                        diff = grid.pos[e, k] - x[i, k]
                        d2 += diff * diff
                else:
                    j = e
                    if j == i or silent[j] or outage_until[j] > t:
                        continue
                    d2 = squared_distance(x, i, j)
                a = arrival(d2, cast.stream, pair_word(cast.first_word, i, j, M), t, cast.fix_time,
                            radio, range_margins)
                if a == -math.inf:
                    continue
                heard[n] = j
                dist[n] = d2
                arrive[n] = a
                n += 1
        if n > capacity:  # the nearest `capacity` (equally near: the lower sender)
            _order_by(dist, heard, n, by)
            near = by[:capacity].copy()
            heard[:capacity], arrive[:capacity] = heard[near], arrive[near]
            n = capacity
        # in the order of the merges that will take them in (group g: merge k0 + g)
        lo, hi = n_bounds, 0
        for e in range(n):
            g = 0
            for f in range(n_bounds):  # (no branches: arrivals come in random order)
                g += arrive[e] > bounds[f]
            when[e] = g
            lo, hi = min(lo, g), max(hi, g)
        for g in range(min(lo, merge_spread)):  # upto: how much merge k0 + g has taken in, all told
            lists.upto[slot, b, i, g] = 0
        q = 0
        for g in range(lo, hi + 1):  # a stable sweep a group, again with no branches
            for e in range(n):
                by[q] = heard[e]
                q += when[e] == g
            lists.upto[slot, b, i, g] = q
        for g in range(max(hi + 1, lo), merge_spread):
            lists.upto[slot, b, i, g] = n
        for q in range(n):
            lists.senders[slot, b, i, q] = by[q]
        lists.count[slot, b, i] = n
        lists.done[slot, b, i] = 0
        if n:
            first, last = min(first, k0 + lo), max(last, k0 + hi)
    scratch.first[part], scratch.last[part] = first, last


@jit
def _hear_finish(cast, parts, n, lists, scratch):
    """The first and last merge with anything of broadcast ``cast`` to take in, over the
    ``n`` parts from ``parts`` on."""
    lists, scratch = RingLists(*lists), _HearScratch(*scratch)
    lists.first[cast.slot, cast.b] = scratch.first[parts:parts + n].min()
    lists.last[cast.slot, cast.b] = scratch.last[parts:parts + n].max()


@jit
def _spread(clock, radio):
    """:func:`~flockenv.sim.kernels.radio.n_merges` of the radio."""
    clock, radio = Clock(*clock), Radio(*radio)
    return n_merges(radio.delay, radio.jitter, clock.dt, clock.ticks)


@jit
def _hear_broadcasts(g0, g1, sent, ring_time, lists, silence, clock, radio, no_grid):
    """:func:`hear` of broadcasts ``g0 .. g1 - 1``, each whole."""
    sent, lists, silence = Sent(*sent), RingLists(*lists), _Silence(*silence)
    clock, radio = Clock(*clock), Radio(*radio)
    width = max(sent.positions.shape[2], _spread(clock, radio), RUNS)
    scratch = _HearScratch(ints=np.empty((1, 5, width), np.int64), floats=np.empty((1, 3, width)),
                           first=np.empty(1, np.int64), last=np.empty(1, np.int64))
    for g in range(g0, g1):
        if _hear_active(g, sent):
            cast, grid = _hear_setup(g, sent, ring_time, lists, silence, clock, radio, no_grid)
            _hear_rows(cast, grid, 0, cast.x.shape[0], 0, clock, radio, lists, scratch)
            _hear_finish(cast, 0, 1, lists, scratch)


@jit
def _hear_part(cast, grid, part, split, clock, radio, lists, scratch):
    """:func:`hear` of part ``part`` of broadcast ``cast``'s receivers."""
    i0, i1 = part_rows(part, split, _Broadcast(*cast).x.shape[0])
    _hear_rows(cast, grid, i0, i1, part, clock, radio, lists, scratch)


def hear(sent, ring_time, lists, silent, outage_until, clock, radio):
    """Who heard each broadcast noted in ``sent``, and when, into ``lists``.

    Receiver i hears sender j (i != j) as :mod:`~flockenv.sim.kernels.radio` has it, if
    neither is ``silent`` (B, M) and the sender's radio is not in an outage
    (``outage_until`` > t); the pair's uniforms come from the flock's stream.
    Of more than ``capacity`` senders heard, the receiver keeps the nearest.  Each
    receiver's list is ordered by the merge that will take it in
    (:func:`~flockenv.sim.kernels.radio.merge_index`): ``lists.upto[slot, b, i, g]``
    entries by the merge of decision ``lists.k0 + g``; ``lists.first`` and
    ``lists.last`` are the first and last merge with anything to take in (-1: none).
    ``ring_time`` is ``Ring.time``, the time of the fixes each broadcast carries.  The
    broadcasts run across cores, each whole (:func:`hear_parts`: large flocks in parts).
    """
    max_broadcasts, B, _, D = Sent(*sent).positions.shape
    silence = _Silence(silent=silent, outage_until=outage_until)
    no_grid = no_cells(D)[:]
    n_broadcasts = max_broadcasts * B
    n_items = items(n_broadcasts)
    for item in numba.prange(n_items):
        g0, g1 = part_rows(item, n_items, n_broadcasts)
        _hear_broadcasts(g0, g1, sent, ring_time, lists, silence, clock, radio, no_grid)


def hear_parts(sent, ring_time, lists, silent, outage_until, clock, radio, split):
    """:func:`hear` of broadcasts one at a time, each broadcast's receivers shared out in
    ``split`` parts across cores."""
    max_broadcasts, B, M, D = Sent(*sent).positions.shape
    silence = _Silence(silent=silent, outage_until=outage_until)
    no_grid = no_cells(D)[:]
    width = max(M, _spread(clock, radio), RUNS)
    scratch = _HearScratch(ints=np.empty((split, 5, width), np.int64),
                           floats=np.empty((split, 3, width)),
                           first=np.empty(split, np.int64), last=np.empty(split, np.int64))
    for one in range(max_broadcasts * B):
        if _hear_active(one, sent):
            cast, grid = _hear_setup(one, sent, ring_time, lists, silence, clock, radio, no_grid)
            heard, cells = cast[:], grid[:]
            for part in numba.prange(split):
                _hear_part(heard, cells, part, split, clock, radio, lists, scratch)
            _hear_finish(cast, 0, split, lists, scratch)


# ------------------------------------------------------------------------- merge
class _MergeWork(NamedTuple):
    flocks: np.ndarray  # the flocks merged
    tick: np.ndarray    # (B,) their clocks
    due: np.ndarray     # (flocks, ring_slots) int64: the broadcasts with arrivals due
    n_due: np.ndarray   # (flocks,) int64: how many
    at: np.ndarray      # (parts, M) int64, merge_parts' scratch: sender -> table entry


@jit
def _due(flocks, tick, lists, clock):
    """Per flock of ``flocks``: the broadcasts with arrivals due at its decision, and how many."""
    lists, clock = RingLists(*lists), Clock(*clock)
    ring_slots = lists.senders.shape[0]
    n_flocks = len(flocks)
    due, n_due = np.empty((n_flocks, ring_slots), np.int64), np.zeros(n_flocks, np.int64)
    for q in range(n_flocks):
        b = flocks[q]
        for s in range(ring_slots):
            if lists.last[s, b] >= 0 and lists.first[s, b] <= tick[b] // clock.ticks:
                due[q, n_due[q]] = s
                n_due[q] += 1
    return due, n_due


@jit(inline="always")
def _merge_rows(b, i0, i1, k_now, due, n_due, at, lists, ring, messages):
    """Receivers ``i0 .. i1 - 1`` of flock ``b`` take in what the broadcasts ``due[:n_due]``
    bring by decision ``k_now``; ``at`` (M,) is scratch, all -1 (and left so)."""
    lists, ring, messages = RingLists(*lists), Ring(*ring), Messages(*messages)
    msg_from, msg_time = messages.senders, messages.time
    msg_pos, msg_vel = messages.pos, messages.vel
    capacity = msg_from.shape[2]
    D = ring.pos.shape[3]
    merge_spread = lists.upto.shape[3]
    for i in range(i0, i1):
        count = messages.count[b, i]
        mapped = False
        for d in range(n_due):
            s = due[d]
            e_s = lists.done[s, b, i]
            n_s = lists.upto[s, b, i, min(k_now - lists.k0[s, b], merge_spread - 1)]
            if e_s >= n_s:
                continue
            if not mapped:
                for e in range(count):
                    at[msg_from[b, i, e]] = e
                mapped = True
            fix_time, src = ring.time[s, b], ring.src[s, b]
            while e_s < n_s:
                j = lists.senders[s, b, i, e_s]
                e_s += 1
                e = at[j]
                if e < 0:
                    if count < capacity:
                        e = count
                        count += 1
                    else:  # full: the oldest message goes
                        e = 0
                        for f in range(1, capacity):
                            if msg_time[b, i, f] < msg_time[b, i, e] or (
                                    msg_time[b, i, f] == msg_time[b, i, e]
                                    and msg_from[b, i, f] < msg_from[b, i, e]):
                                e = f
                        if fix_time < msg_time[b, i, e] or (fix_time == msg_time[b, i, e]
                                                            and j < msg_from[b, i, e]):
                            continue  # ... which is the one just heard
                        at[msg_from[b, i, e]] = -1
                    at[j] = e
                    msg_from[b, i, e] = j
                    msg_time[b, i, e] = -np.inf
                if fix_time > msg_time[b, i, e]:
                    msg_time[b, i, e] = fix_time
                    for k in range(D):
                        msg_pos[b, i, e, k] = ring.pos[src, b, j, k]
                        msg_vel[b, i, e, k] = ring.vel[src, b, j, k]
            lists.done[s, b, i] = e_s
        messages.count[b, i] = count
        if mapped:
            for e in range(count):
                at[msg_from[b, i, e]] = -1


@jit
def _merge_flocks(q0, q1, lists, ring, messages, clock, work):
    """:func:`merge` of flocks ``work.flocks[q0:q1]``, each whole."""
    lists, clock, work = RingLists(*lists), Clock(*clock), _MergeWork(*work)
    M = lists.senders.shape[2]
    at = np.full(M, -1, np.int64)  # sender -> its entry in the table at hand (-1: none)
    for q in range(q0, q1):
        if work.n_due[q]:
            b = work.flocks[q]
            _merge_rows(b, 0, M, work.tick[b] // clock.ticks, work.due[q], work.n_due[q], at,
                        lists, ring, messages)


@jit
def _merge_part(q, part, i0, i1, lists, ring, messages, clock, work):
    """:func:`merge` of receivers ``i0 .. i1 - 1`` of flock ``work.flocks[q]``, part
    ``part`` of it."""
    clock, work = Clock(*clock), _MergeWork(*work)
    b = work.flocks[q]
    _merge_rows(b, i0, i1, work.tick[b] // clock.ticks, work.due[q], work.n_due[q],
                work.at[part], lists, ring, messages)


def merge(flocks, tick, lists, ring, messages, clock):
    """Each receiver of the ``flocks`` keeps, per sender, the newest fix arrived by the
    decision ``tick[b] // clock.ticks`` (of at most ``capacity`` senders: the most
    recently heard), in its table of ``messages``.

    Each broadcast's lists are grouped by the merge that takes them in (:func:`hear`)
    and ``lists.done`` counts what of each is merged, so every arrival is read once.
    Only broadcasts with arrivals due are looked at (``lists.first`` <= k); after their
    last merge ``lists.last`` becomes -1 and the broadcast is done.  A table holds its
    senders in no particular order (what reads it orders by itself); a new sender is
    appended, and a full table forgets its oldest message (equally old: the lower
    sender's), or the new one if that is older still.  The flocks run across cores, each
    whole (:func:`merge_parts`: large flocks in parts).
    """
    n_flocks = len(flocks)
    due, n_due = _due(flocks, tick, lists, clock)
    work = _MergeWork(flocks=flocks, tick=tick, due=due, n_due=n_due,
                      at=np.zeros((0, 0), np.int64))
    n_items = items(n_flocks)
    for item in numba.prange(n_items):
        q0, q1 = part_rows(item, n_items, n_flocks)
        _merge_flocks(q0, q1, lists, ring, messages, clock, work)
    _done(flocks, tick, lists, clock)


def merge_parts(flocks, tick, lists, ring, messages, clock, split):
    """:func:`merge` of flocks one at a time, each flock's receivers shared out in
    ``split`` parts across cores."""
    n_flocks, M = len(flocks), RingLists(*lists).senders.shape[2]
    due, n_due = _due(flocks, tick, lists, clock)
    # per part: sender -> its entry in the table at hand (-1: none)
    work = _MergeWork(flocks=flocks, tick=tick, due=due, n_due=n_due,
                      at=np.full((split, M), -1, np.int64))
    for one in range(n_flocks):
        if n_due[one]:
            for part in numba.prange(split):
                i0, i1 = part_rows(part, split, M)
                _merge_part(one, part, i0, i1, lists, ring, messages, clock, work)
    _done(flocks, tick, lists, clock)


@jit
def _done(flocks, tick, lists, clock):
    """Broadcasts whose last merge this was are done."""
    lists, clock = RingLists(*lists), Clock(*clock)
    for q in range(len(flocks)):
        b = flocks[q]
        for s in range(lists.last.shape[0]):
            if lists.last[s, b] <= tick[b] // clock.ticks:
                lists.last[s, b] = -1
