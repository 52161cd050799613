"""The batched environment logic shared by every interface.

:class:`BatchedFlock` turns the simulator into an RL environment for ``B`` flocks at
once: actions in, observations, rewards, per-step metrics and episode summaries
out, all as arrays with a leading batch dimension.  The PettingZoo env is a batch
of one; the vectorised env for stable-baselines3 is a batch of many.
"""

from __future__ import annotations

import functools
import time
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np

from flockenv.config import FlockConfig
from flockenv.jit import jit, record
from flockenv.observation import Observer
from flockenv.rewards import Rewarder
from flockenv.scenarios import task_for
from flockenv.task.frame import draw_frames, to_world
from flockenv.task.spec import Episode, FlockView
from flockenv.task.target import Target
from flockenv.task.world import FlightArea
from flockenv.sim import memory
from flockenv.sim.core import PAIR_METRICS, Simulator, StepData
from flockenv.sim.kernels import BuildChoice, all_finite, command

__all__ = ["BatchedFlock", "Transition", "STEP_METRICS", "SUMMARY_METRICS", "episode_seed",
           "check_seed", "as_actions"]


def check_seed(seed, name: str = "seed") -> int:
    """``seed`` as a Python int, if it is a non-negative integer (numpy integers too, not a
    bool or a float); else a ``ValueError`` naming ``name``."""
    if isinstance(seed, (bool, np.bool_)) or not isinstance(seed, (int, np.integer)) or seed < 0:
        raise ValueError(f"{name} must be a non-negative integer (got {seed!r})")
    return int(seed)


def as_actions(actions, shape: tuple, name: str = "actions", rows: str = "rows") -> np.ndarray:
    """``actions`` as a float64 array of ``shape``: real numbers (not strings, bools or
    complex numbers), finite; else a ``ValueError`` naming ``name`` and what is wrong (the
    ``rows``, first indices, that are not finite)."""
    try:
        raw = np.asarray(actions)
    except (TypeError, ValueError):
        raise ValueError(f"{name} must be a numeric array of shape {shape} (got {actions!r})") from None
    if raw.dtype.kind not in "iuf":
        raise ValueError(f"{name} must hold real numbers, shape {shape} (got dtype {raw.dtype}: "
                         f"{actions!r})"[:300])
    if raw.shape != shape:
        raise ValueError(f"{name} must have shape {shape} (got shape {raw.shape})")
    x = raw.astype(np.float64, copy=False)
    if not np.isfinite(x.sum()) and not np.isfinite(x).all():  # (the sum: one pass if finite)
        bad = np.flatnonzero(~np.isfinite(x).reshape(len(x), -1).all(1)) if x.ndim else []
        where = f" ({rows} {list(map(int, bad[:10]))} are not)" if x.ndim else ""
        raise ValueError(f"{name} must be finite{where}")
    return x


def episode_seed(root: np.random.SeedSequence, episode: int) -> np.random.SeedSequence:
    """The seed of episode ``episode`` (0, 1, ...) of a flock whose root seed is ``root``.

    Every interface derives episode seeds this way, so the PettingZoo env seeded
    ``s``, flock 0 of a vectorised env seeded ``s`` and a rollout of seed ``s`` fly the
    same episodes.
    """
    return np.random.SeedSequence(root.entropy, spawn_key=(*root.spawn_key, episode))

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
    table: np.ndarray          # (B, len(STEP_METRICS)): the step metrics (see ``metrics``)
    agent_collisions: np.ndarray  # (B, N) int: copters each agent touched in the step
    truncated: np.ndarray      # (B,) bool: the episode reached max_seconds
    terminated: np.ndarray     # (B, N) bool: the agent was lost in this step, or at its start (faults)
    alive: np.ndarray          # (B, N) bool: the agent is still flying
    over: np.ndarray           # (B,) bool: the episode ended (truncated, or nobody is left)

    metric_names: tuple = STEP_METRICS  # the columns of ``table``

    @functools.cached_property
    def metrics(self) -> dict[str, np.ndarray]:
        """Step metric name -> (B,), built when asked for (the VecEnv never asks)."""
        return metrics_dict(self.table, self.metric_names)


#: The step metrics that are counts.
INT_METRICS = ("n_alive", "collisions", "in_collision", "agents_in_collision", "n_outside",
               "n_clusters", "largest_cluster")


def step_metrics(sim: Simulator, st, data: StepData, outside: np.ndarray) -> np.ndarray:
    """Flock metrics of one step, (B, len(STEP_METRICS)), from the true states.

    ``outside`` (B, N) is each agent's distance outside the flight area (0 inside and for
    lost copters, as :func:`flockenv.metrics.arena_exits` has it).  Lost copters (faults) are left
    out of every metric.  The pairwise ones come from the simulator's pair pass (held to
    the :mod:`flockenv.metrics` definitions by the tests).
    """
    table = np.empty((sim.B, len(STEP_METRICS)))
    _step_table(_AT, StepInputs.pack(time=sim.time(st), alive=st.alive, colliding=st.colliding,
                                     outside=outside, events=data.events,
                                     pair_time=data.pair_time, touched=data.touched,
                                     flock=data.flock),
                sim.cfg.physics.dt_decision, table)
    return table


@record
class StepInputs(NamedTuple):
    """What :func:`_step_table` builds a step's metrics from (the pair pass's four of
    :class:`~flockenv.sim.core.StepData`)."""

    time: np.ndarray       # (B,) each flock's time
    alive: np.ndarray      # (B, M) bool
    colliding: np.ndarray  # (B, M) partners closer than r_collision at the end
    outside: np.ndarray    # (B, N) distance outside the flight area
    events: np.ndarray     # (B,) collision events
    pair_time: np.ndarray  # (B,) summed share of the step pairs spent in collision
    touched: np.ndarray    # (B, M) partners each copter touched during the step
    flock: np.ndarray      # (B, len(PAIR_METRICS)) the pair pass's flock metrics


class MetricColumns(NamedTuple):
    """Where :func:`_step_table` writes each metric: a field per metric it computes itself,
    named as in :data:`STEP_METRICS` and holding its column; ``pairs``, the columns of
    the simulator's pair metrics (``PAIR_METRICS``, in their order)."""

    time: int
    n_alive: int
    collisions: int
    in_collision: int
    collision_time: int
    agents_in_collision: int
    n_outside: int
    max_outside: int
    pairs: np.ndarray


def columns(names: tuple = STEP_METRICS) -> tuple:
    """The :class:`MetricColumns` of a step table whose columns are ``names`` (by name: any order
    of the names gives the same metrics), as the plain tuple :func:`_step_table` takes."""
    at = {k: i for i, k in enumerate(names)}
    own = {k: at[k] for k in MetricColumns._fields if k != "pairs"}
    return tuple(MetricColumns(**own, pairs=np.array([at[k] for k in PAIR_METRICS], np.int64)))


@jit
def _step_table(columns, inputs, dt, table):
    """The columns of :data:`STEP_METRICS`, per flock, into ``table``, each where
    ``columns`` (:class:`MetricColumns`) puts it, from the :class:`StepInputs` record
    ``inputs``; ``dt`` the decision step."""
    at, inputs = MetricColumns(*columns), StepInputs(*inputs)
    time, alive, colliding, outside = inputs.time, inputs.alive, inputs.colliding, inputs.outside
    events, pair_time, touched, flock = (inputs.events, inputs.pair_time, inputs.touched,
                                         inputs.flock)
    B, M = colliding.shape
    N = outside.shape[1]
    for b in range(B):
        n_alive = 0
        agents_touched = 0
        n_outside = 0
        max_outside = 0.0
        for i in range(N):
            n_alive += alive[b, i]
            agents_touched += touched[b, i] > 0
            n_outside += outside[b, i] > 0.0
            max_outside = max(max_outside, outside[b, i])
        pairs = 0
        for m in range(M):
            pairs += colliding[b, m]
        table[b, at.time] = time[b]
        table[b, at.n_alive] = n_alive
        for k in range(len(at.pairs)):
            table[b, at.pairs[k]] = flock[b, k]
        table[b, at.collisions] = events[b]
        table[b, at.in_collision] = pairs // 2
        table[b, at.collision_time] = pair_time[b] * dt
        table[b, at.agents_in_collision] = agents_touched
        table[b, at.n_outside] = n_outside
        table[b, at.max_outside] = max_outside


def metrics_dict(table: np.ndarray, names: tuple = STEP_METRICS) -> dict[str, np.ndarray]:
    """Metric name -> (B,) column of a step table (:data:`STEP_METRICS`, then a task's own
    metrics; counts as int)."""
    return {k: table[:, i].astype(np.int64) if k in INT_METRICS else table[:, i]
            for i, k in enumerate(names)}


# every step metric is written, once: by _step_table itself or from the pair pass
assert sorted((*MetricColumns._fields[:-1], *PAIR_METRICS)) == sorted(STEP_METRICS)
_AT = columns()


class EpisodeStats:
    """Running sums of the step metrics of each flock, turned into episode summaries."""

    _MEANS = {"phi_mean": "phi", "phi_local_mean": "phi_local", "nn_mean": "nn_mean",
              "nn_std": "nn_std", "mean_speed": "mean_speed"}
    _SUMS = {"collision_events": "collisions", "collision_time": "collision_time"}
    # time means of these counts per flying copter
    _PER_ALIVE = {"collision_ratio": "agents_in_collision", "outside_fraction": "n_outside",
                  "largest_cluster_fraction": "largest_cluster"}

    def __init__(self, batch_size: int, n_agents: int, dt: float, extra: tuple = ()):
        self.N, self.dt = n_agents, dt
        self.extra = tuple(extra)  # a task's own step metrics (columns after STEP_METRICS)
        names = STEP_METRICS + self.extra
        self._col = {k: i for i, k in enumerate(names)}
        self._per_alive = np.array([self._col[k] for k in self._PER_ALIVE.values()])
        self.steps = np.zeros(batch_size)
        self.total = np.zeros((batch_size, len(names)))   # sums of the step metrics
        self.ratios = np.zeros((batch_size, len(self._PER_ALIVE) + 1))  # ... and of x / n_alive
        self.max_outside = np.zeros(batch_size)
        self._columns = SumColumns.pack(per_alive=self._per_alive, n_alive=self._col["n_alive"],
                                        max_outside=self._col["max_outside"])
        self._sums = Sums.pack(steps=self.steps, total=self.total, ratios=self.ratios,
                               max_outside=self.max_outside)  # (the same arrays, summed into)

    def reset(self, idx) -> None:
        for a in (self.steps, self.total, self.ratios, self.max_outside):
            a[idx] = 0.0

    def add(self, table: np.ndarray, reward: np.ndarray) -> None:
        """Add one step: ``table`` (B, len(STEP_METRICS)), ``reward`` (B, N)."""
        _add_step(table, reward.sum(-1), self._columns, self._sums)

    @property
    def sums(self) -> dict[str, np.ndarray]:
        """Per summary metric, the (B,) running sum (``max_outside_distance``: the maximum)."""
        col, dt = self._col, self.dt
        s = {"steps": self.steps, "seconds": self.steps * dt}
        s.update({k: self.total[:, col[src]] for k, src in {**self._MEANS, **self._SUMS}.items()})
        s.update(zip([*self._PER_ALIVE, "return_mean"], self.ratios.T))
        s["max_outside_distance"] = self.max_outside
        out = {k: s[k] for k in SUMMARY_METRICS}
        out.update({f"{k}_mean": self.total[:, col[k]] for k in self.extra})
        return out

    def summary(self, b: int) -> dict[str, float]:
        """The episode summary of flock ``b`` (time means of the step metrics)."""
        s = {k: float(a[b]) for k, a in self.sums.items()}
        n = max(s["steps"], 1.0)
        for k in ("phi_mean", "phi_local_mean", "nn_mean", "nn_std", "mean_speed",
                  "collision_ratio", "outside_fraction", "largest_cluster_fraction",
                  *(f"{k}_mean" for k in self.extra)):
            s[k] /= n
        s["steps"] = int(s["steps"])
        s["collision_events"] = int(s["collision_events"])
        return s


@record
class SumColumns(NamedTuple):
    """The step table's columns that :func:`_add_step` reads apart."""

    per_alive: np.ndarray  # the counts summed per flying copter (EpisodeStats._PER_ALIVE)
    n_alive: int
    max_outside: int


@record
class Sums(NamedTuple):
    """:class:`EpisodeStats`' running sums, per flock."""

    steps: np.ndarray        # (B,) steps summed
    total: np.ndarray        # (B, metrics) sums of the step metrics
    ratios: np.ndarray       # (B, len(per_alive) + 1) sums of the counts, then of the
    #                          reward, per flying copter
    max_outside: np.ndarray  # (B,) the largest distance outside the flight area


@jit
def _add_step(table, reward_sum, columns, sums):
    """:meth:`EpisodeStats.add`: the running sums (the :class:`Sums` record ``sums``), per
    flock, where the :class:`SumColumns` record ``columns`` says."""
    at, sums = SumColumns(*columns), Sums(*sums)
    per_alive, alive_col, max_col = at.per_alive, at.n_alive, at.max_outside
    steps, total, ratios, max_outside = sums.steps, sums.total, sums.ratios, sums.max_outside
    B, K = table.shape
    for b in range(B):
        steps[b] += 1
        for k in range(K):
            total[b, k] += table[b, k]
        n = max(table[b, alive_col], 1.0)
        for j in range(len(per_alive)):
            ratios[b, j] += table[b, per_alive[j]] / n
        ratios[b, len(per_alive)] += reward_sum[b] / n
        max_outside[b] = max(max_outside[b], table[b, max_col])


class BatchedFlock:
    """``B`` flocks of one configuration stepped together.

    Actions are shaped (B, N, D): desired velocities divided by ``v_max``; each is
    clipped to norm 1 here, the one place every interface's actions pass through
    (:meth:`command`).  ``reset`` and ``reset_flocks`` take one seed per flock (an int,
    a ``SeedSequence`` or a ``Generator``).  The path of one step: the simulator flies
    the decision (:meth:`flockenv.sim.core.Simulator.step`), the scenario's task moves
    its own state, then the rewards, the step metrics and the observations are built
    from the new state.
    """

    def __init__(self, config: FlockConfig, batch_size: int = 1):
        self.cfg = config
        self.sim = Simulator(config, batch_size)
        self.B, self.N, self.D = self.sim.B, self.sim.N, self.sim.D
        self.build = self.sim.build   # the one build every component below calls
        self.task = task_for(config)
        self.arena = config.make_arena()
        # the free flight area: the arena's, less the task's own obstacles where it has them
        self.area = (FlightArea(self.arena, self.task, lambda: self.episode.task)
                     if self.task.owns_obstacles else self.arena)
        self.target = Target(config, self.B)
        self.observer = Observer(config, self.task, self.area, self.target, self.build)
        self.rewarder = Rewarder(config, self.task, self.target, self.build)
        self._choice = BuildChoice(self.par)
        self.layout = self.observer.layout
        self.obs_dim = self.observer.size
        memory.check(self.sim, memory.Interface(obs_dim=self.obs_dim))  # before reset allocates
        self.metric_names = STEP_METRICS + tuple(self.task.metrics)
        self.state = None
        t = config.task
        frames = (np.tile(np.eye(self.D), (self.B, self.N, 1, 1))
                  if config.obs.obs_frame != "world" else None)
        self.episode = Episode(task=self.task.init_state(self.B, config),
                               r0=np.full(self.B, t.r0), v_flock=np.full(self.B, t.v_flock),
                               frames=frames)
        self.steps = np.zeros(self.B, dtype=np.int64)
        # (B, N) agents not yet reported lost: a copter lost at t = 0 is reported at the
        # first step (an agent terminates in a step, never at a reset)
        self._unreported = np.ones((self.B, self.N), bool)
        # what a step of a batch without faults reports (read-only, shared)
        self._all_alive, self._none_lost = self._unreported.copy(), ~self._unreported
        self._all_alive.flags.writeable = self._none_lost.flags.writeable = False
        self.stats = EpisodeStats(self.B, self.N, config.physics.dt_decision, self.task.metrics)

    def reset(self, seeds, pos=None, vel=None) -> np.ndarray:
        """Reset every flock; returns (B, N, obs_dim) observations.

        ``pos`` / ``vel`` (B, N, D), if given, replace the random start of the agents.
        """
        gens = _generators(seeds)
        self.state = self.sim.init_state(gens, pos, vel)
        self.steps[:] = 0
        self._unreported[:] = True
        self.stats.reset(slice(None))
        self._reset_task(np.arange(self.B), gens)
        return self.observe()

    def reset_flocks(self, idx, seeds) -> None:
        """Reset some flocks in place (auto-reset of a vectorised env)."""
        gens = _generators(seeds)
        self.sim.reset_flocks(self.state, idx, gens)
        self.steps[idx] = 0
        self._unreported[idx] = True
        self.stats.reset(idx)
        self._reset_task(np.atleast_1d(np.asarray(idx, dtype=np.int64)), gens)

    @property
    def task_state(self) -> dict:
        """The scenario's task's own state (:meth:`flockenv.task.spec.Task.init_state`)."""
        return self.episode.task

    def _reset_task(self, flocks: np.ndarray, gens: list) -> None:
        """The task's own start, the commands and the frame of the reset flocks, drawn in
        this order after the simulator's from each flock's generator (so the simulator's
        draws do not depend on them, nor the task's on the commands)."""
        if self.task.active:
            self.task.reset(self.task_state, flocks, gens, self.view())
        t, ep = self.cfg.task, self.episode
        for name, rng in (("r0", t.r0_range), ("v_flock", t.v_flock_range)):
            if rng is not None:
                getattr(ep, name)[flocks] = [g.uniform(*rng) for g in gens]
        if ep.frames is not None:
            ep.frames[flocks] = draw_frames(gens, self.D, self.N, self.cfg.obs.obs_frame == "agent")

    def _not_finite(self):
        """The state overflowed: say so, and which parameters are the likely cause (the
        config's ranges are meant to make this impossible; this is the last guard)."""
        st, p = self.state, self.cfg.physics
        bad = np.flatnonzero(~(np.isfinite(st.pos).all((1, 2)) & np.isfinite(st.vel).all((1, 2))))
        raise RuntimeError(
            f"the simulated state of flock(s) {bad[:10].tolist()} is no longer finite at "
            f"t = {self.time()[bad[0]]:g} s; the likely causes are the controller (tau_ctrl="
            f"{p.tau_ctrl:g}, a_max={p.a_max:g}, dt_physics={p.dt_physics:g}), the noise "
            f"(noise_sigma={p.noise_sigma:g}) or the start (positions, velocities); reset the "
            "env before stepping it again")

    def time(self) -> np.ndarray:
        """(B,) simulated seconds since each flock's reset."""
        return self.state.tick * self.cfg.physics.dt_physics

    def view(self) -> FlockView:
        """The true state of the agents now, for the task's hooks."""
        st, N = self.state, self.N
        return FlockView(cfg=self.cfg, time=self.time(),
                         pos=st.pos[:, :N], vel=st.vel[:, :N], alive=st.alive[:, :N],
                         task=self.task_state)

    def observe(self) -> np.ndarray:
        return self.observer(self.state, self.episode)

    def command(self, actions: np.ndarray) -> np.ndarray:
        """(B, N, D) desired velocities (m/s) of actions (B, N, D): each action longer than
        1 scaled to norm 1, times ``v_max``, and that clipped to ``v_max`` again (the
        product's rounding is not left on it), in one pass (:func:`~flockenv.sim.kernels.command`);
        in the episode's frame, if the config has one (:mod:`flockenv.task.frame`)."""
        par, v_max = self.par, self.cfg.physics.v_max
        if self.episode.frames is not None:  # actions are given in the episode's frame
            actions = to_world(np.asarray(actions, dtype=np.float64), self.episode.frames)
        return command(actions, v_max, par)

    def step(self, actions: np.ndarray) -> Transition:
        """Advance every flock one decision under actions (B, N, D) (see :meth:`command`),
        with the build of the compiled loops that is the faster now (:class:`BuildChoice`)."""
        if not self._choice.enabled:  # a batch that runs serially: nothing to time
            return self._step(actions)
        par = self._choice.step()
        if par != self.par:
            self._use_build(par)
        t0 = time.perf_counter()
        out = self._step(actions)
        self._choice.took(par, time.perf_counter() - t0)
        return out

    @property
    def par(self) -> int:
        """1 while the multi-core build runs (:attr:`build`)."""
        return self.build.par

    def _use_build(self, par: int) -> None:
        """Run the serial (0) or the multi-core (1) build of every loop from now on (the
        same bits: :func:`flockenv.sim.kernels.for_batch`), in every component at once."""
        self.build.use(par)

    def _step(self, actions: np.ndarray) -> Transition:
        st = self.state
        data = self.sim.step(st, self.command(actions))
        if not all_finite(st.pos, st.vel):
            self._not_finite()
        N = self.N
        view = None
        if self.task.active:
            view = self.view()
            self.task.step(self.task_state, view)
        sd, _ = self.area.signed_distance(st.pos[:, :N], self.par)
        # a copter lost before this step earns nothing
        r0 = self.cfg.task.r0_now(self.time(), self.episode.r0)
        terms, reward, outside = self.rewarder(st, data, sd, data.flying[:, :N],
                                               self.episode.v_flock, r0, view)
        table = step_metrics(self.sim, st, data, outside)
        if self.task.metrics:
            extra = self.task.measure(view)
            table = np.concatenate([table, np.stack([extra[k] for k in self.task.metrics], 1)], 1)
        self.steps += 1
        self.stats.add(table, reward)
        truncated = self.steps >= self.cfg.n_steps
        if st.faultless:  # every copter flies on
            alive, terminated, over = self._all_alive, self._none_lost, truncated
        else:
            alive = st.alive[:, :N].copy()
            if self._unreported.all() and alive.all():  # (no one lost: nothing to report)
                terminated = data.newly_lost[:, :N].copy()
            else:
                terminated = self._unreported & ~alive
                self._unreported &= alive
            over = truncated | ~alive.any(1)
        return Transition(obs=self.observe(), reward=reward, terms=terms, table=table,
                          agent_collisions=data.touched[:, :N], truncated=truncated,
                          terminated=terminated, alive=alive, over=over,
                          metric_names=self.metric_names)


def _generators(seeds) -> list:
    """One ``numpy.random.Generator`` per seed: a non-negative integer, a ``SeedSequence``
    or a ``Generator`` (used as it is)."""
    return [s if isinstance(s, np.random.Generator) else np.random.default_rng(
        s if isinstance(s, np.random.SeedSequence) else check_seed(s, "seeds")) for s in seeds]
