"""``flockenv tune``: the parameters of a scripted law, tuned by CMA-ES on training seeds.

The search is over a declared box of each law's parameters (:data:`BOXES`: name ->
``(low, high, scale)``), mapped onto the unit cube (logarithmically where the scale is
``"log"``), where CMA-ES (the ``cma`` package, the ``tune`` extra) starts from the law's
defaults with a step of :data:`SIGMA0` and stays inside ``[0, 1]`` (its ``bounds``).  A
candidate's fitness is the mean 2018 fitness (:mod:`flockenv.scoring`, ``fitness``) of its
flights over a declared mixture of suite v2 conditions (:data:`MIXTURE`), each built as
the benchmark builds it, flown on training seeds only (root seeds below
:data:`~flockenv.benchmark.suite.EVAL_SEED_BASE`): a tuned law never meets an evaluation
seed before the benchmark.  Every candidate of a generation flies the same seeds.

The evaluations of a generation run through :func:`flockenv.evaluation.executor.run_cells`
(here, or as Ray tasks).  After each generation ``tune.json`` is rewritten atomically
(plain JSON: the candidates, their fitnesses, the best so far and CMA-ES's step), so a run
that stops can be resumed from its last complete generation: the search is rebuilt from
the same seed and options and the recorded generations are replayed into it (each
candidate it asks for is checked against the record) before it goes on.  When the run
ends, ``params.json`` (the best set, which loads wherever a policy is named:
:func:`flockenv.training.policy.read_tuned`), the final ``tune.json`` and
``convergence.png`` appear together.
"""

from flockenv.tuning.search import RECORD, evaluate, tune
from flockenv.tuning.space import (BOXES, FULL, MIXTURE, QUICK, QUICK_MIXTURE, SIGMA0,
                                   TUNE_SEED_BASE, TUNE_SEED_STRIDE, Plan, plan_of, start,
                                   to_params, to_unit, training_seeds)

__all__ = ["BOXES", "MIXTURE", "QUICK_MIXTURE", "Plan", "FULL", "QUICK", "SIGMA0",
           "TUNE_SEED_BASE", "TUNE_SEED_STRIDE", "RECORD", "plan_of", "training_seeds",
           "to_params", "to_unit", "start", "evaluate", "tune"]
