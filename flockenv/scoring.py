"""Whole-task scores of flights, from the true states: what benchmark v2, ``flockenv
evaluate`` and the tuner read.

:class:`FlightScores` follows the flocks of a :class:`~flockenv.engine.BatchedFlock`
step by step and turns the per-step scores of :mod:`flockenv.metrics` into one number per
flock and score (:data:`SCORES`); every definition is the one in :mod:`flockenv.metrics`.

- Order Φ (eq. 10) and collisions come from the simulator's own step table, every step.
- Every other score is sampled once per :data:`SAMPLE_SECONDS` of flight (the last step of
  each second; a shorter flight at its last step) and averaged over the samples: the whole flight for order, speed, arena and
  cohesion, the last three quarters for a task's error (the first quarter is the approach
  to the target or the formation).
- Clusters and disconnected copters use the radio's range (``comm_range``): two copters
  that could hear each other are linked.

A score applies to a flight only where its task has it (:func:`applicable`): speed where
a speed is commanded (``v_flock`` > 0 or drawn), the arena where there are walls or
obstacles, the target distance where the flock tracks a target or a leader, the formation
errors where a formation is commanded.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from flockenv import metrics

__all__ = ["Score", "SCORES", "SCORE_KEYS", "SCORE", "SAMPLE_SECONDS", "SPEED_TOLERANCE",
           "TASK_SETTLE_FRACTION", "applicable", "deciding", "self_propelled",
           "commanded_speed", "FlightScores"]

#: Seconds of flight between two samples of the sampled scores.
SAMPLE_SECONDS = 1.0
#: The share of copter-time at the commanded speed counts copters within this relative
#: tolerance of it.
SPEED_TOLERANCE = 0.1
#: A task's errors are averaged after this share of the flight (the approach).
TASK_SETTLE_FRACTION = 0.25


@dataclass(frozen=True)
class Score:
    """One score: ``key`` in results, ``heading`` and ``unit`` on the scorecard, ``better``
    (+1: higher is better, -1: lower is better, 0: neither, shown only), ``tolerance`` (a difference smaller than
    this, in the score's unit, is no difference: the win rule's practical tolerance),
    ``decides`` (whether the win rule reads it, where it applies) and what it is."""

    key: str
    heading: str
    unit: str
    better: int
    tolerance: float
    decides: bool
    doc: str


SCORES = (
    Score("phi", "Φ", "", +1, 0.02, True,
          "order: eq. 10, the mean cosine of the velocity pairs, time mean over every step "
          "(not decisive in a rotating ring, where rotation lowers it by design)"),
    Score("phi_cluster", "Φ in clusters", "", +1, 0.02, False,
          "order within clusters (the 2018 study's correlation), time mean"),
    Score("speed_ratio", "speed / command", "", 0, 0.0, False,
          "mean speed over the commanded v_flock, time mean (1 at the command; neither way "
          "is better: the speed error decides)"),
    Score("speed_error", "speed error", "", -1, 0.02, True,
          "the distance of speed / command from 1: how far the flock's mean speed is from "
          "the command (a 2 % difference is within the tolerance)"),
    Score("at_speed", "at speed", "", +1, 0.05, False,
          f"share of copter-time within ±{SPEED_TOLERANCE:.0%} of the commanded speed"),
    Score("collisions", "collisions", "/copter-min", -1, 0.0, True,
          "collision events per copter-minute, every step"),
    Score("outside", "outside", "", -1, 0.01, True,
          "share of copter-time outside the flight area (beyond a wall or inside an obstacle)"),
    Score("outside_distance", "distance outside", "m", -1, 0.1, False,
          "distance outside the flight area, mean over copter-time (0 inside)"),
    Score("disconnected", "disconnected", "", -1, 0.02, False,
          "share of copter-time with no other copter within radio range"),
    Score("largest_cluster", "largest cluster", "", +1, 0.02, True,
          "the largest cluster's share of the flock, time mean"),
    Score("target_distance", "to target", "m", -1, 1.0, True,
          "distance of the flock's centre from the target (or leader), mean over the last "
          "three quarters of the flight"),
    Score("nn_error", "nn error / r0", "", -1, 0.02, True,
          "formation: the absolute difference of the mean closest-neighbour distance from r0, "
          "over r0 (Fig. 6's measure), last three quarters"),
    Score("nn_spread", "nn spread / r0", "", -1, 0.02, True,
          "formation: std of the closest-neighbour distances / r0 (Fig. 6's stability "
          "measure), last three quarters"),
    Score("ring_error", "ring radius error", "m", -1, 0.5, True,
          "ring: rms of the distance from the flock's centre minus the ring's radius "
          "r0 / (2 sin(π / N)), last three quarters"),
    Score("line_error", "line error", "m", -1, 0.5, True,
          "line: rms distance of the copters from their best-fit line, last three quarters"),
    Score("fitness", "2018 fitness", "", +1, 0.02, False,
          "the total fitness of Vásárhelyi et al. 2018 (the product of six parts, "
          "flockenv.metrics.fitness_2018) of the flight's time means; ranks the references"),
)
SCORE_KEYS = tuple(s.key for s in SCORES)
#: key -> :class:`Score`
SCORE = {s.key: s for s in SCORES}


def self_propelled(config) -> bool:
    """Whether the flock is commanded a speed of its own (``v_flock`` > 0 or drawn)."""
    return config.task.v_flock_range is not None or config.task.v_flock > 0


def commanded_speed(config, v_flock):
    """The speed the task asks for, per flock (B,): the episode's ``v_flock`` where the
    flock is self-propelled, the target's speed where it follows a moving target, else
    None (hovering at a point)."""
    if self_propelled(config):
        return np.asarray(v_flock, dtype=float)
    if config.target.target_kind in ("path", "leader"):
        return np.full(len(v_flock), float(config.target.target_speed))
    return None


def applicable(config) -> tuple:
    """The keys of the scores a flight of ``config`` has, in :data:`SCORES` order."""
    keys = {"phi", "phi_cluster", "collisions", "disconnected", "largest_cluster", "fitness"}
    if self_propelled(config):
        keys |= {"speed_ratio", "speed_error", "at_speed"}
    a = config.arena
    if a.arena_shape != "none" or a.obstacle_circles or a.obstacle_polygons:
        keys |= {"outside", "outside_distance"}
    if config.target.target_kind in ("path", "leader", "point"):
        keys.add("target_distance")
    formation = config.task.formation
    if formation != "none":
        keys |= {"nn_error", "nn_spread"}
        if formation == "ring":
            keys.add("ring_error")
        if formation == "line":
            keys.add("line_error")
    return tuple(k for k in SCORE_KEYS if k in keys)


def deciding(config) -> tuple:
    """The keys of the scores the win rule reads for ``config``: the applicable deciding
    scores, less Φ in a rotating ring."""
    out = [k for k in applicable(config) if SCORE[k].decides]
    if config.task.formation == "ring" and config.task.v_rot > 0:
        out.remove("phi")
    return tuple(out)


class FlightScores:
    """The scores of the ``B`` flocks of ``core`` (a :class:`~flockenv.engine.BatchedFlock`
    just reset): call :meth:`add` with every step's :class:`~flockenv.engine.Transition`,
    then :meth:`result`."""

    def __init__(self, core):
        cfg = self.cfg = core.cfg
        self.core = core
        self.keys = applicable(cfg)
        self.B, self.N = core.B, core.N
        dt = cfg.physics.dt_decision
        self.every = max(1, int(round(SAMPLE_SECONDS / dt)))
        self.settle = TASK_SETTLE_FRACTION * cfg.n_steps * dt
        self.r0 = core.episode.r0.copy()
        self.v_flock = core.episode.v_flock.copy()
        self.speed = commanded_speed(cfg, self.v_flock)
        self.steps = 0
        self.phi = np.zeros(self.B)
        self.collisions = np.zeros(self.B)
        self.copter_steps = np.zeros(self.B)
        self.sums: dict[str, np.ndarray] = {}
        self.samples = np.zeros(self.B)
        self.task_samples = np.zeros(self.B)

    def add(self, transition) -> None:
        m = transition.metrics
        self.steps += 1
        self.phi += m["phi"]
        self.collisions += m["collisions"]
        self.copter_steps += m["n_alive"]
        last = self.steps == self.cfg.n_steps and not self.samples.any()
        if self.steps % self.every == 0 or last:   # (a flight shorter than the interval: its end)
            self._sample(m["time"])

    def _add(self, key, value, weight=None):
        value = np.asarray(value, dtype=float) if weight is None else np.asarray(value) * weight
        self.sums[key] = self.sums.get(key, 0.0) + value

    def _sample(self, time) -> None:
        core, cfg, N = self.core, self.cfg, self.N
        st = core.state
        x, v, alive = st.pos[:, :N], st.vel[:, :N], st.alive[:, :N]
        dist = metrics.pair_distances(x)
        radius = cfg.radio.comm_range
        self.samples += 1
        linked = metrics.clusters(x, radius, mask=alive, dist=dist)   # shared by the two below
        self._add("phi_cluster", metrics.cluster_velocity_correlation(x, v, radius, mask=alive,
                                                                      components=linked))
        n_disc, disc_share, largest, smallest = metrics.cohesion_scores(x, radius, mask=alive,
                                                                        components=linked)
        self._add("disconnected", disc_share)
        self._add("disconnected_n", n_disc)
        self._add("largest_cluster", largest)
        self._add("smallest_cluster", smallest)
        self._add("collision_ratio", metrics.collision_ratio(x, cfg.r_collision, mask=alive,
                                                             dist=dist))
        self._add("mean_speed", metrics.mean_speed(v, mask=alive))
        if "speed_ratio" in self.keys:
            self._add("speed_ratio", metrics.speed_ratio(v, self.v_flock, mask=alive))
            self._add("at_speed", metrics.speed_within_tolerance(v, self.v_flock, SPEED_TOLERANCE,
                                                                 mask=alive))
        share, mean_out, mean_out_outside = metrics.arena_scores(x, core.area, mask=alive)
        self._add("outside", share)
        self._add("outside_distance", mean_out)
        self._add("wall_distance", mean_out_outside)
        settled = np.asarray(time) >= self.settle - 1e-9
        if not settled.any():
            return
        w = settled.astype(float)
        self.task_samples += w
        if "target_distance" in self.keys:
            target = core.target.state(st)[0]
            self._add("target_distance", metrics.target_distance(x, target, mask=alive), w)
        if "nn_error" in self.keys:
            r0 = cfg.task.r0_now(time, self.r0)
            err, std = metrics.neighbor_distance_error(x, r0, mask=alive, dist=dist)
            self._add("nn_error", np.abs(err) / r0, w)
            self._add("nn_spread", std / r0, w)
            if "ring_error" in self.keys:
                radius_ring = metrics.ring_formation_radius(r0, cfg.n_agents)
                self._add("ring_error", metrics.ring_radius_error(x, radius_ring, mask=alive)[1], w)
            if "line_error" in self.keys:
                self._add("line_error", metrics.line_straightness(x, mask=alive), w)

    def result(self) -> dict[str, np.ndarray]:
        """Score key -> (B,) for every applicable key, and the six parts of the 2018
        fitness (``fitness_<part>``)."""
        if self.steps == 0:
            raise ValueError("FlightScores.result: no step was added")
        samples = np.maximum(self.samples, 1)
        task_samples = np.maximum(self.task_samples, 1)
        mean = {k: np.asarray(s) / samples for k, s in self.sums.items()}
        for k in ("target_distance", "nn_error", "nn_spread", "ring_error", "line_error"):
            if k in self.sums:
                mean[k] = np.asarray(self.sums[k]) / task_samples
        minutes = self.copter_steps * self.cfg.physics.dt_decision / 60.0
        out = {"phi": self.phi / self.steps,
               "collisions": self.collisions / np.maximum(minutes, 1e-12)}
        if "speed_ratio" in self.keys:
            out["speed_error"] = np.abs(mean["speed_ratio"] - 1.0)
        for k in self.keys:
            if k not in out and k != "fitness":
                out[k] = mean[k]
        speed = self.speed
        if speed is None:   # no speed is asked for: the speed part is 1
            flying, command = np.ones(self.B), np.ones(self.B)
        else:
            flying, command = mean["mean_speed"], np.maximum(speed, 1e-9)
        fit = metrics.fitness_2018(
            speed=flying, collision_ratio=mean["collision_ratio"],
            wall_distance=mean["wall_distance"],
            correlation=np.clip(mean["phi_cluster"], -1.0, 1.0),
            disconnected=mean["disconnected_n"], smallest_cluster=mean["smallest_cluster"],
            v_flock=command, n_agents=self.cfg.n_agents)
        out["fitness"] = fit.total
        for part, value in fit._asdict().items():
            if part != "total":
                out[f"fitness_{part}"] = value
        return {k: np.asarray(v, dtype=float) for k, v in out.items()}


# the sanity of the table
assert len(set(SCORE_KEYS)) == len(SCORE_KEYS)
assert all(s.better in (-1, 0, 1) and (s.better or not s.decides) and s.tolerance >= 0
           and math.isfinite(s.tolerance) for s in SCORES)
