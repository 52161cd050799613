"""The batched environment logic shared by every interface.

:class:`BatchedFlock` turns the simulator into an RL environment for ``B`` flocks at
once: actions in, observations, rewards, per-step metrics and episode summaries
out, all as arrays with a leading batch dimension.  The PettingZoo env is a batch
of one; the vectorised env for stable-baselines3 is a batch of many.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from flockenv import metrics
from flockenv.config import FlockConfig
from flockenv.observation import obs_layout, observe
from flockenv.rewards import REWARD_TERMS, reward_terms
from flockenv.sim.core import PAIR_METRICS, Simulator, StepData

__all__ = ["BatchedFlock", "Transition", "STEP_METRICS", "SUMMARY_METRICS"]

#: Flock metrics reported at every step (true states).
STEP_METRICS = ("time", "n_alive", "phi", "phi_local", "collisions", "in_collision", "collision_time",
                "agents_in_collision", "nn_mean", "nn_std", "n_outside", "max_outside",
                "n_clusters", "largest_cluster", "mean_speed")

#: Episode summary reported at the last step.
SUMMARY_METRICS = ("steps", "seconds", "phi_mean", "phi_local_mean", "collision_events",
                   "collision_time", "collision_ratio", "nn_mean", "nn_std", "mean_speed",
                   "outside_fraction", "max_outside_distance", "largest_cluster_fraction",
                   "return_mean")


@dataclass
class Transition:
    obs: np.ndarray            # (B, N, obs_dim) float32
    reward: np.ndarray         # (B, N) float64
    terms: dict                # term -> (B, N)
    metrics: dict              # name -> (B,)
    agent_collisions: np.ndarray  # (B, N) int: copters each agent touched in the step
    truncated: np.ndarray      # (B,) bool: the episode reached max_seconds
    terminated: np.ndarray     # (B, N) bool: the agent was lost in this step (faults)
    alive: np.ndarray          # (B, N) bool: the agent is still flying


def step_metrics(sim: Simulator, st, data: StepData, exits: tuple) -> dict[str, np.ndarray]:
    """Flock metrics of one step, each (B,), from the true states.

    ``exits`` is :func:`metrics.arena_exits` of the agents' true positions.  Lost
    copters (faults) are left out of every metric.  The pairwise ones come from the
    simulator's pair pass (held to the :mod:`flockenv.metrics` definitions by the tests).
    """
    N = sim.N
    m = {"time": sim.time(st).astype(float), "n_alive": st.alive[:, :N].sum(-1)}
    m.update(zip(PAIR_METRICS, data.flock.T))
    m["n_clusters"] = m["n_clusters"].astype(np.int64)
    m["largest_cluster"] = m["largest_cluster"].astype(np.int64)
    m.update({
        "collisions": data.events,
        "in_collision": st.colliding.sum(-1) // 2,
        "collision_time": data.pair_time * sim.cfg.physics.dt_decision,
        "agents_in_collision": (data.touched[:, :N] > 0).sum(-1),
        "n_outside": exits[0],
        "max_outside": exits[1],
    })
    return {k: m[k] for k in STEP_METRICS}


def alive_mask(st, n_agents: int):
    """(B, N) mask of the agents still flying, or None when all are (the fast path)."""
    alive = st.alive[:, :n_agents]
    return None if alive.all() else alive


class EpisodeStats:
    """Running sums of the step metrics of each flock, turned into episode summaries."""

    _MEANS = {"phi_mean": "phi", "phi_local_mean": "phi_local", "nn_mean": "nn_mean",
              "nn_std": "nn_std", "mean_speed": "mean_speed"}

    def __init__(self, batch_size: int, n_agents: int):
        self.N = n_agents
        self.sums = {k: np.zeros(batch_size) for k in SUMMARY_METRICS}

    def reset(self, idx) -> None:
        for a in self.sums.values():
            a[idx] = 0.0

    def add(self, m: dict, reward: np.ndarray, dt: float) -> None:
        s = self.sums
        s["steps"] += 1
        s["seconds"] += dt
        for k, src in self._MEANS.items():
            s[k] += m[src]
        s["collision_events"] += m["collisions"]
        s["collision_time"] += m["collision_time"]
        n = np.maximum(m["n_alive"], 1)
        s["collision_ratio"] += m["agents_in_collision"] / n
        s["outside_fraction"] += m["n_outside"] / n
        s["max_outside_distance"] = np.maximum(s["max_outside_distance"], m["max_outside"])
        s["largest_cluster_fraction"] += m["largest_cluster"] / n
        s["return_mean"] += reward.sum(-1) / n

    def summary(self, b: int) -> dict[str, float]:
        """The episode summary of flock ``b`` (time means of the step metrics)."""
        s = {k: float(a[b]) for k, a in self.sums.items()}
        n = max(s["steps"], 1.0)
        for k in ("phi_mean", "phi_local_mean", "nn_mean", "nn_std", "mean_speed",
                  "collision_ratio", "outside_fraction", "largest_cluster_fraction"):
            s[k] /= n
        s["steps"] = int(s["steps"])
        s["collision_events"] = int(s["collision_events"])
        return s


class BatchedFlock:
    """``B`` flocks of one configuration stepped together.

    Actions are shaped (B, N, D): desired velocities divided by ``v_max``, clipped
    to norm 1.  ``reset`` and ``reset_flocks`` take one seed per flock.
    """

    def __init__(self, config: FlockConfig, batch_size: int = 1):
        self.cfg = config
        self.sim = Simulator(config, batch_size)
        self.B, self.N, self.D = self.sim.B, self.sim.N, self.sim.D
        self.layout = obs_layout(config)
        self.obs_dim = next(reversed(self.layout.values())).stop
        self.state = None
        self.steps = np.zeros(self.B, dtype=np.int64)
        self.stats = EpisodeStats(self.B, self.N)

    def reset(self, seeds, pos=None, vel=None) -> np.ndarray:
        """Reset every flock; returns (B, N, obs_dim) observations.

        ``pos`` / ``vel`` (B, N, D), if given, replace the random start of the agents.
        """
        self.state = self.sim.init_state(seeds, pos, vel)
        self.steps[:] = 0
        self.stats.reset(slice(None))
        return self.observe()

    def reset_flocks(self, idx, seeds) -> None:
        """Reset some flocks in place (auto-reset of a vectorised env)."""
        self.sim.reset_flocks(self.state, idx, seeds)
        self.steps[idx] = 0
        self.stats.reset(idx)

    def observe(self) -> np.ndarray:
        return observe(self.sim, self.state, self.layout)

    def step(self, actions: np.ndarray) -> Transition:
        """Advance every flock one decision under normalised actions (B, N, D)."""
        st = self.state
        data = self.sim.step(st, np.asarray(actions, float) * self.cfg.physics.v_max)
        N = self.N
        exits = metrics.arena_exits(st.pos[:, :N], self.sim.arena, alive_mask(st, N))
        terms = reward_terms(self.sim, st, data, exits[2])
        flying = data.flying[:, :N]
        if not flying.all():  # a copter lost before this step earns nothing
            terms = {k: v * flying for k, v in terms.items()}
        reward = sum(terms[k] for k in REWARD_TERMS)
        m = step_metrics(self.sim, st, data, exits)
        self.steps += 1
        self.stats.add(m, reward, self.cfg.physics.dt_decision)
        return Transition(obs=self.observe(), reward=reward, terms=terms, metrics=m,
                          agent_collisions=data.touched[:, :N],
                          truncated=self.steps >= self.cfg.n_steps,
                          terminated=data.newly_lost[:, :N], alive=st.alive[:, :N].copy())
