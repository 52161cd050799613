"""Confidence intervals of the benchmark: stratified bootstrap with ``rliable``.

Every interval is a 95 % percentile bootstrap (:func:`rliable.library.get_interval_estimates`)
of ``REPS`` replications drawn with the seed ``BOOTSTRAP_SEED``, so the same per-seed
numbers always give the same intervals (locally and on Ray).  Per condition the strata are
the scores (each resampled over the condition's seeds); the aggregate over conditions is
rliable's interquartile mean with the conditions as strata (its "tasks").  ``rliable`` is
the ``bench`` extra (``pip install "flockenv[bench]"``); it is imported when needed.
"""

from __future__ import annotations

import warnings

import numpy as np

__all__ = ["REPS", "CONFIDENCE", "BOOTSTRAP_SEED", "mean_intervals", "iqm_interval",
           "mean_interval", "performance_profile", "rliable_modules"]

REPS = 2000
CONFIDENCE = 0.95
BOOTSTRAP_SEED = 0
BENCH_HINT = 'pip install "flockenv[bench]"'


def rliable_modules():
    """``(rliable.library, rliable.metrics)``, or a ValueError saying how to install them."""
    try:
        from rliable import library, metrics
    except ImportError as e:
        raise ValueError(f"flockenv benchmark needs rliable: {BENCH_HINT} ({e})") from None
    return library, metrics


def _estimates(scores: dict, func, reps: int = REPS):
    """rliable's interval estimates, the same for the same scores: rliable 1.2's stratified
    bootstrap draws its resamples from NumPy's global generator (not from the
    ``random_state`` it is given), so that is seeded for the call and restored after it."""
    library, _ = rliable_modules()
    saved = np.random.get_state()
    try:
        np.random.seed(BOOTSTRAP_SEED)
        with warnings.catch_warnings():
            # arch < 8 (which rliable 1.2 needs) warns that random_state will go
            warnings.filterwarnings("ignore", category=FutureWarning, module=r"arch(\.|$)")
            return library.get_interval_estimates(
                scores, func, reps=reps, confidence_interval_size=CONFIDENCE,
                random_state=np.random.RandomState(BOOTSTRAP_SEED))
    finally:
        np.random.set_state(saved)


def mean_intervals(table: np.ndarray, reps: int = REPS) -> list[tuple[float, float, float]]:
    """``(mean, lo, hi)`` of each column of ``table`` (n seeds, k scores): the mean over
    seeds and its bootstrap CI."""
    x = np.asarray(table, dtype=float)
    if x.ndim != 2 or len(x) < 1:
        raise ValueError(f"table must be (seeds, scores) with at least one seed (got {x.shape})")
    point, ci = _estimates({"x": x}, lambda s: s.mean(axis=0), reps)
    return [(float(m), float(lo), float(hi)) for m, lo, hi in zip(point["x"], *ci["x"])]


def iqm_interval(scores: dict, reps: int = REPS) -> dict:
    """``{key: (iqm, lo, hi)}`` for ``scores`` ``{key: (n seeds, conditions)}``: rliable's
    interquartile mean over every (seed, condition) and its stratified-bootstrap CI."""
    _, metrics = rliable_modules()
    point, ci = _estimates(scores, lambda s: np.array([metrics.aggregate_iqm(s)]), reps)
    return {k: (float(point[k][0]), float(ci[k][0][0]), float(ci[k][1][0])) for k in scores}


def mean_interval(scores: dict, reps: int = REPS) -> dict:
    """``{key: (mean, lo, hi)}`` for ``scores`` ``{key: (n seeds, conditions)}``: the mean
    over every (seed, condition) (with as many seeds in each, the mean of the conditions'
    means) and its stratified-bootstrap CI (rliable's ``aggregate_mean``)."""
    _, metrics = rliable_modules()
    point, ci = _estimates(scores, lambda s: np.array([metrics.aggregate_mean(s)]), reps)
    return {k: (float(point[k][0]), float(ci[k][0][0]), float(ci[k][1][0])) for k in scores}


def performance_profile(scores: dict, taus, reps: int = REPS) -> dict:
    """``{key: (fraction, lo, hi)}``, arrays over ``taus``: rliable's score distribution
    (the fraction of (seed, condition) runs scoring above each tau, its performance
    profile) and its CI, for ``scores`` ``{key: (n seeds, conditions)}``."""
    library, _ = rliable_modules()
    taus = np.asarray(taus, dtype=float)
    point, ci = _estimates(scores, lambda s: library.score_distributions(s, taus), reps)
    return {k: (point[k], ci[k][0], ci[k][1]) for k in scores}
