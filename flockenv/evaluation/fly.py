"""One cell of an evaluation: a policy flies every seed of a condition in one batch.

The flights are :func:`flockenv.rollout.rollout`'s (episode 0 of each root seed), so every
policy meets the same starts, GPS errors, radio and noise.
What is kept of each episode is its scores (suite v1's :data:`SCORES`, or the whole-task
scores of :mod:`flockenv.scoring` for a suite that scores the task), from the true states, the
commands it was given (r0 and v_flock, drawn per episode where the condition draws them)
and the flock's final heading in the world frame (for the shared-route control).
"""

from __future__ import annotations

import numpy as np

from flockenv.config import FlockConfig
from flockenv.rollout import rollout

__all__ = ["SCORES", "fly", "resultant"]

#: Per-episode scores: key -> (heading, unit, the direction that is better: +1 up, -1 down,
#: 0 neither).
SCORES = {
    "phi": ("Φ", "", +1),
    "phi_local": ("local Φ", "", +1),
    "collisions": ("collisions", "/copter-min", -1),
    "collision_time": ("in collision", "pair-s", -1),
    "nn_rel": ("nn / r0", "", 0),
    "nn_rel_std": ("nn spread / r0", "", -1),
    "outside": ("outside", "", -1),
    "largest_cluster": ("largest cluster", "", +1),
}


def fly(config: FlockConfig, policy, seeds, progress=None, scores: str = "v1") -> dict:
    """Fly ``policy`` (``act_batch((M, obs_dim)) -> (M, dim)``, optionally ``reset(seeds)``)
    for one episode per seed, all in one batch (:func:`flockenv.rollout.rollout`);
    ``progress(copter_steps)`` is called after every step.  Returns per-seed lists: every
    :data:`SCORES` key (``scores="v1"``) or every whole-task score the condition has
    (``scores="task"``, :func:`flockenv.scoring.applicable`, with the 2018 fitness's parts),
    ``r0`` and ``v_flock`` (the episode's commands), ``heading`` (the unit vector of the
    flock's mean velocity at the end, world frame; 0 for a flock at rest) and the
    episode summaries (``summary``)."""
    if scores not in ("v1", "task"):
        raise ValueError(f"scores must be 'v1' or 'task' (got {scores!r})")
    copters = len(seeds) * config.n_agents
    flown = rollout(config, policy, seeds, scores=scores == "task",
                    progress=None if progress is None else lambda _: progress(copters))
    mean_vel = flown.end_velocity
    norm = np.linalg.norm(mean_vel, axis=1, keepdims=True)
    heading = np.where(norm > 0, mean_vel / np.where(norm > 0, norm, 1.0), 0.0)
    scored = _v1_scores(flown) if scores == "v1" else flown.scores
    out = {k: [float(x) for x in v] for k, v in scored.items()}
    out.update(r0=[float(x) for x in flown.r0], v_flock=[float(x) for x in flown.v_flock],
               heading=heading.tolist(), summary=flown.summaries)
    return out


def _v1_scores(flown) -> dict:
    """Suite v1's :data:`SCORES` of a :class:`~flockenv.rollout.Rollout`: the episode
    summaries', and the nearest-neighbour distance relative to each step's commanded r0
    (summed step by step, in the order the steps were flown)."""
    task, summaries, m = flown.config.task, flown.summaries, flown.metrics
    nn_rel, nn_rel_std = np.zeros(len(summaries)), np.zeros(len(summaries))
    for k in range(len(flown.times)):
        r0 = task.r0_now(m["time"][k], flown.r0)
        nn_rel += m["nn_mean"][k] / r0
        nn_rel_std += m["nn_std"][k] / r0
    steps = np.array([s["steps"] for s in summaries], dtype=float)
    minutes = flown.config.n_agents * np.array([s["seconds"] for s in summaries]) / 60.0
    out = {
        "phi": [s["phi_mean"] for s in summaries],
        "phi_local": [s["phi_local_mean"] for s in summaries],
        "collisions": list(np.array([s["collision_events"] for s in summaries]) / minutes),
        "collision_time": [s["collision_time"] for s in summaries],
        "nn_rel": list(nn_rel / steps),
        "nn_rel_std": list(nn_rel_std / steps),
        "outside": [s["outside_fraction"] for s in summaries],
        "largest_cluster": [s["largest_cluster_fraction"] for s in summaries],
    }
    assert set(out) == set(SCORES)
    return out


def resultant(headings) -> float:
    """Length of the mean of the unit vectors ``headings`` (n, D): 1 when every episode
    ends with the same heading; about sqrt(pi / 4n) for n independent uniform headings."""
    h = np.asarray(headings, dtype=float)
    return float(np.linalg.norm(h.mean(0))) if len(h) else 0.0
