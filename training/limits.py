"""Caps on what a file may ask of the machine that reads it.

A run folder or a recipe is data that anyone may hand over; these caps are checked
before anything is allocated for it, so that a small file cannot ask for gigabytes or
hours.  They are far above anything ``flockenv train`` writes (the shipped policies:
``run.json`` of 52 kB, ``policy.npz`` of 1 MB, layers 64 wide, two deep).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

__all__ = ["Range", "LAYER_WIDTH", "NEAREST", "MAX_RECORD_BYTES", "MAX_RESULTS_BYTES",
           "MAX_RECORD_DEPTH", "MAX_ARRAY_BYTES", "MAX_SNAPSHOT_BYTES",
           "MAX_LAYER_WIDTH", "MAX_DEPTH", "MAX_OBS_WIDTH", "MAX_ACTION_DIM"]

#: Bytes of a JSON record (``run.json``, a recipe).
MAX_RECORD_BYTES = 8 * 2**20
#: Bytes of a benchmark's ``results.json`` read back (``--reuse``): every per-seed number of
#: every (condition, policy) cell, about 1.1 MB a policy for the whole suite v2.
MAX_RESULTS_BYTES = 64 * 2**20
#: Nesting of a JSON record (objects and lists within each other).
MAX_RECORD_DEPTH = 64
#: Uncompressed bytes of one array of a ``policy.npz``.
MAX_ARRAY_BYTES = 256 * 2**20
#: Uncompressed bytes of all arrays of a ``policy.npz`` together.
MAX_SNAPSHOT_BYTES = 1024 * 2**20
#: Units of one layer of a network (``net_arch`` entries, ``hidden``, ``heads``).
MAX_LAYER_WIDTH = 1024
#: Hidden layers of a network (entries of ``net_arch``, or of its ``pi`` and ``vf``).
MAX_DEPTH = 8
#: Inputs of a network (the width of a flat observation, a set layout's own fields).
MAX_OBS_WIDTH = 16384
#: Outputs of a policy (its action's size).
MAX_ACTION_DIM = 16


@dataclass(frozen=True)
class Range:
    """The values a numeric setting may take: an integer (``integer``) or a finite real
    number between ``low`` and ``high`` (None: unbounded), ``low`` itself excluded when
    ``low_open``.  :meth:`check` turns any other value into a ValueError naming it."""

    low: float | None = None
    high: float | None = None
    integer: bool = False
    low_open: bool = False

    def __str__(self) -> str:
        kind = "an integer" if self.integer else "a number"
        if self.high is None:
            return f"{kind} {'>' if self.low_open else '>='} {self.low}" if self.low is not None else kind
        if self.low is None:
            return f"{kind} <= {self.high}"
        return f"{kind} in {'(' if self.low_open else '['}{self.low}, {self.high}]"

    def contains(self, value) -> bool:
        if isinstance(value, bool) or not isinstance(value, int if self.integer else (int, float)):
            return False
        if not self.integer and not math.isfinite(value):
            return False
        if self.low is not None and (value <= self.low if self.low_open else value < self.low):
            return False
        return self.high is None or value <= self.high

    def check(self, name: str, value, where: str = "") -> None:
        """ValueError ``WHERE NAME must be RANGE (got VALUE)`` unless ``value`` is in range."""
        if not self.contains(value):
            raise ValueError(f"{where}{name} must be {self} (got {value!r})")


#: The width of a layer, an encoding or the number of attention heads.
LAYER_WIDTH = Range(1, MAX_LAYER_WIDTH, integer=True)
#: How many heard neighbours a set architecture may be told to read (``nearest``; more
#: than the slots is every one).
NEAREST = Range(1, integer=True)
