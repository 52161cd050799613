"""Evaluate, compare and sweep policies on identical seeds.

Every policy flies the same episodes: episode ``e`` uses seed ``seed + e`` for the
start, the GPS errors, the radio and the noise (none of which depend on the
actions), so differences between policies are differences of control.  Results
are means over the episodes with 95 % confidence intervals, the bootstrap of
:mod:`flockenv.evaluation.stats` (every interval the project prints is drawn there).  :func:`evaluate`
and :func:`compare` report the episode summaries (:data:`METRICS`) and the whole-task
scores of :mod:`flockenv.scoring` (``scores``: every score the scenario has, the 2018
fitness and its parts), both from the same flights.
"""

from __future__ import annotations

import itertools
import time

import numpy as np

from flockenv.config import FlockConfig
from flockenv.evaluation import stats
from flockenv.provenance import versions
from flockenv.rollout import rollout
from flockenv.config import make_config
from flockenv.scoring import SCORE_KEYS, SCORES
from flockenv.training.policy import load_policy, policy_label

__all__ = ["METRICS", "evaluate", "compare", "sweep", "format_table", "format_scores_table",
           "interval", "errors"]

#: Episode metrics reported, with their table headings.
METRICS = {
    "phi_mean": "Φ",
    "collision_events": "collisions",
    "collision_ratio": "collision ratio",
    "mean_speed": "speed (m/s)",
    "nn_mean": "nn dist (m)",
    "nn_std": "nn std (m)",
    "outside_fraction": "outside",
    "return_mean": "return",
}


def interval(entry: dict) -> str:
    """An interval entry (``{"mean", "lo", "hi"}``) as ``mean [lo, hi]``, to the digits
    its magnitude needs (three below 10, one above)."""
    digits = 3 if abs(entry["mean"]) < 10 else 1
    return f"{entry['mean']:.{digits}f} [{entry['lo']:.{digits}f}, {entry['hi']:.{digits}f}]"


def errors(entries: list[dict]) -> tuple[np.ndarray, np.ndarray]:
    """Means and (2, n) distances below and above them to the interval's ends (what
    matplotlib's ``yerr`` takes) of interval entries."""
    mean = np.array([e["mean"] for e in entries])
    return mean, np.array([mean - [e["lo"] for e in entries], [e["hi"] for e in entries] - mean])


def episode_summaries(policy: str, config: FlockConfig, seeds, policy_seed: int = 0,
                      trust: bool = False) -> list[dict]:
    """The episode summary of ``policy`` on each seed (one episode per seed); a random
    policy is seeded with ``policy_seed``; ``trust``: see :func:`load_policy`."""
    return rollout(config, load_policy(policy, config, seed=policy_seed, trust=trust),
                   list(seeds)).summaries


def _intervals(per_episode: dict) -> dict:
    """Key -> {"mean", "lo", "hi"} of each list of per-episode values: the mean over the
    episodes and its 95 % CI (:func:`flockenv.evaluation.stats.mean_intervals`), each
    drawn on its own, so the same values always have the same interval."""
    return {k: dict(zip(("mean", "lo", "hi"),
                        stats.mean_intervals(np.asarray(v, dtype=float)[:, None])[0]))
            for k, v in per_episode.items()}


def _with_intervals(policy: str, summaries: list[dict], seed: int, wall: float,
                    scores: dict | None = None) -> dict:
    per_episode = {k: [s[k] for s in summaries] for k in METRICS}
    out = {
        "policy": policy_label(policy), "spec": policy, "episodes": len(summaries), "seed": seed,
        "wall_seconds": wall,
        "metrics": _intervals(per_episode),
        "per_episode": per_episode,
    }
    if scores is not None:   # in the order of SCORES, then the fitness's parts
        order = {k: i for i, k in enumerate(SCORE_KEYS)}
        per_score = {k: [float(x) for x in scores[k]]
                     for k in sorted(scores, key=lambda k: order.get(k, len(order)))}
        out.update(scores=_intervals(per_score), per_episode_scores=per_score)
    return out


def evaluate(policy: str, config: FlockConfig, episodes: int = 10, seed: int = 0,
             trust: bool = False) -> dict:
    """Fly ``episodes`` episodes of ``policy`` on seeds ``seed ...``: the episode
    summaries (``metrics``, ``per_episode``) and the whole-task scores (``scores``, ``per_episode_scores``:
    :class:`~flockenv.scoring.FlightScores` of the same flights), each a mean with its
    95 % CI."""
    if episodes < 1:
        raise ValueError(f"episodes must be >= 1 (got {episodes})")
    t0 = time.perf_counter()
    flown = rollout(config, load_policy(policy, config, seed=seed, trust=trust),
                    list(range(seed, seed + episodes)), scores=True)
    return _with_intervals(policy, flown.summaries, seed, time.perf_counter() - t0,
                           scores=flown.scores)


def _evaluate_cell(cell) -> dict:
    """One policy of a comparison: (policy, config, episodes, seed, trust) -> its result."""
    return evaluate(*cell)


def compare(policies, config: FlockConfig, episodes: int = 10, seed: int = 0,
            trust: bool = False, backend: str = "local", address: str | None = None,
            progress: bool = False) -> dict:
    """:func:`evaluate` each policy on the same seeds, each policy one cell of the
    executor (:func:`flockenv.evaluation.executor.run_cells`: here, or a Ray task each
    with ``backend="ray"``; the numbers are the same)."""
    from flockenv.evaluation.executor import run_cells

    if episodes < 1:
        raise ValueError(f"episodes must be >= 1 (got {episodes})")
    cells = [(p, config, episodes, seed, trust) for p in policies]
    results = run_cells(_evaluate_cell, cells, backend, address, desc="compare",
                        progress=progress)
    return {"scenario": config.scenario, "config": config.to_dict(), "episodes": episodes,
            "seed": seed, "versions": versions(), "results": results}


def _sweep_cell(cell) -> list[dict]:
    """One cell of a sweep: (scenario, overrides, policy, seeds, base seed[, trust]) -> summaries."""
    scenario, overrides, policy, seeds, base, *trust = cell
    return episode_summaries(policy, make_config(scenario, **overrides), seeds, base, any(trust))


def sweep(policies, scenario: str, grid: dict, episodes: int = 5, seed: int = 0,
          overrides: dict | None = None, progress: bool = True, backend: str = "local",
          address: str | None = None, trust: bool = False) -> dict:
    """Each policy at every point of ``grid`` ({param: [values]}, one or two params).

    With ``backend="ray"`` every (point, policy, seed) cell is one Ray task (see
    :mod:`flockenv.evaluation.executor`); locally a (point, policy) flies all its seeds in one
    batch.  Both give identical numbers: every episode depends only on its seed.
    """
    from flockenv.evaluation.executor import run_cells

    if not 1 <= len(grid) <= 2:
        raise ValueError(f"a sweep takes one or two parameters (got {list(grid)})")
    if episodes < 1:
        raise ValueError(f"episodes must be >= 1 (got {episodes})")
    names = list(grid)
    seeds = list(range(seed, seed + episodes))
    chunks = [[s] for s in seeds] if backend == "ray" else [seeds]
    settings = [dict(zip(names, point)) for point in itertools.product(*(grid[n] for n in names))]
    configs = [make_config(scenario, **{**(overrides or {}), **s}) for s in settings]  # validate first
    cells = [(scenario, {**(overrides or {}), **s}, p, c, seed, trust) for s in settings for p in policies
             for c in chunks]
    t0 = time.perf_counter()
    done = iter(run_cells(_sweep_cell, cells, backend, address, desc="sweep", progress=progress))
    rows = []
    for setting, config in zip(settings, configs):
        for p in policies:
            summaries = [s for _ in chunks for s in next(done)]
            r = _with_intervals(p, summaries, seed, 0.0)
            rows.append({**setting, "policy": r["policy"], "metrics": r["metrics"],
                         "per_episode": r["per_episode"], "config": config.to_dict()})
    return {"scenario": scenario, "grid": {n: list(grid[n]) for n in names}, "episodes": episodes,
            "seed": seed, "overrides": overrides or {}, "backend": backend,
            "wall_seconds": time.perf_counter() - t0, "versions": versions(), "rows": rows}


def format_table(results: list[dict], keys=tuple(METRICS)) -> str:
    """Markdown table: one row per result, 'mean [lo, hi]' per metric."""
    head = "| policy | " + " | ".join(METRICS[k] for k in keys) + " |"
    rule = "|---|" + "---|" * len(keys)
    lines = [head, rule]
    for r in results:
        cells = [interval(r["metrics"][k]) for k in keys]
        lines.append(f"| {r['policy']} | " + " | ".join(cells) + " |")
    return "\n".join(lines)


def format_scores_table(results: list[dict]) -> str:
    """Markdown table of the whole-task scores (:data:`flockenv.scoring.SCORES` that the
    results hold, in that order): one row per result, 'mean [lo, hi]' per score; empty
    when no result holds scores."""
    held = [r for r in results if "scores" in r]
    if not held:
        return ""
    shown = [s for s in SCORES if all(s.key in r["scores"] for r in held)]
    head = "| policy | " + " | ".join(s.heading + (f" ({s.unit})" if s.unit else "")
                                     for s in shown) + " |"
    lines = [head, "|---|" + "---|" * len(shown)]
    for r in held:
        cells = [interval(r["scores"][s.key]) for s in shown]
        lines.append(f"| {r['policy']} | " + " | ".join(cells) + " |")
    return "\n".join(lines)
