"""A stable-baselines3 ``VecEnv`` over the batched simulator: B flocks x N agents.

Every agent of every flock is one slot of the VecEnv, so a single policy learns
from all of them (parameter sharing).

- ``seed(s)`` (what ``PPO(seed=s)`` calls) seeds flock ``b`` with ``s + b``: flock b
  then flies exactly the episodes of ``flockenv.parallel_env`` reset with ``seed=s + b``.
- When a flock reaches ``max_seconds``, each of its N slots is done with
  ``infos[i]["TimeLimit.truncated"] = True`` and ``infos[i]["terminal_observation"]``,
  the flock is reset at once (auto-reset), and ``infos[i]["episode"]`` holds the
  slot's return and length (what SB3 logs as ``ep_rew_mean``) and
  ``infos[i]["flock"]`` the flock's episode summary.
- Faults: when a ``lost`` fault takes a copter out, its slot ends its episode
  there as a true termination (done, ``TimeLimit.truncated`` False, so nothing is
  bootstrapped past it, ``infos[i]["lost"] = True``).  Until its flock resets, the
  slot is a spectator: every step it reports done with reward 0, a zero
  observation and ``{"lost": True}``.  Count them out with ``infos[i].get("lost")``.
- Every other slot's info is :data:`NO_INFO`: one empty dict, shared and read-only.
  Adding a key to it raises ``TypeError``; copy it first (``dict(info)``), as SB3's
  ``VecMonitor`` does.  Copies and pickles of it are plain empty dicts.
- Episode statistics: wrap with :class:`FlockMonitor` where SB3's ``VecMonitor`` would
  go (under ``VecNormalize``).  ``VecMonitor`` counts every done, so each spectator step
  becomes a one-step episode of return 0; :class:`FlockMonitor` counts one episode per
  slot per flock episode (a lost copter's ends when it is lost, with its return).
- Rendering: ``render_mode="rgb_array"`` draws each flock with its own
  :class:`flockenv.render.Renderer`; ``get_images()`` returns one frame per *flock*
  (``n_flocks`` frames, not ``num_envs``: the N slots of a flock share one picture) and
  ``render()`` tiles them into one image, which is what SB3's ``VecVideoRecorder``
  records.  ``metadata["render_fps"]`` is ``1 / dt_decision``, real time.
"""

from __future__ import annotations

import time
import warnings

import numpy as np
from gymnasium import spaces
from stable_baselines3.common.vec_env import VecMonitor
from stable_baselines3.common.vec_env.base_vec_env import VecEnv

from flockenv.config import FlockConfig
from flockenv.engine import BatchedFlock, as_actions, check_seed, episode_seed
from flockenv.config import make_config
from flockenv.task.fields import NEIGHBOR_FIELDS

__all__ = ["FlockVecEnv", "MixtureVecEnv", "FlockMonitor", "make_vec_env", "NO_INFO", "RENDER_MODES"]


class _NoInfo(dict):
    """The info of a slot with nothing to report (:data:`NO_INFO`): empty and read-only."""

    __slots__ = ()

    def _read_only(self, *args, **kwargs):
        raise TypeError("this slot's info is NO_INFO, the empty info all slots with nothing to "
                        "report share, and it is read-only: copy it first (dict(info))")

    __setitem__ = __delitem__ = __ior__ = setdefault = update = pop = popitem = clear = _read_only

    def __copy__(self):
        return {}

    def __deepcopy__(self, memo):
        return {}

    def __reduce__(self):
        return dict, ()


#: The info of every VecEnv slot with nothing to report in a step (see the module docstring).
NO_INFO = _NoInfo()

#: The render modes of :class:`FlockVecEnv` besides None.
RENDER_MODES = ("rgb_array",)


class FlockVecEnv(VecEnv):
    """``num_envs = n_flocks * n_agents`` slots; slot ``b * N + i`` is agent i of flock b."""

    def __init__(self, config: FlockConfig, n_flocks: int = 8, render_mode: str | None = None):
        if isinstance(n_flocks, (bool, np.bool_)) or not isinstance(n_flocks, (int, np.integer)) \
                or n_flocks < 1:
            raise ValueError(f"num_envs (flocks) must be an integer >= 1 (got {n_flocks!r})")
        if render_mode is not None and render_mode not in RENDER_MODES:
            raise ValueError(f"render_mode must be None or one of {list(RENDER_MODES)} "
                             f"(got {render_mode!r})")
        self.config = config
        self.render_mode = render_mode
        self.core = BatchedFlock(config, batch_size=int(n_flocks))
        self.n_flocks, self.n_agents, self.dim = self.core.B, self.core.N, self.core.D
        self.obs_layout = dict(self.core.layout)
        obs_space = spaces.Box(-np.inf, np.inf, (self.core.obs_dim,), np.float32)
        act_space = spaces.Box(-1.0, 1.0, (self.dim,), np.float32)
        super().__init__(self.n_flocks * self.n_agents, obs_space, act_space)
        self.metadata = {**self.metadata, "render_fps": 1.0 / config.physics.dt_decision}
        self._renderers: list | None = None
        self._flock_seeds: list[int | None] = [None] * self.n_flocks
        self._roots: list[np.random.SeedSequence | None] = [None] * self.n_flocks
        self._episodes = np.zeros(self.n_flocks, dtype=np.int64)
        self._returns = np.zeros(self.num_envs)
        self._t0 = time.time()
        self._actions: np.ndarray | None = None

    # ------------------------------------------------------------- seeding
    def seed(self, seed: int | None = None):
        if seed is None:
            seed = int(np.random.SeedSequence().generate_state(1)[0])
        seed = check_seed(seed)
        self._flock_seeds = [seed + b for b in range(self.n_flocks)]
        return [s for s in self._flock_seeds for _ in range(self.n_agents)]

    def _next_seeds(self, flocks) -> list:
        seeds = []
        for b in flocks:
            if self._flock_seeds[b] is not None:
                self._roots[b], self._episodes[b] = np.random.SeedSequence(self._flock_seeds[b]), 0
                self._flock_seeds[b] = None
            elif self._roots[b] is None:
                self._roots[b], self._episodes[b] = np.random.SeedSequence(), 0
            seeds.append(episode_seed(self._roots[b], int(self._episodes[b])))
            self._episodes[b] += 1
        return seeds

    # ----------------------------------------------------------------- api
    def reset(self) -> np.ndarray:
        obs = self.core.reset(self._next_seeds(range(self.n_flocks)))
        self._returns[:] = 0.0
        self.reset_infos = [{} for _ in range(self.num_envs)]
        return obs.reshape(self.num_envs, -1)

    def step_async(self, actions: np.ndarray) -> None:
        if self.core.state is None:
            raise RuntimeError("step() called before reset(); call reset() first")
        self._actions = as_actions(actions, (self.num_envs, self.dim), rows="slots")

    def step_wait(self):
        if self._actions is None:
            raise RuntimeError("step_wait() called without step_async()")
        a, self._actions = self._actions, None
        B, N = self.n_flocks, self.n_agents
        tr = self.core.step(a.reshape(B, N, self.dim))
        obs = tr.obs.reshape(self.num_envs, -1)
        rewards = tr.reward.reshape(-1)
        self._returns += rewards
        infos = [NO_INFO] * self.num_envs
        elapsed = round(time.time() - self._t0, 6)
        if self.core.state.faultless:  # nobody can have been lost
            dead, dones = None, np.repeat(tr.truncated, N)
        else:
            dead = ~tr.alive.reshape(-1)
            dones = np.repeat(tr.truncated, N) | dead
        if dead is not None and dead.any():
            lost_now = tr.terminated.reshape(-1)
            steps = np.repeat(self.core.steps, N)
            for i in np.flatnonzero(dead):
                infos[i] = {"lost": True}
                if lost_now[i]:
                    infos[i].update({"terminal_observation": obs[i].copy(), "TimeLimit.truncated": False,
                                     "episode": {"r": float(self._returns[i]), "l": int(steps[i]),
                                                 "t": elapsed}})
            self._returns[dead] = 0.0
        ended = np.flatnonzero(tr.over)  # truncated, or nobody of the flock is left
        if ended.size:
            length = int(self.config.n_steps)
            for b in ended:
                summary = self.core.stats.summary(b)
                for i in range(b * N, (b + 1) * N):
                    if dead is not None and dead[i]:  # (a flock whose last copters
                        # were lost now: they carry it)
                        if "episode" in infos[i]:
                            infos[i]["flock"] = summary
                        continue
                    infos[i] = {"terminal_observation": obs[i].copy(), "TimeLimit.truncated": True,
                                "episode": {"r": float(self._returns[i]), "l": length, "t": elapsed},
                                "flock": summary}
                self._returns[b * N:(b + 1) * N] = 0.0
            self.core.reset_flocks(ended, self._next_seeds(ended))
            obs = self.core.observe().reshape(self.num_envs, -1)
        return obs, rewards.astype(np.float32), dones, infos

    def close(self) -> None:
        pass

    # ----------------------------------------------------------- rendering
    def get_images(self) -> list:
        """One ``(480, 480, 3)`` uint8 frame per flock (``n_flocks`` of them), each drawn by
        its own :class:`~flockenv.render.Renderer` (a view that follows a flock is kept per
        flock); ``[None] * n_flocks`` with a warning unless ``render_mode="rgb_array"``."""
        if self.render_mode != "rgb_array":
            warnings.warn(f"get_images() needs render_mode='rgb_array' (got {self.render_mode!r}); "
                          "make the VecEnv with render_mode='rgb_array' to get frames",
                          stacklevel=2)
            return [None] * self.n_flocks
        if self.core.state is None:
            raise RuntimeError("get_images() called before reset(); call reset() first")
        if self._renderers is None:
            from flockenv.render import Renderer

            self._renderers = [Renderer(self.core) for _ in range(self.n_flocks)]
        return [r.frame(b) for b, r in enumerate(self._renderers)]

    # ---------------------------------------------- attributes (one env: us)
    def _indices(self, indices) -> list:
        if indices is None:
            return list(range(self.num_envs))
        return [indices] if isinstance(indices, int) else list(indices)

    def get_attr(self, attr_name: str, indices=None) -> list:
        return [getattr(self, attr_name)] * len(self._indices(indices))

    def set_attr(self, attr_name: str, value, indices=None) -> None:
        setattr(self, attr_name, value)

    def env_method(self, method_name: str, *method_args, indices=None, **method_kwargs) -> list:
        result = getattr(self, method_name)(*method_args, **method_kwargs)
        return [result] * len(self._indices(indices))

    def env_is_wrapped(self, wrapper_class, indices=None) -> list:
        return [False] * len(self._indices(indices))


def make_vec_env(scenario: str = "flocking", num_envs: int = 8, config: FlockConfig | None = None,
                 render_mode: str | None = None, **overrides) -> FlockVecEnv:
    """The SB3 VecEnv of ``num_envs`` flocks of ``scenario`` (``num_envs * n_agents`` slots);
    ``render_mode`` is None or ``"rgb_array"``."""
    if config is None:
        config = make_config(scenario, **overrides)
    elif overrides:
        config = config.replace(**overrides)
    return FlockVecEnv(config, num_envs, render_mode=render_mode)


class FlockMonitor(VecMonitor):
    """SB3's ``VecMonitor`` for :class:`FlockVecEnv`: one episode per slot per flock episode.

    Use it where ``VecMonitor`` would go (``VecNormalize(FlockMonitor(venv))``); it is a
    ``VecMonitor``, so SB3's ``evaluate_policy`` and callbacks read its episodes.  Like
    ``VecMonitor`` it sums the rewards it sees and writes ``infos[i]["episode"]`` (``r``,
    ``l``, ``t``, and the ``info_keywords``), and a row of ``filename`` if given, at the
    end of each episode: when the slot's flock reaches ``max_seconds``, or when its copter
    is lost (a true termination, with the return up to then).  The spectator steps that
    follow a loss (done, reward 0, info ``{"lost": True}`` without a
    ``terminal_observation``) are no episodes and add to none; the slot's next episode
    starts when its flock resets.  :attr:`episode_count` counts the episodes.
    """

    def __init__(self, venv, filename: str | None = None, info_keywords: tuple = ()):
        super().__init__(venv, filename=filename, info_keywords=info_keywords)
        self.episode_returns = np.zeros(self.num_envs)

    def reset(self):
        obs = super().reset()
        self.episode_returns = np.zeros(self.num_envs)
        return obs

    def step_wait(self):
        obs, rewards, dones, infos = self.venv.step_wait()
        ended = np.asarray(dones, bool)
        spectating = np.array([d and _spectator(info) for d, info in zip(ended, infos)])
        self.episode_returns += np.where(spectating, 0.0, rewards)
        self.episode_lengths += ~spectating
        new_infos = list(infos)
        elapsed = round(time.time() - self.t_start, 6)
        for i in np.flatnonzero(ended & ~spectating):
            info = dict(infos[i])
            episode = {"r": float(self.episode_returns[i]), "l": int(self.episode_lengths[i]),
                       "t": elapsed}
            for key in self.info_keywords:
                episode[key] = info[key]
            info["episode"] = episode
            new_infos[i] = info
            self.episode_count += 1
            if self.results_writer:
                self.results_writer.write_row(episode)
        self.episode_returns[ended] = 0.0
        self.episode_lengths[ended] = 0
        return obs, rewards, dones, new_infos


def _spectator(info) -> bool:
    """Is this a spectator step of a lost copter's slot (not the step it was lost)?"""
    return bool(info.get("lost")) and "terminal_observation" not in info


class MixtureVecEnv(VecEnv):
    """The slots of several :class:`FlockVecEnv` of different configs, one after another:
    domain randomisation over what one config holds a single value of (delay, noise,
    flock size, arena, ...), for one policy.

    Member ``m``'s slots follow those of members ``0 .. m - 1``.  Every member must have
    the same observation fields apart from the neighbour slots (the same non-neighbour
    fields in the same order and sizes: ``obs_contract=True`` gives that); members with
    fewer neighbour slots are padded to the mixture's K (``n_neighbors``, default the
    largest member's) with empty slots (all 0, mask 0), so every slot of the mixture has
    the layout :attr:`obs_layout`.  ``seed(s)`` seeds the members' flocks with the root
    seeds ``s, s + 1, ...`` in slot order (member m's first flock gets ``s`` plus the
    flocks before it), so no two flocks of a mixture fly the same episodes.  Infos are the
    members' (``terminal_observation`` padded like the observations).
    """

    def __init__(self, members, n_neighbors: int | None = None):
        members = list(members)
        if not members or not all(isinstance(m, FlockVecEnv) for m in members):
            raise ValueError("members must be a non-empty list of FlockVecEnv")
        dims = {m.dim for m in members}
        if len(dims) != 1:
            raise ValueError(f"the members of a mixture must share dim (got {sorted(dims)})")
        self.members, self.dim = members, dims.pop()
        ks = [m.config.n_neighbors for m in members]
        if n_neighbors is None:
            n_neighbors = max(ks)
        if isinstance(n_neighbors, bool) or not isinstance(n_neighbors, (int, np.integer)) \
                or n_neighbors < max(ks):
            raise ValueError(f"n_neighbors must be an integer >= the members' largest K "
                             f"{max(ks)} (got {n_neighbors!r})")
        self.n_neighbors = int(n_neighbors)
        own = [_own_fields(m.obs_layout) for m in members]
        for i, o in enumerate(own[1:], start=1):
            if o != own[0]:
                raise ValueError(f"mixture member {i} ({members[i].config.scenario}) has the "
                                 f"observation fields {o}, member 0 has {own[0]}: every member "
                                 f"needs the same fields besides the neighbour slots "
                                 f"(obs_contract=True gives that)")
        self.obs_layout = _with_k(members[0].obs_layout, members[0].config.n_neighbors,
                                  self.n_neighbors, self.dim)
        width = next(reversed(self.obs_layout.values())).stop
        self._index = [_pad_index(m.obs_layout, self.obs_layout, k, self.n_neighbors, self.dim)
                       for m, k in zip(members, ks)]
        sizes = [m.num_envs for m in members]
        self._bounds = np.concatenate([[0], np.cumsum(sizes)]).astype(int)
        self.member_of = np.repeat(np.arange(len(members)), sizes)
        self.n_flocks = sum(m.n_flocks for m in members)
        self.render_mode = None
        obs_space = spaces.Box(-np.inf, np.inf, (width,), np.float32)
        super().__init__(int(self._bounds[-1]), obs_space, members[0].action_space)

    def _pad(self, m: int, obs: np.ndarray) -> np.ndarray:
        idx = self._index[m]
        if idx is None:
            return obs
        out = np.zeros(obs.shape[:-1] + (idx.size,), dtype=np.float32)
        out[..., idx >= 0] = obs[..., idx[idx >= 0]]
        return out

    def seed(self, seed: int | None = None):
        if seed is None:
            seed = int(np.random.SeedSequence().generate_state(1)[0])
        seed = check_seed(seed)
        out, start = [], seed
        for m in self.members:
            out += m.seed(start)
            start += m.n_flocks
        return out

    def reset(self) -> np.ndarray:
        obs = np.concatenate([self._pad(i, m.reset()) for i, m in enumerate(self.members)])
        self.reset_infos = [{} for _ in range(self.num_envs)]
        return obs

    def step_async(self, actions: np.ndarray) -> None:
        a = as_actions(actions, (self.num_envs, self.dim), rows="slots")
        for i, m in enumerate(self.members):
            m.step_async(a[self._bounds[i]:self._bounds[i + 1]])

    def step_wait(self):
        obs, rewards, dones, infos = [], [], [], []
        for i, m in enumerate(self.members):
            o, r, d, info = m.step_wait()
            obs.append(self._pad(i, o))
            rewards.append(r)
            dones.append(d)
            if self._index[i] is not None:
                info = [dict(x, terminal_observation=self._pad(i, x["terminal_observation"]))
                        if "terminal_observation" in x else x for x in info]
            infos += info
        return np.concatenate(obs), np.concatenate(rewards), np.concatenate(dones), infos

    def close(self) -> None:
        for m in self.members:
            m.close()

    def get_images(self) -> list:
        """The members' frames, one per flock, in member order."""
        return [frame for m in self.members for frame in m.get_images()]

    def _slots(self, indices) -> list:
        if indices is None:
            return list(range(self.num_envs))
        return [indices] if isinstance(indices, int) else list(indices)

    def get_attr(self, attr_name: str, indices=None) -> list:
        return [getattr(self.members[self.member_of[i]], attr_name) for i in self._slots(indices)]

    def set_attr(self, attr_name: str, value, indices=None) -> None:
        for m in sorted({int(self.member_of[i]) for i in self._slots(indices)}):
            setattr(self.members[m], attr_name, value)

    def env_method(self, method_name: str, *method_args, indices=None, **method_kwargs) -> list:
        slots = self._slots(indices)
        results = {m: getattr(self.members[m], method_name)(*method_args, **method_kwargs)
                   for m in sorted({int(self.member_of[i]) for i in slots})}
        return [results[int(self.member_of[i])] for i in slots]

    def env_is_wrapped(self, wrapper_class, indices=None) -> list:
        return [False] * len(self._slots(indices))


def _own_fields(layout: dict) -> list:
    """The (name, size) of the non-neighbour fields, with the neighbour block's place."""
    return [(n, s.stop - s.start) if n not in NEIGHBOR_FIELDS else (n, None)
            for n, s in layout.items()]


def _with_k(layout: dict, k: int, k_new: int, dim: int) -> dict:
    """``layout`` (K = ``k``) with ``k_new`` neighbour slots."""
    out, start = {}, 0
    for name, s in layout.items():
        size = s.stop - s.start
        if name in NEIGHBOR_FIELDS:
            size = (dim if name.endswith(("_pos", "_vel")) else 1) * k_new
        out[name] = slice(start, start + size)
        start += size
    return out


def _pad_index(src: dict, dst: dict, k_src: int, k_dst: int, dim: int):
    """Index into a ``src`` observation for each entry of a ``dst`` one (-1: an empty
    slot's 0), or None when they are the same layout."""
    if k_src == k_dst:
        return None
    size = next(reversed(dst.values())).stop
    index = np.full(size, -1, dtype=np.int64)
    for name, d in dst.items():
        s = src[name]
        n = s.stop - s.start
        index[d.start:d.start + n] = np.arange(s.start, s.stop)
    return index
