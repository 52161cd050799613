"""Which build of the simulator's loops a batch runs: serially, or across cores.

Every loop over flocks is compiled twice from one source (:func:`flockenv.jit.across_cores`):
serially for small batches (no thread start-up per call) and across cores for batches of
:data:`PARALLEL_BATCH` flocks or more, or for flocks of :data:`SPLIT_MIN` copters or more,
whose copters are shared out among the cores in :data:`SPLIT_PARTS` parts.

Every loop takes its work items from one place, :mod:`~flockenv.sim.kernels.parts`
(ranges of flocks, or parts of a large flock's copters).  What is not written once is
the few lines around them: the three loops that share a large flock out come as two
(``hear`` and ``hear_parts``, ``merge`` and ``merge_parts``, ``pair_pass`` and
``pair_pass_parts``: "flocks across cores, each whole" and "one at a time, its rows in
parts across cores"), each calling the loop's own functions, so that small flocks
never compile the parts'.  numba (0.68) cannot express one generic driver for them that
keeps the disk cache and the loops across cores: a function passed as an argument, or
held in a closure, disables the cache (every run would compile again); a copy of the
driver with the loop's functions as its globals (as ``across_cores`` makes its copies)
must take the loop's arguments as ``*args``, and a ``prange`` body cannot read those
(numba's parfor lowering passes a body only arrays, scalars and one level of tuples of
them: "scalar type Tuple(...) given for non scalar argument").
"""

from __future__ import annotations

import statistics
from typing import Callable, NamedTuple

import numba

from flockenv.jit import across_cores
from flockenv.sim.kernels import dynamics, pairs, radio_lists, radio_pairs, slots, streams

__all__ = ["Loops", "Dispatch", "Build", "BUILDS", "for_batch", "PARALLEL_BATCH", "SPLIT_MIN",
           "SPLIT_PARTS", "BuildChoice"]

#: Batch size from which the loops run across cores.
PARALLEL_BATCH = 256
#: Flock size from which a flock's copters are shared out among the cores, in this many
#: parts (fixed, not the core count: the parts' float sums add up the same on every machine).
SPLIT_MIN, SPLIT_PARTS = 512, 16


class Loops(NamedTuple):
    """One build of each loop over flocks."""

    draw: Callable
    substeps: Callable
    listen_pairs: Callable
    hear: Callable
    hear_parts: Callable
    merge: Callable
    merge_parts: Callable
    pair_pass: Callable
    pair_pass_parts: Callable
    neighbor_slots: Callable


class Dispatch(NamedTuple):
    """How a batch runs."""

    loops: Loops  # the build of each loop
    split: int    # parts each flock's copters are shared out in (1: none)
    par: int      # 1: across cores (also the build of the other loops: flockenv.jit.across_cores)


_BUILT = Loops(draw=across_cores(streams.draw), substeps=across_cores(dynamics.substeps),
               listen_pairs=across_cores(radio_pairs.listen_pairs),
               hear=across_cores(radio_lists.hear), hear_parts=across_cores(radio_lists.hear_parts),
               merge=across_cores(radio_lists.merge),
               merge_parts=across_cores(radio_lists.merge_parts),
               pair_pass=across_cores(pairs.pair_pass),
               pair_pass_parts=across_cores(pairs.pair_pass_parts),
               neighbor_slots=across_cores(slots.neighbor_slots))
#: The serial build of every loop ([0]) and the one across cores ([1]).
BUILDS = tuple(Loops._make(builds[par] for builds in _BUILT) for par in (0, 1))


def for_batch(batch_size: int, flock_size: int) -> Dispatch:
    """How ``batch_size`` flocks of ``flock_size`` copters run: flocks of at least
    :data:`SPLIT_MIN` have their copters shared out in :data:`SPLIT_PARTS` parts, across
    cores; smaller flocks run across cores from :data:`PARALLEL_BATCH` flocks on."""
    threads = numba.config.NUMBA_NUM_THREADS
    split = SPLIT_PARTS if flock_size >= SPLIT_MIN else 1
    par = int(threads > 1 and (batch_size >= PARALLEL_BATCH or split > 1))
    return Dispatch(loops=BUILDS[par], split=split, par=par)


class Build:
    """The build one engine's components call, held in one place: the simulator, the
    observer and the rewarder each keep this object and read its :class:`Dispatch` at
    every call, so running the other build (:class:`BuildChoice`) is one call of
    :meth:`use`, which every component sees."""

    __slots__ = ("dispatch",)

    def __init__(self, dispatch: Dispatch):
        self.dispatch = dispatch

    @property
    def loops(self) -> Loops:
        return self.dispatch.loops

    @property
    def split(self) -> int:
        return self.dispatch.split

    @property
    def par(self) -> int:
        return self.dispatch.par

    def use(self, par: int) -> None:
        """Run the serial (0) or the multi-core (1) build of every loop from now on (the
        same bits: :func:`for_batch`)."""
        self.dispatch = Dispatch(loops=BUILDS[par], split=self.dispatch.split, par=par)


class BuildChoice:
    """Which build a batch that may run across cores does run, chosen by timing both.

    Both builds give the same bits (the tests hold them to it), so the choice is one of
    speed alone.  On a machine of its own a batch is fastest across cores; beside a busy
    process, the cores it would wait for are not its own, and one thread is faster.  So a
    batch times its steps: every :attr:`EVERY` steps it runs :attr:`PROBES` steps of each
    build in turn (serial first), and flies on with the build whose median step was the
    shorter, until the next probe.  A batch whose dispatch is serial (one thread, or a
    small batch) never probes.  ``step()`` says the build of the next step, ``took()``
    is given its time.
    """

    #: steps of each build a probe times
    PROBES = 3
    #: steps between the ends of two probes
    EVERY = 200

    def __init__(self, par: int):
        self.enabled = par == 1
        self.par = par
        self._k = 0
        self._times: tuple = ([], [])

    def step(self) -> int:
        """The build the next step runs (0: serial, 1: across cores)."""
        k = self._k % (self.EVERY + 2 * self.PROBES)
        return k % 2 if self.enabled and k < 2 * self.PROBES else self.par

    def took(self, par: int, seconds: float) -> None:
        """The step just run (build ``par``) took ``seconds``."""
        if not self.enabled:
            return
        k = self._k % (self.EVERY + 2 * self.PROBES)
        self._k += 1
        if k < 2 * self.PROBES:
            self._times[par].append(seconds)
            if k == 2 * self.PROBES - 1:
                serial, parallel = (statistics.median(t) for t in self._times)
                self.par = int(parallel < serial)
                self._times = ([], [])
