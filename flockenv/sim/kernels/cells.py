"""Neighbour search: a cell list (a dense grid of cubes), the runs of it a search reads,
and the distance tests against a radius.

Flocks of :data:`GRID_MIN` copters or more find who is within a radius of whom with a
cell list, smaller ones look at all pairs; both find the same pairs.  Cubes are
1 / :data:`CELLS` of the search radius, so a search covers (2 CELLS + 1) ** D cubes,
less ground than 3 ** D cubes of the whole radius, in at most :data:`RUNS` runs of
memory.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np

from flockenv.jit import jit

__all__ = ["GRID_MIN", "CELLS", "RUNS", "Grid", "cell_list", "no_cells", "cell_runs",
           "squared_distance", "squared_margins", "closer"]

#: Flock size from which neighbour searches use a cell list (a grid of cubes).
GRID_MIN = 128
#: Cubes of the cell list are 1 / CELLS of the search radius.
CELLS = 2
RUNS = (2 * CELLS + 1) ** 2  # runs of memory a search reads, at most (D <= 3)


class Grid(NamedTuple):
    """A cell list of n points in D dimensions."""

    cube: np.ndarray   # (n, D) int64: each point's cube, per axis
    dims: np.ndarray   # (D,) int64: cubes along each axis
    start: np.ndarray  # (cubes + 1,) int64: cube c holds order[start[c]:start[c + 1]]
    order: np.ndarray  # (n,) int64: the points in cube order
    pos: np.ndarray    # (n, D) their positions, in that order
    able: np.ndarray   # (n,) bool: their flags, in that order


@jit
def cell_list(x, cell, able):
    """The :class:`Grid` of the points ``x`` (n, D) in cubes of side at least ``cell``
    (never more cubes than about 2 n: a flock spread thin gets larger ones, which only adds
    candidates), each cube's points by index, with the flags ``able``: a neighbourhood
    reads a few runs of memory."""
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
    cube_of = np.empty((n, D), np.int64)
    cube = np.empty(n, np.int64)
    start = np.zeros(total + 1, np.int64)
    for i in range(n):
        c = 0
        for k in range(D):
            cube_of[i, k] = min(int((x[i, k] - lo[k]) / cell), dims[k] - 1)
            c = c * dims[k] + cube_of[i, k]
        cube[i] = c
        start[c + 1] += 1
    for c in range(total):
        start[c + 1] += start[c]
    fill = start[:-1].copy()
    order = np.empty(n, np.int64)
    xs = np.empty((n, D))
    oks = np.empty(n, np.bool_)
    for i in range(n):
        e = fill[cube[i]]
        fill[cube[i]] += 1
        order[e] = i
        for k in range(D):
            xs[e, k] = x[i, k]
        oks[e] = able[i]
    return Grid(cube=cube_of, dims=dims, start=start, order=order, pos=xs, able=oks)


@jit
def no_cells(D):
    """An empty :func:`cell_list` (of the same types), for searches over all pairs."""
    return Grid(cube=np.zeros((0, D), np.int64), dims=np.zeros(D, np.int64),
                start=np.zeros(1, np.int64), order=np.zeros(0, np.int64), pos=np.zeros((0, D)),
                able=np.zeros(0, np.bool_))


@jit(inline="always")
def cell_runs(i, grid, run_lo, run_hi):
    """The runs of ``grid.order`` holding the cubes within :data:`CELLS` cubes of point i's
    along every axis (its own included), into ``run_lo`` and ``run_hi``: rows along the
    last axis are contiguous, one run each; returns how many (at most ``RUNS``)."""
    cube, dims, start = grid.cube, grid.dims, grid.start
    D = dims.shape[0]
    n_runs = 0
    last = D - 1
    width = 2 * CELLS + 1
    lo = max(cube[i, last] - CELLS, 0)  # the cubes along the last axis
    hi = min(cube[i, last] + CELLS, dims[last] - 1)
    for offset in range(width ** last):  # the rows of cubes over the other axes
        row = 0
        digits = offset
        inside = True
        for k in range(last):
            along = cube[i, k] + digits % width - CELLS
            digits //= width
            if along < 0 or along >= dims[k]:
                inside = False
            row = row * dims[k] + along
        if inside:
            run_lo[n_runs] = start[row * dims[last] + lo]
            run_hi[n_runs] = start[row * dims[last] + hi + 1]
            n_runs += 1
    return n_runs


@jit(inline="always")
def squared_distance(x, i, j):
    """|x[j] - x[i]|**2 of the rows of ``x``."""
    if x.shape[1] == 2:  # the loop below in scalars (the same sums; the hearing a thirtieth faster)
        d0, d1 = x[j, 0] - x[i, 0], x[j, 1] - x[i, 1]
        d2 = 0.0 + d0 * d0
        return d2 + d1 * d1
    d2 = 0.0
    for k in range(x.shape[1]):
        diff = x[j, k] - x[i, k]
        d2 += diff * diff
    return d2


@jit(inline="always")
def squared_margins(r):
    """``r`` squared, less and more a margin: distances whose square falls between are
    compared by their root, so ``d2 < lo or (d2 < hi and sqrt(d2) < r)`` is ``d < r``."""
    r2 = r * r
    return r2 * (1.0 - 1e-12), r2 * (1.0 + 1e-12)


@jit(inline="always")
def closer(d2, r, margins):
    """``sqrt(d2) < r``, mostly without the root (``margins``: :func:`squared_margins` of r)."""
    return d2 < margins[0] or (d2 < margins[1] and math.sqrt(d2) < r)
