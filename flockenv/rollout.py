"""Fly a policy on a batch of seeds and keep what it did.

Each seed is one episode, all stepped together in one :class:`BatchedFlock`;
episode ``e`` seeded ``s`` is the first episode the PettingZoo env seeded ``s``
flies, so results match the env on identical seeds.  Asked for, the whole-task scores of
:mod:`flockenv.scoring` are kept too (one value per episode and score).
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np

from flockenv.config import FlockConfig
from flockenv.engine import BatchedFlock, episode_seed
from flockenv.scoring import FlightScores

__all__ = ["Rollout", "rollout"]


@dataclass
class Rollout:
    config: FlockConfig
    seeds: list
    times: np.ndarray                 # (T,) time at the end of each step (s)
    metrics: dict                     # name -> (T, B) step metrics
    summaries: list                   # B episode summaries
    wall_seconds: float
    positions: np.ndarray | None = None   # (T + 1, B, M, D) true positions, start included
    velocities: np.ndarray | None = None  # (T + 1, B, M, D)
    measured: np.ndarray | None = None    # (T + 1, B, M, D) the GPS-measured velocities
    commands: np.ndarray | None = None    # (T, B, N, D) desired velocities commanded (m/s)
    scores: dict | None = None            # score key -> (B,) whole-task scores (flockenv.scoring)
    r0: np.ndarray | None = None          # (B,) the episode's r0 (drawn where the config draws it)
    v_flock: np.ndarray | None = None     # (B,) the episode's commanded speed
    end_velocity: np.ndarray | None = None  # (B, D) the mean true velocity of the flying
    #                                         copters at the end (0 when none flies)
    extra: dict = field(default_factory=dict)

    @classmethod
    def join(cls, parts: list) -> "Rollout":
        """One rollout of the batches of ``parts`` (same config, same length), in order."""
        if len(parts) == 1:
            return parts[0]

        def cat(arrays, axis):
            return None if arrays[0] is None else np.concatenate(arrays, axis=axis)

        scores = None if parts[0].scores is None else {
            k: cat([p.scores[k] for p in parts], 0) for k in parts[0].scores}

        return cls(config=parts[0].config, seeds=[s for p in parts for s in p.seeds],
                   times=parts[0].times,
                   metrics={k: cat([p.metrics[k] for p in parts], 1) for k in parts[0].metrics},
                   summaries=[s for p in parts for s in p.summaries],
                   wall_seconds=sum(p.wall_seconds for p in parts),
                   positions=cat([p.positions for p in parts], 1),
                   velocities=cat([p.velocities for p in parts], 1),
                   measured=cat([p.measured for p in parts], 1),
                   commands=cat([p.commands for p in parts], 1), scores=scores,
                   r0=cat([p.r0 for p in parts], 0), v_flock=cat([p.v_flock for p in parts], 0),
                   end_velocity=cat([p.end_velocity for p in parts], 0))


def rollout(config: FlockConfig, policy, seeds, record: bool = False, progress=None,
            scores: bool = False) -> Rollout:
    """Fly ``policy`` (anything with ``act_batch((M, obs_dim)) -> (M, dim)``) for one
    episode per seed.  ``record`` keeps the true positions and velocities of every
    step, the measured (GPS) velocities and the commanded desired velocities (the
    engine's :meth:`~flockenv.engine.BatchedFlock.command` of each action); ``progress`` is an optional callable ``progress(steps_done)``.
    ``scores`` keeps the whole-task scores of each episode as ``Rollout.scores``
    (:class:`~flockenv.scoring.FlightScores`: every score the config has, with the 2018
    fitness and its parts)."""
    seeds = [int(s) for s in seeds]
    if not seeds:
        raise ValueError("seeds must hold at least one seed")
    core = BatchedFlock(config, batch_size=len(seeds))
    if hasattr(policy, "reset"):
        policy.reset(seeds)
    obs = core.reset([episode_seed(np.random.SeedSequence(s), 0) for s in seeds])
    r0, v_flock = core.episode.r0.copy(), core.episode.v_flock.copy()   # the episode's commands
    whole = FlightScores(core) if scores else None
    B, N, D, T = core.B, core.N, core.D, config.n_steps
    steps: dict[str, list] = {}
    xs, vs = ([core.state.pos.copy()], [core.state.vel.copy()]) if record else ([], [])
    ms, cs = ([core.state.fix_vel.copy()], []) if record else ([], [])
    t0 = time.perf_counter()
    for k in range(T):
        actions = policy.act_batch(obs.reshape(B * N, -1)).reshape(B, N, D)
        if record:
            cs.append(core.command(actions))
        tr = core.step(actions)
        obs = tr.obs
        if whole is not None:
            whole.add(tr)
        for name, value in tr.metrics.items():
            steps.setdefault(name, []).append(value)
        if record:
            xs.append(core.state.pos.copy())
            vs.append(core.state.vel.copy())
            ms.append(core.state.fix_vel.copy())
        if progress is not None:
            progress(k + 1)
    wall = time.perf_counter() - t0
    metrics = {k: np.array(v) for k, v in steps.items()}
    alive = core.state.alive[:, :N, None]
    end_velocity = (core.state.vel[:, :N] * alive).sum(1) / np.maximum(alive.sum(1), 1)
    return Rollout(config=config, seeds=seeds, times=metrics["time"][:, 0],
                   metrics=metrics, summaries=[core.stats.summary(b) for b in range(B)],
                   wall_seconds=wall, positions=np.array(xs) if record else None,
                   velocities=np.array(vs) if record else None,
                   measured=np.array(ms) if record else None,
                   commands=np.array(cs) if record else None,
                   scores=whole.result() if whole is not None else None,
                   r0=r0, v_flock=v_flock, end_velocity=end_velocity)
