"""Compiled inner loops of the simulator (numba, cached on disk after the first run).

:func:`substeps` flies every flock through one decision interval: the velocity
controller at every physics step, the GPS fixes and, at the radio's ticks, the
broadcasts (:func:`send` for a reset's first one); :func:`hear` works out who heard
each; :func:`merge` moves arrived broadcasts into each receiver's message table;
:func:`pair_pass` does everything pairwise; :func:`neighbor_slots` fills the
observations.  The arithmetic is the model of :mod:`flockenv.sim.core`, written out
per copter.  Random numbers come from each flock's own counter-based stream.

Message storage grows with neighbours, not with N squared: a broadcast keeps, per
receiver, the list of senders it heard (at most ``C``, the nearest), and each receiver
keeps the latest message of at most ``C`` senders (the most recently heard).  With
``C >= M - 1`` (flocks up to ``comm_capacity + 1``) this is exactly "every receiver
keeps the newest message of every sender", and flocks of up to :data:`PAIRS_MAX`
copters keep it per receiver-sender pair instead (:func:`hear_pairs`,
:func:`merge_pairs`): per pair and merge to come, the newest broadcast due, with no
lists to sort (the tests hold both ways to the same messages).  Neighbour searches use
a cell list from ``grid_from`` copters on (:data:`GRID_MIN` in the simulator) and all
pairs below; both find the same pairs.  The loops run across cores for large batches,
flock by flock, and for large flocks in parts of their copters (:func:`for_batch`).
"""

from __future__ import annotations

import math

import numba
import numpy as np

from flockenv.jit import across_cores, jit

__all__ = ["draw", "substeps", "send", "hear", "merge", "pair_pass", "neighbor_slots",
           "leader_messages", "clip_norm", "within_unit", "for_batch", "GRID_MIN", "SPLIT_MIN",
           "hear_pairs", "merge_pairs", "PAIRS_MAX", "across_cores"]

#: Flock size from which neighbour searches use a cell list (a grid of cubes).
GRID_MIN = 128
#: Largest flock whose radio is kept per pair (:func:`hear_pairs`), when no table is
#: limited (``comm_capacity >= M - 1``); larger flocks keep lists (:func:`hear`).
PAIRS_MAX = GRID_MIN - 1
#: Cubes of the cell list are 1 / CELLS of the search radius, so a search covers
#: (2 CELLS + 1) ** D cubes: less ground than 3 ** D cubes of the whole radius.
CELLS = 2
RUNS = (2 * CELLS + 1) ** 2  # runs of memory a search reads, at most (D <= 3)


_GOLDEN = np.uint64(0x9E3779B97F4A7C15)
_MIX1 = np.uint64(0xBF58476D1CE4E5B9)
_MIX2 = np.uint64(0x94D049BB133111EB)


@jit(inline="always")
def _word(key, n):
    """The n-th 64-bit word of stream ``key``: SplitMix64 (Steele, Lea and Flood 2014),
    a counter-based generator, so any word of a flock's stream is a pure function of
    (key, n) and flocks are independent of the batch they run in."""
    z = key + (n + np.uint64(1)) * _GOLDEN
    z = (z ^ (z >> np.uint64(30))) * _MIX1
    z = (z ^ (z >> np.uint64(27))) * _MIX2
    return z ^ (z >> np.uint64(31))


@jit(inline="always")
def _unit_float(w):
    """A word as a double in [0, 1)."""
    return (w >> np.uint64(11)) * (1.0 / 9007199254740992.0)


def _ziggurat_tables():
    """The 256-layer ziggurat of the standard normal (Marsaglia and Tsang 2000), for
    52-bit integer draws: acceptance bounds ``ki``, widths ``wi`` and heights ``fi``."""
    dn = tn = 3.6541528853610088
    vn = 4.92867323399e-3
    m = 2.0 ** 52
    ki, wi, fi = np.zeros(256, np.uint64), np.zeros(256), np.zeros(256)
    q = vn / math.exp(-0.5 * dn * dn)
    ki[0], ki[1] = np.uint64((dn / q) * m), 0
    wi[0], wi[255] = q / m, dn / m
    fi[0], fi[255] = 1.0, math.exp(-0.5 * dn * dn)
    for i in range(254, 0, -1):
        dn = math.sqrt(-2.0 * math.log(vn / dn + math.exp(-0.5 * dn * dn)))
        ki[i + 1] = np.uint64((dn / tn) * m)
        tn = dn
        fi[i] = math.exp(-0.5 * dn * dn)
        wi[i] = dn / m
    return ki, wi, fi


_ZIG_R = 3.6541528853610088
_ZIG_KI, _ZIG_WI, _ZIG_FI = _ziggurat_tables()


@jit(inline="always")
def _rectangle(w):
    """Word ``w`` as a ziggurat draw: (layer, value, negative, inside the layer's rectangle)."""
    idx = int(w & np.uint64(0xFF))
    w >>= np.uint64(8)
    negative = (w & np.uint64(1)) != np.uint64(0)
    rabs = (w >> np.uint64(1)) & np.uint64(0x000FFFFFFFFFFFFF)
    x = rabs * _ZIG_WI[idx]
    return idx, -x if negative else x, negative, rabs < _ZIG_KI[idx]


@jit
def _normal_rest(key, c, idx, x, negative):
    """The rare part of :func:`_normal`, kept out of line: the draw (layer ``idx``, value
    ``x``) fell outside its rectangle; finish it in the wedge or the tail, or draw again."""
    fi = _ZIG_FI
    while True:
        if idx == 0:  # the tail beyond R
            while True:
                xx = -math.log1p(-_unit_float(_word(key, c))) / _ZIG_R
                yy = -math.log1p(-_unit_float(_word(key, c + np.uint64(1))))
                c += np.uint64(2)
                if yy + yy > xx * xx:
                    return (-(_ZIG_R + xx) if negative else _ZIG_R + xx), c
        u = _unit_float(_word(key, c))
        c += np.uint64(1)
        if (fi[idx - 1] - fi[idx]) * u + fi[idx] < math.exp(-0.5 * x * x):
            return x, c
        idx, x, negative, inside = _rectangle(_word(key, c))
        c += np.uint64(1)
        if inside:
            return x, c


@jit(inline="always")
def _normal(key, c):
    """A standard normal from words ``c, c + 1, ...`` of stream ``key``: (value, next c).
    One word 99 % of the time (the ziggurat's rectangles), a few more in the wedges and
    the tail."""
    idx, x, negative, inside = _rectangle(_word(key, c))
    if inside:
        return x, c + np.uint64(1)
    return _normal_rest(key, c + np.uint64(1), idx, x, negative)


def draw(key, counter, normal, uniform):
    """Fill flock b's rows of ``normal`` (standard normals) and ``uniform`` ([0, 1)) with
    the next words of its stream ``key[b]``, from word ``counter[b]`` on; advance
    ``counter``.  Each flock's numbers depend only on its key and counter."""
    B, n_normal = normal.shape
    n_uniform = uniform.shape[1]
    for b in numba.prange(B):
        k, c = key[b], counter[b]
        for i in range(n_normal):
            normal[b, i], c = _normal(k, c)
        for i in range(n_uniform):
            uniform[b, i] = _unit_float(_word(k, c + np.uint64(i)))
        counter[b] = c + np.uint64(n_uniform)


@jit
def _cell_list(x, cell, able):
    """The points ``x`` (n, D) sorted into a dense grid of cubes of side at least ``cell``
    (never more cubes than about 2 n: a flock spread thin gets larger ones, which only adds
    candidates): each point's cube, the grid's shape, the points in cube order (``order``;
    cube c holds ``order[start[c]:start[c + 1]]``, by index within it) with their positions
    ``xs`` and flags ``able[order]``, so a neighbourhood reads a few runs of memory."""
    n, D = x.shape
    lo = np.empty(D)
    extent = np.zeros(D)
    for k in range(D):
        lo[k] = x[:, k].min() if n else 0.0
        extent[k] = (x[:, k].max() - lo[k]) if n else 0.0
    cell = max(cell, extent.max() * 2.0 ** -20, 1e-300)
    dims = np.empty(D, np.int64)
    while True:
        total = 1
        for k in range(D):
            dims[k] = int(extent[k] / cell) + 1
            total *= dims[k]
        if total <= 2 * n + 16:
            break
        cell *= 1.5
    pcell = np.empty((n, D), np.int64)
    key = np.empty(n, np.int64)
    start = np.zeros(total + 1, np.int64)
    for i in range(n):
        c = 0
        for k in range(D):
            pcell[i, k] = min(int((x[i, k] - lo[k]) / cell), dims[k] - 1)
            c = c * dims[k] + pcell[i, k]
        key[i] = c
        start[c + 1] += 1
    for c in range(total):
        start[c + 1] += start[c]
    fill = start[:-1].copy()
    order = np.empty(n, np.int64)
    xs = np.empty((n, D))
    oks = np.empty(n, np.bool_)
    for i in range(n):
        e = fill[key[i]]
        fill[key[i]] += 1
        order[e] = i
        for k in range(D):
            xs[e, k] = x[i, k]
        oks[e] = able[i]
    return pcell, dims, start, order, xs, oks


@jit
def _no_cells(D):
    return (np.zeros((0, D), np.int64), np.zeros(D, np.int64), np.zeros(1, np.int64),
            np.zeros(0, np.int64), np.zeros((0, D)), np.zeros(0, np.bool_))


@jit(inline="always")
def _cell_runs(i, pcell, dims, start, run_lo, run_hi):
    """The runs of ``order`` (see :func:`_cell_list`) holding the cubes within
    :data:`CELLS` cubes of point i's along every axis (its own included): rows along the
    last axis are contiguous, one run each; returns how many (at most ``RUNS``)."""
    D = dims.shape[0]
    n_runs = 0
    last = D - 1
    w = 2 * CELLS + 1
    a = max(pcell[i, last] - CELLS, 0)
    z = min(pcell[i, last] + CELLS, dims[last] - 1)
    for off in range(w ** last):
        c = 0
        o = off
        inside = True
        for k in range(last):
            ck = pcell[i, k] + o % w - CELLS
            o //= w
            if ck < 0 or ck >= dims[k]:
                inside = False
            c = c * dims[k] + ck
        if inside:
            run_lo[n_runs] = start[c * dims[last] + a]
            run_hi[n_runs] = start[c * dims[last] + z + 1]
            n_runs += 1
    return n_runs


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


@jit(inline="always")
def _merge_index(a, h, n_sub, tol):
    """The first decision k whose merge takes in an arrival at ``a``: the first with
    ``a <= k n_sub h + tol``, in the float arithmetic of the simulator's clock
    (``tick * h``)."""
    k = max(int(math.ceil((a - tol) / (n_sub * h))), 0)
    while k > 0 and a <= float((k - 1) * n_sub) * h + tol:
        k -= 1
    while a > float(k * n_sub) * h + tol:
        k += 1
    return k


@jit
def n_merges(delay, jitter, h, n_sub):
    """How many decisions' merges the arrivals of one broadcast can spread over, at most
    (plus slack): the size of the groups :func:`hear` sorts them into (``ring_upto``)."""
    return int(math.ceil((delay + jitter) / (n_sub * h))) + 5


@jit(inline="always")
def _send(b, t, c, M, pos, fix_pos, fix_vel, fix_time, ring_pos, ring_vel, ring_time, ring_src,
          ring_head, n_sent, sent_x, sent_t, sent_base, sent_slot):
    """Flock ``b`` broadcasts at time ``t``: every copter's latest fix goes into the next
    ring slot, and what :func:`hear` needs is noted (the true positions, the time and the
    first of the ``2 M**2`` words of stream it draws from, starting at ``c``); returns the
    next free word.  A fix broadcast again (no GPS update since) is not copied:
    ``ring_src`` points to the slot that first carried it, so merges read one copy."""
    e = n_sent[b]
    n_sent[b] += 1
    slot = ring_head[b]
    L, D = ring_pos.shape[0], pos.shape[2]
    for m in range(M):
        for k in range(D):
            sent_x[e, b, m, k] = pos[b, m, k]
    last = (slot + L - 1) % L
    if ring_time[last, b] == fix_time[b]:
        ring_src[slot, b] = ring_src[last, b]
    else:
        ring_src[slot, b] = slot
        for m in range(M):
            for k in range(D):
                ring_pos[slot, b, m, k] = fix_pos[b, m, k]
                ring_vel[slot, b, m, k] = fix_vel[b, m, k]
    ring_time[slot, b] = fix_time[b]
    sent_t[e, b], sent_base[e, b], sent_slot[e, b] = t, c, slot
    ring_head[b] = (slot + 1) % ring_pos.shape[0]
    return c + np.uint64(2 * M * M)


@jit
def send(flocks, t, pos, fix_pos, fix_vel, fix_time, counter, ring_pos, ring_vel, ring_time,
         ring_src, ring_head, n_sent, sent_x, sent_t, sent_base, sent_slot):
    """:func:`_send` for each of ``flocks`` (a reset's first broadcast)."""
    M = pos.shape[1]
    for b in flocks:
        counter[b] = _send(b, t, counter[b], M, pos, fix_pos, fix_vel, fix_time, ring_pos,
                           ring_vel, ring_time, ring_src, ring_head, n_sent, sent_x, sent_t,
                           sent_base, sent_slot)


@jit(inline="always")
def _squared_distance(x, i, j):
    """|x[j] - x[i]|**2."""
    d2 = 0.0
    for k in range(x.shape[1]):
        diff = x[j, k] - x[i, k]
        d2 += diff * diff
    return d2


@jit(inline="always")
def _arrival(d2, k_b, w, t, fix_t, comm_range, r2_lo, r2_hi, delay, jitter, packet_loss,
             loss_by_distance, loss_distance, loss_exponent):
    """When a receiver at squared distance ``d2`` from the sender hears a broadcast sent at
    ``t`` carrying a fix of time ``fix_t`` (-inf: never, out of range or lost), from the
    pair's words ``w`` (loss) and ``w + 1`` (jitter) of stream ``k_b``.  ``r2_lo``,
    ``r2_hi``: the squared range with a margin inside which the distance itself is
    compared."""
    if d2 > r2_hi or (d2 > r2_lo and math.sqrt(d2) > comm_range):
        return -math.inf
    if packet_loss > 0.0:
        p = packet_loss
        if loss_by_distance:
            p *= (math.sqrt(d2) / max(loss_distance, 1e-9)) ** loss_exponent
        if _unit_float(_word(k_b, w)) < p:
            return -math.inf
    u = _unit_float(_word(k_b, w + np.uint64(1))) if jitter > 0.0 else 0.5
    return max(fix_t + delay + (2.0 * u - 1.0) * jitter, t)


@jit
def _hear(b, i0, i1, t, k0, x, fix_t, k_b, base, slot, outage_until, silent, comm_range, delay,
          jitter, packet_loss, loss_distance, loss_exponent, h, n_sub, tol, grid_on, grid,
          ring_from, ring_count, ring_done, ring_upto, work_i, work_f):
    """Receivers ``i0 .. i1 - 1`` of flock ``b`` hear the broadcast of ring ``slot`` (sent
    at time ``t`` from true positions ``x``, carrying fixes of time ``fix_t``): their lists
    of senders heard, grouped by the merge that takes each in, counted from decision ``k0``
    (the first whose merge can, :func:`_merge_index` of ``t``).  Returns the first and last
    decision whose merge takes anything in (last -1: none).  See :func:`hear`."""
    M, D = x.shape
    C = ring_from.shape[3]
    pcell, dims, start, order, xs, oks = grid
    run_lo, heard, run_hi, by, when = work_i[0], work_i[1], work_i[2], work_i[3], work_i[4]
    dist, arrive, bounds = work_f[0], work_f[1], work_f[2]
    # the merges (at decisions k0, k0 + 1, ...) that will take the arrivals in
    n_bounds = _merge_index(max(fix_t + delay + jitter, t), h, n_sub, tol) - k0 + 1
    if n_bounds + 2 > min(len(bounds), ring_upto.shape[3]):  # (never: n_merges leaves room)
        raise ValueError("hear: scratch too small for the arrival spread")
    for g in range(n_bounds):
        bounds[g] = float((k0 + g) * n_sub) * h + tol
    # squared range, with a margin inside which the distance itself is compared
    r2 = comm_range * comm_range
    r2_lo, r2_hi = r2 * (1.0 - 1e-12), r2 * (1.0 + 1e-12)
    loss_by_distance = packet_loss > 0.0 and loss_exponent != 0.0
    first, last = 1 << 62, -1
    G = ring_upto.shape[3]
    for i in range(i0, i1):
        n = 0
        if silent[b, i]:
            n_runs = 0
        elif grid_on:
            n_runs = _cell_runs(i, pcell, dims, start, run_lo, run_hi)
        else:
            run_lo[0], run_hi[0], n_runs = 0, M, 1
        for r in range(n_runs):
            for e in range(run_lo[r], run_hi[r]):
                if grid_on:
                    j = order[e]
                    if j == i or not oks[e]:
                        continue
                    d2 = 0.0
                    for k in range(D):
                        diff = xs[e, k] - x[i, k]
                        d2 += diff * diff
                else:
                    j = e
                    if j == i or silent[b, j] or outage_until[b, j] > t:
                        continue
                    d2 = _squared_distance(x, i, j)
                a = _arrival(d2, k_b, base + np.uint64(2 * (i * M + j)), t, fix_t, comm_range,
                             r2_lo, r2_hi, delay, jitter, packet_loss, loss_by_distance,
                             loss_distance, loss_exponent)
                if a == -math.inf:
                    continue
                heard[n] = j
                dist[n] = d2
                arrive[n] = a
                n += 1
        if n > C:  # the nearest C (equally near: the lower sender)
            _order_by(dist, heard, n, by)
            near = by[:C].copy()
            heard[:C], arrive[:C] = heard[near], arrive[near]
            n = C
        # in the order of the merges that will take them in (group g: merge k0 + g)
        lo, hi = n_bounds, 0
        for e in range(n):
            g = 0
            for f in range(n_bounds):  # (no branches: arrivals come in random order)
                g += arrive[e] > bounds[f]
            when[e] = g
            lo, hi = min(lo, g), max(hi, g)
        for g in range(min(lo, G)):  # ring_upto: how much merge k0 + g has taken in, all told
            ring_upto[slot, b, i, g] = 0
        q = 0
        for g in range(lo, hi + 1):  # a stable sweep a group, again with no branches
            for e in range(n):
                by[q] = heard[e]
                q += when[e] == g
            ring_upto[slot, b, i, g] = q
        for g in range(max(hi + 1, lo), G):
            ring_upto[slot, b, i, g] = n
        for q in range(n):
            ring_from[slot, b, i, q] = by[q]
        ring_count[slot, b, i] = n
        ring_done[slot, b, i] = 0
        if n:
            first, last = min(first, k0 + lo), max(last, k0 + hi)
    return first, last


@jit
def _able(b, t, silent, outage_until):
    """(M,) bool: the copters of flock ``b`` whose radio sends at time ``t``."""
    M = silent.shape[1]
    able = np.empty(M, np.bool_)
    for j in range(M):
        able[j] = not silent[b, j] and outage_until[b, j] <= t
    return able


def hear(n_sent, sent_x, sent_t, sent_base, sent_slot, outage_until, silent, key, comm_range,
         delay, jitter, packet_loss, loss_distance, loss_exponent, grid_from, h, n_sub, tol,
         split, ring_from, ring_count, ring_done, ring_upto, ring_time, ring_k0, ring_first,
         ring_last):
    """Who heard each broadcast :func:`_send` noted (``n_sent[b]`` of flock b), and when.

    Receiver i hears sender j (i != j) if they are within ``comm_range``, the sender's
    radio is not in an outage, neither is ``silent``, and the packet is not lost (a
    uniform below ``P(d)`` loses it).  It arrives at ``fix_time + delay + (2u - 1)
    jitter``, never before it was sent.  The two uniforms of pair (i, j) are words
    ``2 (i M + j)`` and ``+ 1`` of the broadcast's block of the flock's stream, so they do
    not depend on the order in which pairs are found.  Of more than ``C`` senders heard,
    the receiver keeps the nearest ``C``.  Each receiver's list is ordered by the merge
    that will take it in (see :func:`_merge_index`): ``ring_upto[slot, b, i, g]`` entries
    by the merge of decision ``ring_k0 + g``, so a merge reads each arrival once, and
    no arrival time needs keeping.  ``ring_first`` and ``ring_last`` are the first and
    last merge with anything to take in (-1: none).  With ``split`` > 1 the receivers of
    each flock are shared out in that many parts.
    """
    E, B, M, D = sent_x.shape
    W = max(M, n_merges(delay, jitter, h, n_sub), RUNS)
    grid_on = M >= grid_from and comm_range < np.inf
    no_grid = _no_cells(D)
    if split == 1:  # a broadcast an item
        works_i, works_f = np.empty((E * B, 5, W), np.int64), np.empty((E * B, 3, W))
        for q in numba.prange(E * B):
            b, e = q // E, q % E
            if e >= n_sent[b]:
                continue
            slot = sent_slot[e, b]
            x = sent_x[e, b]
            grid = _cell_list(x, comm_range / CELLS, _able(b, sent_t[e, b], silent, outage_until)) \
                if grid_on else no_grid
            ring_k0[slot, b] = _merge_index(sent_t[e, b], h, n_sub, tol)
            ring_first[slot, b], ring_last[slot, b] = _hear(
                b, 0, M, sent_t[e, b], ring_k0[slot, b], x, ring_time[slot, b], key[b],
                sent_base[e, b], slot, outage_until, silent, comm_range, delay, jitter,
                packet_loss, loss_distance, loss_exponent, h, n_sub, tol, grid_on, grid,
                ring_from, ring_count, ring_done, ring_upto, works_i[q], works_f[q])
        return
    works_i, works_f = np.empty((split, 5, W), np.int64), np.empty((split, 3, W))
    firsts, lasts = np.empty(split, np.int64), np.empty(split, np.int64)
    for b in range(B):
        for e in range(n_sent[b]):
            slot = sent_slot[e, b]
            x = sent_x[e, b]
            grid = _cell_list(x, comm_range / CELLS, _able(b, sent_t[e, b], silent, outage_until)) \
                if grid_on else no_grid
            ring_k0[slot, b] = _merge_index(sent_t[e, b], h, n_sub, tol)
            for part in numba.prange(split):
                firsts[part], lasts[part] = _hear(
                    b, part * M // split, (part + 1) * M // split, sent_t[e, b], ring_k0[slot, b], x,
                    ring_time[slot, b], key[b], sent_base[e, b], slot, outage_until, silent,
                    comm_range, delay, jitter, packet_loss, loss_distance, loss_exponent, h,
                    n_sub, tol, grid_on, grid, ring_from, ring_count, ring_done, ring_upto,
                    works_i[part], works_f[part])
            ring_first[slot, b], ring_last[slot, b] = firsts.min(), lasts.max()


def substeps(pos, vel, v_cmd, v_prev, switch, gps_err_pos, gps_err_vel, fix_pos, fix_vel, fix_time, tick,
             key, counter, noise_scale, flying, frozen, jump, h, inv_tau, a_max, n_sub,
             gps_ticks, comm_ticks, gps_a, gps_b, gps_va, gps_vb, ring_pos, ring_vel, ring_time,
             ring_src, ring_head, n_sent, sent_x, sent_t, sent_base, sent_slot):
    """One decision (``n_sub`` physics steps) of every flock, in place: the velocity
    controller, the GPS fixes and, at the radio's ticks, the broadcasts (:func:`_send`;
    :func:`hear` works out who heard them).  The diffusion noise (scaled by
    ``noise_scale``) and the GPS error innovations are drawn in order from each flock's
    stream ``key[b]``, from word ``counter[b]`` on, each broadcast taking a block."""
    B, M, D = pos.shape
    accs = np.empty((B, D))
    for b in numba.prange(B):
        acc = accs[b]
        k_b = key[b]
        c = counter[b]
        n_sent[b] = 0
        to_gps, to_comm = gps_ticks - tick[b] % gps_ticks, comm_ticks - tick[b] % comm_ticks
        for s in range(n_sub):
            for m in range(M):
                if not flying[b, m]:  # a lost copter has landed
                    continue
                a2 = 0.0
                for k in range(D):
                    held = v_prev[b, m, k] if s < switch else v_cmd[b, m, k]
                    acc[k] = (held - vel[b, m, k] - gps_err_vel[b, m, k]) * inv_tau
                    a2 += acc[k] * acc[k]
                # (1 exactly below the cap, with no branch: a2 < a_max**2 gives a_max / |a| >= 1)
                scale = min(1.0, a_max / max(math.sqrt(a2), 1e-300))
                for k in range(D):
                    z, c = _normal(k_b, c)
                    vel[b, m, k] += acc[k] * scale * h + noise_scale * z
                    pos[b, m, k] += vel[b, m, k] * h
            tick[b] += 1
            t = tick[b] * h
            to_gps -= 1
            to_comm -= 1
            if to_gps == 0:  # (counted down: no division a physics step)
                to_gps = gps_ticks
                for m in range(M):
                    for k in range(D):
                        z, c = _normal(k_b, c)
                        gps_err_pos[b, m, k] = gps_a * gps_err_pos[b, m, k] + gps_b * z
                        z, c = _normal(k_b, c)
                        gps_err_vel[b, m, k] = gps_va * gps_err_vel[b, m, k] + gps_vb * z
                        if not frozen[b, m]:
                            fix_pos[b, m, k] = pos[b, m, k] + gps_err_pos[b, m, k] + jump[b, m, k]
                            fix_vel[b, m, k] = vel[b, m, k] + gps_err_vel[b, m, k]
                fix_time[b] = t
            if to_comm == 0:
                to_comm = comm_ticks
                c = _send(b, t, c, M, pos, fix_pos, fix_vel, fix_time, ring_pos, ring_vel,
                          ring_time, ring_src, ring_head, n_sent, sent_x, sent_t, sent_base,
                          sent_slot)
        counter[b] = c


@jit
def _merge_rows(b, i0, i1, k_now, due, n_due, at, ring_from, ring_done, ring_upto, ring_pos,
                ring_vel, ring_time, ring_src, ring_k0, msg_from, msg_count, msg_pos, msg_vel,
                msg_time):
    """:func:`merge` for receivers ``i0 .. i1 - 1`` of flock ``b`` at decision ``k_now``, from
    the broadcasts ``due[:n_due]``; ``at`` (M,) is scratch, all -1 (and left so)."""
    C = msg_from.shape[2]
    D = ring_pos.shape[3]
    G = ring_upto.shape[3]
    for i in range(i0, i1):
        cnt = msg_count[b, i]
        mapped = False
        for d in range(n_due):
            s = due[d]
            e_s, n_s = ring_done[s, b, i], ring_upto[s, b, i, min(k_now - ring_k0[s, b], G - 1)]
            if e_s >= n_s:
                continue
            if not mapped:
                for e in range(cnt):
                    at[msg_from[b, i, e]] = e
                mapped = True
            tm, src = ring_time[s, b], ring_src[s, b]
            while e_s < n_s:
                j = ring_from[s, b, i, e_s]
                e_s += 1
                e = at[j]
                if e < 0:
                    if cnt < C:
                        e = cnt
                        cnt += 1
                    else:  # full: the oldest message goes
                        e = 0
                        for f in range(1, C):
                            if msg_time[b, i, f] < msg_time[b, i, e] or (
                                    msg_time[b, i, f] == msg_time[b, i, e]
                                    and msg_from[b, i, f] < msg_from[b, i, e]):
                                e = f
                        if tm < msg_time[b, i, e] or (tm == msg_time[b, i, e]
                                                      and j < msg_from[b, i, e]):
                            continue  # ... which is the one just heard
                        at[msg_from[b, i, e]] = -1
                    at[j] = e
                    msg_from[b, i, e] = j
                    msg_time[b, i, e] = -np.inf
                if tm > msg_time[b, i, e]:
                    msg_time[b, i, e] = tm
                    for k in range(D):
                        msg_pos[b, i, e, k] = ring_pos[src, b, j, k]
                        msg_vel[b, i, e, k] = ring_vel[src, b, j, k]
            ring_done[s, b, i] = e_s
        msg_count[b, i] = cnt
        if mapped:
            for e in range(cnt):
                at[msg_from[b, i, e]] = -1


def merge(flocks, tick, n_sub, split, ring_from, ring_done, ring_upto, ring_pos, ring_vel,
          ring_time, ring_src, ring_k0, ring_first, ring_last, msg_from, msg_count, msg_pos,
          msg_vel, msg_time):
    """Each receiver of the ``flocks`` keeps, per sender, the newest fix arrived by the
    decision ``tick[b] // n_sub`` (of at most ``C`` senders: the most recently heard).

    Each broadcast's lists are grouped by the merge that takes them in (:func:`hear`)
    and ``ring_done`` counts what of each is merged, so every arrival is read once.
    Only broadcasts with arrivals due are looked at (``ring_first`` <= k); after their
    last merge ``ring_last`` becomes -1 and the broadcast is done.  A table
    holds its senders in no particular order (what reads it orders by itself); a new
    sender is appended, and a full table forgets its oldest message (equally old: the
    lower sender's), or the new one if that is older still.  With ``split`` > 1 the
    receivers of each flock are shared out in that many parts.
    """
    L, _, M, C = ring_from.shape
    F = len(flocks)
    due, n_due = np.empty((F, L), np.int64), np.zeros(F, np.int64)
    for q in range(F):
        b = flocks[q]
        for s in range(L):
            if ring_last[s, b] >= 0 and ring_first[s, b] <= tick[b] // n_sub:
                due[q, n_due[q]] = s
                n_due[q] += 1
    if split == 1:
        at = np.full((F, M), -1, np.int64)  # per flock: sender -> its entry in the table at hand
        for q in numba.prange(F):
            b = flocks[q]
            if n_due[q]:
                _merge_rows(b, 0, M, tick[b] // n_sub, due[q], n_due[q], at[q], ring_from,
                            ring_done, ring_upto, ring_pos, ring_vel, ring_time, ring_src,
                            ring_k0, msg_from, msg_count, msg_pos, msg_vel, msg_time)
    else:
        at = np.full((split, M), -1, np.int64)
        for q in range(F):
            b = flocks[q]
            if n_due[q]:
                for part in numba.prange(split):
                    _merge_rows(b, part * M // split, (part + 1) * M // split,
                                tick[b] // n_sub, due[q], n_due[q], at[part], ring_from,
                                ring_done, ring_upto, ring_pos, ring_vel, ring_time, ring_src,
                                ring_k0, msg_from, msg_count, msg_pos, msg_vel, msg_time)
    for q in range(F):
        b = flocks[q]
        for s in range(L):
            if ring_last[s, b] <= tick[b] // n_sub:
                ring_last[s, b] = -1


@jit
def _hear_pairs(b, n_sent, sent_x, sent_t, sent_base, sent_slot, outage_until, silent, k_b,
                comm_range, delay, jitter, packet_loss, loss_distance, loss_exponent, h, n_sub,
                tol, ring_time, due, bounds):
    """:func:`hear_pairs` for flock ``b``, its broadcasts in the order sent."""
    M = sent_x.shape[2]
    mask = due.shape[1] - 1
    r2 = comm_range * comm_range
    r2_lo, r2_hi = r2 * (1.0 - 1e-12), r2 * (1.0 + 1e-12)
    loss_by_distance = packet_loss > 0.0 and loss_exponent != 0.0
    for e in range(n_sent[b]):
        slot, t, base, x = sent_slot[e, b], sent_t[e, b], sent_base[e, b], sent_x[e, b]
        tm = ring_time[slot, b]
        k0 = _merge_index(t, h, n_sub, tol)
        n_bounds = _merge_index(max(tm + delay + jitter, t), h, n_sub, tol) - k0 + 1
        if n_bounds > mask + 1:  # (never: the simulator sizes Q for the arrival spread)
            raise ValueError("hear_pairs: Q too small for the arrival spread")
        for g in range(n_bounds):
            bounds[g] = float((k0 + g) * n_sub) * h + tol
        for i in range(M):
            if silent[b, i]:
                continue
            for j in range(M):
                if j == i or silent[b, j] or outage_until[b, j] > t:
                    continue
                a = _arrival(_squared_distance(x, i, j), k_b, base + np.uint64(2 * (i * M + j)),
                             t, tm, comm_range, r2_lo, r2_hi, delay, jitter, packet_loss,
                             loss_by_distance, loss_distance, loss_exponent)
                if a == -math.inf:
                    continue
                g = k0
                for f in range(n_bounds):  # the merge that takes it in (no branches)
                    g += a > bounds[f]
                due[b, g & mask, i, j - (j > i)] = slot  # no older than what it replaces


def hear_pairs(n_sent, sent_x, sent_t, sent_base, sent_slot, outage_until, silent, key,
               comm_range, delay, jitter, packet_loss, loss_distance, loss_exponent, h, n_sub,
               tol, ring_time, due):
    """:func:`hear` for flocks kept per pair (every receiver keeps every sender, all pairs
    searched): who hears what, and when, is decided exactly as there (from the same
    words of stream), but each receiver-sender pair notes only, for each merge to come,
    the newest broadcast that merge takes in: ``due[b, k % Q, i, c]``, its ring slot (-1:
    none) for the merge of decision k.  Column ``c`` of receiver i is sender
    ``c + (c >= i)``.  Broadcasts are heard in the order sent, so a later one replaces
    what an earlier one left for the same merge.  ``Q`` (a power of 2) exceeds the
    merges an arrival can wait for.
    """
    B = n_sent.shape[0]
    bounds = np.empty((B, due.shape[1]))
    for b in numba.prange(B):
        _hear_pairs(b, n_sent, sent_x, sent_t, sent_base, sent_slot, outage_until, silent, key[b],
                    comm_range, delay, jitter, packet_loss, loss_distance, loss_exponent, h, n_sub,
                    tol, ring_time, due, bounds[b])


def merge_pairs(flocks, tick, n_sub, ring_pos, ring_vel, ring_time, ring_src, msg_pos, msg_vel,
                msg_time, due):
    """:func:`merge` for flocks kept per pair (:func:`hear_pairs`): at decision k each pair
    takes in the broadcast ``due[b, k % Q, i, c]`` if its fix is newer than the one held,
    and clears the entry.  Merges run at every decision, so each entry is read once."""
    _, Q, M, C = due.shape
    D = ring_pos.shape[3]
    for q in numba.prange(len(flocks)):
        b = flocks[q]
        g = (tick[b] // n_sub) & (Q - 1)
        for i in range(M):
            for c in range(C):
                s = due[b, g, i, c]
                if s < 0:
                    continue
                due[b, g, i, c] = -1
                tm = ring_time[s, b]
                if tm > msg_time[b, i, c]:
                    j, src = c + (c >= i), ring_src[s, b]
                    msg_time[b, i, c] = tm
                    for k in range(D):
                        msg_pos[b, i, c, k] = ring_pos[src, b, j, k]
                        msg_vel[b, i, c, k] = ring_vel[src, b, j, k]


@jit(inline="always")
def _segment(x0, x1, b, i, j, r2):
    """Pair (i, j) moving linearly from ``x0`` to ``x1``: (share of the interval closer
    than r, inside at the start, inside at the end); see metrics.segment_collisions."""
    D = x0.shape[2]
    a = 0.0
    bb = 0.0
    c = 0.0
    e = 0.0
    for k in range(D):
        p0 = x0[b, j, k] - x0[b, i, k]
        p1 = x1[b, j, k] - x1[b, i, k]
        dp = p1 - p0
        a += dp * dp
        bb += p0 * dp
        c += p0 * p0
        e += p1 * p1
    bb *= 2.0
    c -= r2
    inside0 = c < 0.0
    inside1 = e < r2
    if a > 0.0:
        frac = 0.0
        disc = bb * bb - 4.0 * a * c
        if disc > 0.0:
            sq = math.sqrt(disc)
            q = -0.5 * (bb + (sq if bb >= 0.0 else -sq))
            s_a = q / a
            s_b = c / q
            lo = max(min(s_a, s_b), 0.0)
            hi = min(max(s_a, s_b), 1.0)
            frac = min(max(hi - lo, 0.0), 1.0)
    else:
        frac = 1.0 if inside0 else 0.0
    return frac, inside0, inside1


@jit(inline="always")
def _root(parent, i):
    while parent[i] != i:
        parent[i] = parent[parent[i]]
        i = parent[i]
    return i


@jit
def _pair_setup(b, x0, x, v, N, r_collision, agents, phi_radius, link_radius, grid_from, u,
                no_grid):
    """The per-flock part of :func:`pair_pass` before the pairs: unit velocities ``u``,
    the radius pairs must be within to count (``reach``) and the grid over it; returns
    (grid_on, grid, reach, the reach of a collision during the step, n_alive, speed_sum,
    Φ's pair sum)."""
    M, D = x.shape[1], x.shape[2]
    n_alive = 0
    speed_sum = 0.0
    suu = 0.0
    su0 = su1 = su2 = 0.0  # the sum of the unit velocities (D <= 3)
    for i in range(N):
        s2 = 0.0
        for k in range(D):
            s2 += v[b, i, k] * v[b, i, k]
        s = math.sqrt(s2)
        for k in range(D):
            u[i, k] = v[b, i, k] / s if s >= 1e-9 else 0.0
        if agents[b, i]:
            n_alive += 1
            speed_sum += s
            su0 += u[i, 0]
            su1 += u[i, 1] if D > 1 else 0.0
            su2 += u[i, 2] if D > 2 else 0.0
            for k in range(D):
                suu += u[i, k] * u[i, k]
    pair_sum = -suu + su0 * su0
    if D > 1:
        pair_sum += su1 * su1
    if D > 2:
        pair_sum += su2 * su2
    # pairs farther apart than `reach` at the end of the step contribute nothing
    # (no collision during it, no alignment, no link), so a grid can skip them
    disp = 0.0
    for m in range(M):
        d2 = 0.0
        for k in range(D):
            diff = x[b, m, k] - x0[b, m, k]
            d2 += diff * diff
        disp = max(disp, math.sqrt(d2))
    reach = max(max(phi_radius, link_radius), r_collision + 2.0 * disp)
    grid_on = M >= grid_from and reach < np.inf
    grid = _cell_list(x[b], reach / CELLS, np.ones(M, np.bool_)) if grid_on else no_grid
    return grid_on, grid, reach, r_collision + 2.0 * disp, n_alive, speed_sum, pair_sum


@jit
def _pair_init(M, N, touched, colliding, nn, phi, count, parent):
    for m in range(M):
        touched[m] = 0
        colliding[m] = 0
    for i in range(N):
        nn[i] = np.inf
        phi[i] = 0.0
        count[i] = 0
        parent[i] = i


@jit(inline="always")
def _squared(r):
    """``r`` squared, less and more a margin: distances whose square falls between are
    compared by their root, so ``d2 < lo or (d2 < hi and sqrt(d2) < r)`` is ``d < r``."""
    r2 = r * r
    return r2 * (1.0 - 1e-12), r2 * (1.0 + 1e-12)


@jit(inline="always")
def _closer(d2, r, r2):
    """``sqrt(d2) < r``, mostly without the root (``r2``: :func:`_squared` of r)."""
    return d2 < r2[0] or (d2 < r2[1] and math.sqrt(d2) < r)


@jit
def _pair_rows(b, i0, i1, x0, x, N, r_collision, seg_reach, counted_fly, counted_alive, agents,
               phi_radius, link_radius, u, grid_on, grid, run_lo, run_hi, touched, colliding, nn2,
               phi, count, parent, sums):
    """The pairs (i, j > i) of flock ``b`` with i in ``i0 .. i1 - 1``, added into the
    per-copter arrays given (``nn2``: squared nearest distances) and ``sums`` (events, time
    fraction, Φ_local sum and count).  A pair farther apart at the end of the step than
    ``seg_reach`` (r_collision plus the longest way any copter flew, twice) cannot have
    come within r_collision during it."""
    M, D = x.shape[1], x.shape[2]
    pcell, dims, start, order, xs, _ = grid
    r2 = r_collision * r_collision
    seg2, col2, phi2, link2 = (_squared(seg_reach), _squared(r_collision), _squared(phi_radius),
                               _squared(link_radius))
    ev, fr, local_sum, local_n = 0, 0.0, 0.0, 0
    for i in range(i0, i1):
        if grid_on:
            n_runs = _cell_runs(i, pcell, dims, start, run_lo, run_hi)
        else:
            run_lo[0], run_hi[0], n_runs = i + 1, M, 1
        for r in range(n_runs):
            for e in range(run_lo[r], run_hi[r]):
                j = order[e] if grid_on else e
                if j <= i:
                    continue
                d2 = 0.0
                for k in range(D):
                    diff = (xs[e, k] if grid_on else x[b, j, k]) - x[b, i, k]
                    d2 += diff * diff
                if counted_fly[b, i] and counted_fly[b, j] and d2 <= seg2[1]:
                    frac, inside0, inside1 = _segment(x0, x, b, i, j, r2)
                    if frac > 0.0 or inside0 or inside1:
                        touched[i] += 1
                        touched[j] += 1
                        if not inside0:
                            ev += 1
                    fr += frac
                if counted_alive[b, i] and counted_alive[b, j] and _closer(d2, r_collision, col2):
                    colliding[i] += 1
                    colliding[j] += 1
                if j >= N or not (agents[b, i] and agents[b, j]):
                    continue
                nn2[i] = min(nn2[i], d2)
                nn2[j] = min(nn2[j], d2)
                if _closer(d2, phi_radius, phi2):
                    dot = 0.0
                    for k in range(D):
                        dot += u[i, k] * u[j, k]
                    phi[i] += dot
                    phi[j] += dot
                    count[i] += 1
                    count[j] += 1
                    local_sum += dot
                    local_n += 1
                if _closer(d2, link_radius, link2):
                    ri, rj = _root(parent, i), _root(parent, j)
                    if ri != rj:
                        parent[max(ri, rj)] = min(ri, rj)
    sums[0] += ev
    sums[1] += fr
    sums[2] += local_sum
    sums[3] += local_n


@jit
def _pair_finish(b, x, N, agents, grid_on, reach, n_alive, speed_sum, pair_sum, sums, nn, count,
                 parent, size, events, fraction, phi_agent, out):
    """The per-flock part of :func:`pair_pass` after the pairs."""
    D = x.shape[2]
    events[b] = int(sums[0])
    fraction[b] = sums[1]
    for i in range(N):
        nn[i] = math.sqrt(nn[i])  # the root of the least square is the least root
    if grid_on:  # a nearest neighbour beyond `reach` may lie outside the searched cells
        for i in range(N):
            if agents[b, i] and nn[i] > reach:
                for j in range(N):
                    if j != i and agents[b, j]:
                        d2 = 0.0
                        for k in range(D):
                            diff = x[b, j, k] - x[b, i, k]
                            d2 += diff * diff
                        nn[i] = min(nn[i], math.sqrt(d2))
    nn_sum = 0.0
    n_clusters = 0
    size[:N] = 0
    for i in range(N):
        if count[i] > 0:
            phi_agent[b, i] /= count[i]
        if agents[b, i]:
            if nn[i] < np.inf:
                nn_sum += nn[i]
            r = _root(parent, i)
            size[r] += 1
            if r == i:
                n_clusters += 1
    nn_mean = nn_sum / max(n_alive, 1)
    var = 0.0
    for i in range(N):
        if agents[b, i] and nn[i] < np.inf:
            var += (nn[i] - nn_mean) ** 2
    var /= max(n_alive, 1)
    out[b, 0] = pair_sum / max(n_alive * (n_alive - 1), 1) if n_alive >= 2 else 0.0
    out[b, 1] = sums[2] / sums[3] if sums[3] > 0 else 0.0
    out[b, 2] = nn_mean if n_alive >= 2 else 0.0
    out[b, 3] = math.sqrt(var) if n_alive >= 2 else 0.0
    out[b, 4] = n_clusters
    out[b, 5] = size[:N].max() if N > 0 else 0
    out[b, 6] = speed_sum / max(n_alive, 1)


def pair_pass(x0, x, v, n_agents, r_collision, counted_fly, counted_alive, agents, phi_radius,
              link_radius, grid_from, split, touched, events, fraction, colliding, phi_agent, out):
    """Everything pairwise of one decision, per flock, in one pass over the pairs.

    Collisions over all ``M`` copters, between pairs whose both copters are
    ``counted_fly`` (during the step) or ``counted_alive`` (at its end): ``touched``
    (B, M) partners each touched, ``events`` (B,) collision events, ``fraction`` (B,)
    summed share of the step pairs spent in collision, ``colliding`` (B, M) partners
    closer than ``r_collision`` now.  Flock metrics of the ``agents`` (B, N) mask of the
    first ``n_agents``: ``phi_agent`` (B, N) and, in ``out`` (B, 7), Φ, Φ_local, mean and
    std of the nearest-neighbour distance, clusters within ``link_radius``, the largest
    one's size and the mean speed (the definitions of :mod:`flockenv.metrics`).  With
    ``split`` > 1 each flock's pairs are shared out in that many parts, each adding into
    arrays of its own, summed after.
    """
    B, M, D = x.shape
    N = n_agents
    P = split
    us, nns = np.empty((B, N, D)), np.empty((B, N))
    counts, parents, sizes = (np.empty((B, N), np.int64), np.empty((B, N), np.int64),
                              np.empty((B, N), np.int64))
    # the runs of the cell list each copter's neighbours lie in
    run_lo, run_hi = np.empty((B * P, RUNS), np.int64), np.empty((B * P, RUNS), np.int64)
    sums = np.zeros((B, P, 4))
    no_grid = _no_cells(D)
    if P == 1:
        for b in numba.prange(B):
            grid_on, grid, reach, seg_reach, n_alive, speed_sum, pair_sum = _pair_setup(
                b, x0, x, v, N, r_collision, agents, phi_radius, link_radius, grid_from, us[b],
                no_grid)
            _pair_init(M, N, touched[b], colliding[b], nns[b], phi_agent[b], counts[b], parents[b])
            _pair_rows(b, 0, M, x0, x, N, r_collision, seg_reach, counted_fly, counted_alive,
                       agents, phi_radius, link_radius, us[b], grid_on, grid, run_lo[b], run_hi[b],
                       touched[b], colliding[b], nns[b], phi_agent[b], counts[b], parents[b],
                       sums[b, 0])
            _pair_finish(b, x, N, agents, grid_on, reach, n_alive, speed_sum, pair_sum, sums[b, 0],
                         nns[b], counts[b], parents[b], sizes[b], events, fraction, phi_agent, out)
        return
    p_touched, p_colliding = np.empty((P, M), np.int64), np.empty((P, M), np.int64)
    p_nn, p_phi = np.empty((P, N)), np.empty((P, N))
    p_count, p_parent = np.empty((P, N), np.int64), np.empty((P, N), np.int64)
    for b in range(B):
        grid_on, grid, reach, seg_reach, n_alive, speed_sum, pair_sum = _pair_setup(
            b, x0, x, v, N, r_collision, agents, phi_radius, link_radius, grid_from, us[b], no_grid)
        for part in numba.prange(P):
            _pair_init(M, N, p_touched[part], p_colliding[part], p_nn[part], p_phi[part],
                       p_count[part], p_parent[part])
            _pair_rows(b, part * M // P, (part + 1) * M // P, x0, x, N, r_collision, seg_reach,
                       counted_fly, counted_alive, agents, phi_radius, link_radius, us[b], grid_on,
                       grid, run_lo[part], run_hi[part], p_touched[part], p_colliding[part],
                       p_nn[part], p_phi[part], p_count[part], p_parent[part], sums[b, part])
        _pair_init(M, N, touched[b], colliding[b], nns[b], phi_agent[b], counts[b], parents[b])
        parent = parents[b]
        for part in range(P):  # the parts' sums, minima and links, in part order
            for m in range(M):
                touched[b, m] += p_touched[part, m]
                colliding[b, m] += p_colliding[part, m]
            for i in range(N):
                nns[b, i] = min(nns[b, i], p_nn[part, i])
                phi_agent[b, i] += p_phi[part, i]
                counts[b, i] += p_count[part, i]
                r = _root(p_parent[part], i)
                if r != i:
                    ri, rr = _root(parent, i), _root(parent, r)
                    if ri != rr:
                        parent[max(ri, rr)] = min(ri, rr)
            if part:
                for k in range(4):
                    sums[b, 0, k] += sums[b, part, k]
        _pair_finish(b, x, N, agents, grid_on, reach, n_alive, speed_sum, pair_sum, sums[b, 0],
                     nns[b], counts[b], parents[b], sizes[b], events, fraction, phi_agent, out)


def neighbor_slots(out, msg_from, msg_count, msg_pos, msg_vel, msg_time, own_p, own_v, t, timeout,
                   n_agents, k_slots, pos_scale, vel_scale, age_scale, off_pos, off_vel, off_age,
                   off_mask, split):
    """The neighbour fields of every agent's observation, written into ``out`` (B, N, obs).

    Agent i's slots hold, nearest first by measured distance, the senders j < N whose
    latest message is younger than ``timeout``: message position and velocity relative
    to i's own fix, the message age, and mask 1; unused slots are set to 0.  With ``split`` > 1
    the agents of each flock are shared out in that many parts.
    """
    B = out.shape[0]
    N, K, D = n_agents, k_slots, own_p.shape[2]
    C = msg_from.shape[2]
    dists, orders = np.empty((B * split, 2, C)), np.empty((B * split, 3, C), np.int64)
    for q in numba.prange(B * split):
        b, part = q // split, q % split
        dist, near, order, shown = dists[q, 0], dists[q, 1], orders[q, 0], orders[q, 1]
        sender = orders[q, 2]  # (side by side with dist: the ranking reads both in order)
        oldest = t[b] - timeout
        for i in range(part * N // split, (part + 1) * N // split):
            n = 0
            for e in range(msg_count[b, i]):  # the messages to show, and their distances
                if msg_from[b, i, e] >= N or msg_time[b, i, e] <= oldest:
                    continue
                d2 = 0.0
                for k in range(D):
                    diff = msg_pos[b, i, e, k] - own_p[b, i, k]
                    d2 += diff * diff
                dist[n] = math.sqrt(d2)
                shown[n] = e
                sender[n] = msg_from[b, i, e]
                n += 1
            # nearest first (equally near: the lower sender first)
            if n <= 2 * K:  # few: each one's rank, counted with no branches to mispredict
                for f in range(n):
                    d, j = dist[f], sender[f]
                    rank = 0
                    for r in range(n):
                        rank += (dist[r] < d) | ((dist[r] == d) & (sender[r] < j))
                    if rank < K:
                        order[rank] = shown[f]
            else:  # many: insertion into the sorted first K
                for f in range(n):
                    d, e = dist[f], shown[f]
                    j = msg_from[b, i, e]
                    p = min(f, K)
                    while p > 0 and (near[p - 1] > d or (
                            near[p - 1] == d and msg_from[b, i, order[p - 1]] > j)):
                        if p < K:
                            near[p] = near[p - 1]
                            order[p] = order[p - 1]
                        p -= 1
                    if p < K:
                        near[p] = d
                        order[p] = e
            for s in range(min(n, K)):
                e = order[s]
                for k in range(D):
                    out[b, i, off_pos + s * D + k] = (msg_pos[b, i, e, k] - own_p[b, i, k]) / pos_scale
                    out[b, i, off_vel + s * D + k] = (msg_vel[b, i, e, k] - own_v[b, i, k]) / vel_scale
                out[b, i, off_age + s] = (t[b] - msg_time[b, i, e]) / age_scale
                out[b, i, off_mask + s] = 1.0
            for s in range(min(n, K), K):
                for k in range(D):
                    out[b, i, off_pos + s * D + k] = 0.0
                    out[b, i, off_vel + s * D + k] = 0.0
                out[b, i, off_age + s] = 0.0
                out[b, i, off_mask + s] = 0.0


@across_cores
def _scale_rows(v, limit, divide, out):
    D = v.shape[1]
    for r in numba.prange(v.shape[0]):
        s = v[r, 0] * v[r, 0]
        for k in range(1, D):
            s += v[r, k] * v[r, k]
        n = math.sqrt(s)
        if divide:  # v / max(|v|, limit)
            d = max(n, limit)
            for k in range(D):
                out[r, k] = v[r, k] / d
        else:  # v * min(1, limit / |v|)
            f = min(1.0, limit / max(n, 1e-300))
            for k in range(D):
                out[r, k] = v[r, k] * f


def clip_norm(v: np.ndarray, limit: float, par: int = 0) -> np.ndarray:
    """``v`` (..., D) with each vector's norm clipped to ``limit`` (``v * min(1, limit/|v|)``);
    ``par`` 1: across cores."""
    v = np.ascontiguousarray(v, dtype=np.float64)
    out = np.empty_like(v)
    _scale_rows[par](v.reshape(-1, v.shape[-1]), limit, False, out.reshape(-1, v.shape[-1]))
    return out


def within_unit(a: np.ndarray, par: int = 0) -> np.ndarray:
    """``a`` (..., D) with each vector longer than 1 scaled to norm 1 (``a / max(|a|, 1)``);
    ``par`` 1: across cores."""
    a = np.ascontiguousarray(a, dtype=np.float64)
    out = np.empty_like(a)
    _scale_rows[par](a.reshape(-1, a.shape[-1]), 1.0, True, out.reshape(-1, a.shape[-1]))
    return out


@jit
def leader_messages(msg_from, msg_count, msg_pos, msg_vel, msg_time, leader, n_agents):
    """(B, N, D) position and velocity, and (B, N) time, of each agent's latest message
    from copter ``leader`` (time -inf: none)."""
    B, D = msg_from.shape[0], msg_pos.shape[3]
    pos, vel = np.zeros((B, n_agents, D)), np.zeros((B, n_agents, D))
    time = np.full((B, n_agents), -np.inf)
    for b in range(B):
        for i in range(n_agents):
            for e in range(msg_count[b, i]):
                if msg_from[b, i, e] == leader:
                    pos[b, i], vel[b, i], time[b, i] = msg_pos[b, i, e], msg_vel[b, i, e], msg_time[b, i, e]
                    break
    return pos, vel, time


# The loops over flocks, each compiled twice from one source: serially for small
# batches (no thread start-up per call) and across cores for large ones, or for large
# flocks, whose copters are shared out among the cores.
PARALLEL_BATCH = 256
SPLIT_MIN, SPLIT_PARTS = 512, 16


_LOOPS = {f.__name__: across_cores(f)
          for f in (draw, substeps, hear, merge, hear_pairs, merge_pairs, pair_pass, neighbor_slots)}
draw, substeps, hear, merge, hear_pairs, merge_pairs, pair_pass, neighbor_slots = (
    _LOOPS[k][0] for k in ("draw", "substeps", "hear", "merge", "hear_pairs", "merge_pairs",
                           "pair_pass", "neighbor_slots"))


def for_batch(batch_size: int, flock_size: int) -> tuple[dict, int, int]:
    """(name -> the compiled loop to use, split, par) for ``batch_size`` flocks of
    ``flock_size`` copters: flocks of at least :data:`SPLIT_MIN` have their copters
    shared out in ``split`` parts, run across cores; smaller flocks run across cores
    from :data:`PARALLEL_BATCH` flocks on.  ``par`` (1: across cores) picks the build of
    the other loops (:func:`across_cores`)."""
    threads = numba.config.NUMBA_NUM_THREADS
    # fixed (not the core count): the parts' float sums add up the same on every machine
    split = SPLIT_PARTS if flock_size >= SPLIT_MIN else 1
    par = int(threads > 1 and (batch_size >= PARALLEL_BATCH or split > 1))
    return {k: v[par] for k, v in _LOOPS.items()}, split, par
