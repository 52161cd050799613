"""The simulator's compiled loops (numba, cached on disk after the first run), by model concern.

=================  =====================================================================
module             what it holds
=================  =====================================================================
``records``        the named records the loops take (parameters, the state's arrays)
``streams``        each flock's counter-based random stream (:func:`draw`)
``dynamics``       one decision of flight: controller, GPS, broadcasts (:func:`substeps`)
``radio``          the radio's law: who hears a broadcast, and which merge takes it in
``radio_pairs``    small flocks' radio, per receiver-sender pair (:func:`listen_pairs`)
``radio_lists``    large flocks' radio, in lists per broadcast (:func:`hear`, :func:`merge`
                   and their ``_parts`` for flocks shared out)
``cells``          neighbour search: cell lists and distance tests
``pairs``          the pair pass: collisions, Φ, nearest neighbours, clusters
                   (:func:`pair_pass`, :func:`pair_pass_parts`)
``slots``          the observations' neighbour slots, the leader's messages
``norms``          norm clipping (:func:`clip_norm`, :func:`within_unit`, :func:`command`)
``parts``          the work items of a loop across cores (ranges of flocks, parts of one)
``dispatch``       which build a batch runs: serial or across cores (:func:`for_batch`)
``cache``          the disk cache, stamped with the whole package's source
=================  =====================================================================

The names below are the serial builds of the loops over flocks; a simulator runs the
build :func:`for_batch` picks (``Simulator.loops``).  The model the loops compute is
described once, in :mod:`flockenv.sim.core`.
"""

from flockenv.sim.kernels import cache  # noqa: F401  (first: before anything is compiled)
from flockenv.jit import across_cores
from flockenv.sim.kernels import dispatch
from flockenv.sim.kernels.cells import GRID_MIN
from flockenv.sim.kernels.dispatch import (BUILDS, PARALLEL_BATCH, SPLIT_MIN, SPLIT_PARTS, Build,
                                           BuildChoice, Dispatch, Loops, for_batch)
from flockenv.sim.kernels.dynamics import send
from flockenv.sim.kernels.pairs import PAIR_METRICS
from flockenv.sim.kernels.radio import n_merges
from flockenv.sim.kernels.radio_pairs import PAIRS_MAX
from flockenv.sim.kernels.records import (GPS, Clock, Commands, Flight, Held, Messages,
                                          PairResults, Pairs, Physics, Radio, Ring, RingLists,
                                          Sent, Slots, packed)
from flockenv.sim.kernels.norms import all_finite, clip_norm, command, within_unit
from flockenv.sim.kernels.slots import leader_messages

_SERIAL = BUILDS[0]
draw, substeps = _SERIAL.draw, _SERIAL.substeps
hear, hear_parts, merge, merge_parts = (_SERIAL.hear, _SERIAL.hear_parts, _SERIAL.merge,
                                        _SERIAL.merge_parts)
listen_pairs = _SERIAL.listen_pairs
pair_pass, pair_pass_parts, neighbor_slots = (_SERIAL.pair_pass, _SERIAL.pair_pass_parts,
                                               _SERIAL.neighbor_slots)

__all__ = ["draw", "substeps", "send", "hear", "hear_parts", "merge", "merge_parts",
           "listen_pairs", "pair_pass", "pair_pass_parts",
           "neighbor_slots", "leader_messages", "clip_norm", "within_unit", "command", "all_finite",
           "for_batch", "Dispatch", "Build", "BuildChoice", "Loops", "BUILDS", "dispatch", "n_merges", "packed", "across_cores", "GRID_MIN",
           "PAIRS_MAX", "SPLIT_MIN", "SPLIT_PARTS", "PARALLEL_BATCH", "PAIR_METRICS", "Clock",
           "Physics", "GPS", "Radio", "Flight", "Commands", "Held", "Ring", "RingLists", "Sent",
           "Messages", "Pairs", "PairResults", "Slots"]
