"""Evaluate, compare and sweep policies on identical seeds.

Every policy flies the same episodes: episode ``e`` uses seed ``seed + e`` for the
start, the GPS errors, the radio and the noise (none of which depend on the
actions), so differences between policies are differences of control.  Results
are means with 95 % confidence intervals (Student's t over episodes).
"""

from __future__ import annotations

import itertools
import time

import numpy as np

from flockenv.config import FlockConfig
from flockenv.provenance import versions
from flockenv.rollout import rollout
from flockenv.scenarios import make_config
from training.policy import load_policy, policy_label

__all__ = ["METRICS", "evaluate", "compare", "sweep", "format_table"]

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


def confidence(values) -> tuple[float, float]:
    """Mean and half-width of its 95 % t confidence interval."""
    from scipy import stats

    x = np.asarray(values, dtype=float)
    if x.size < 2:
        return float(x.mean()), 0.0
    half = stats.t.ppf(0.975, x.size - 1) * x.std(ddof=1) / np.sqrt(x.size)
    return float(x.mean()), float(half)


def evaluate(policy: str, config: FlockConfig, episodes: int = 10, seed: int = 0) -> dict:
    """Fly ``episodes`` episodes of ``policy`` on seeds ``seed ...``; metrics with CIs."""
    if episodes < 1:
        raise ValueError(f"episodes must be >= 1 (got {episodes})")
    pol = load_policy(policy, config, seed=seed)
    t0 = time.perf_counter()
    res = rollout(config, pol, range(seed, seed + episodes))
    per_episode = {k: [s[k] for s in res.summaries] for k in METRICS}
    return {
        "policy": policy_label(policy), "spec": policy, "episodes": episodes, "seed": seed,
        "wall_seconds": time.perf_counter() - t0,
        "metrics": {k: dict(zip(("mean", "ci95"), confidence(v))) for k, v in per_episode.items()},
        "per_episode": per_episode,
    }


def compare(policies, config: FlockConfig, episodes: int = 10, seed: int = 0) -> dict:
    """:func:`evaluate` each policy on the same seeds."""
    results = [evaluate(p, config, episodes, seed) for p in policies]
    return {"scenario": config.scenario, "config": config.to_dict(), "episodes": episodes,
            "seed": seed, "versions": versions(), "results": results}


def sweep(policies, scenario: str, grid: dict, episodes: int = 5, seed: int = 0,
          overrides: dict | None = None, progress: bool = True) -> dict:
    """Each policy at every point of ``grid`` ({param: [values]}, one or two params)."""
    from tqdm import tqdm

    if not 1 <= len(grid) <= 2:
        raise ValueError(f"a sweep takes one or two parameters (got {list(grid)})")
    names = list(grid)
    points = list(itertools.product(*(grid[n] for n in names)))
    rows = []
    with tqdm(total=len(points) * len(policies), desc="sweep", disable=not progress,
              mininterval=1.0) as bar:
        for point in points:
            setting = dict(zip(names, point))
            config = make_config(scenario, **{**(overrides or {}), **setting})
            for p in policies:
                r = evaluate(p, config, episodes, seed)
                rows.append({**setting, "policy": r["policy"], "metrics": r["metrics"],
                             "config": config.to_dict()})
                bar.update(1)
    return {"scenario": scenario, "grid": {n: list(grid[n]) for n in names}, "episodes": episodes,
            "seed": seed, "overrides": overrides or {}, "versions": versions(), "rows": rows}


def format_table(results: list[dict], keys=tuple(METRICS)) -> str:
    """Markdown table: one row per result, 'mean ± ci' per metric."""
    head = "| policy | " + " | ".join(METRICS[k] for k in keys) + " |"
    rule = "|---|" + "---|" * len(keys)
    lines = [head, rule]
    for r in results:
        cells = []
        for k in keys:
            m = r["metrics"][k]
            digits = 1 if k in ("collision_events", "nn_mean", "nn_std", "return_mean") else 3
            cells.append(f"{m['mean']:.{digits}f} ± {m['ci95']:.{digits}f}")
        lines.append(f"| {r['policy']} | " + " | ".join(cells) + " |")
    return "\n".join(lines)
