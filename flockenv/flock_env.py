"""PettingZoo parallel environment of a delayed, noisy quadcopter flock."""

from __future__ import annotations

import difflib
import math
import warnings
from collections.abc import Mapping

import gymnasium
import numpy as np
from gymnasium import spaces
from pettingzoo import ParallelEnv
from pettingzoo.utils.conversions import parallel_to_aec_wrapper
from pettingzoo.utils.wrappers import OrderEnforcingWrapper

from flockenv import docs
from flockenv.config import LENGTH_MAX, TIME_MAX, FlockConfig
from flockenv.engine import INT_METRICS, BatchedFlock, as_actions, check_seed, episode_seed
from flockenv.config import make_config
from flockenv.sim import memory

__all__ = ["FlockEnv", "parallel_env", "env"]


class FlockEnv(ParallelEnv):
    """A flock of quadcopters with the imperfections of Vásárhelyi et al. (2014).

    Each agent ``drone_i`` is a copter flying in the horizontal plane.  Every
    ``dt_decision`` seconds each agent chooses a desired velocity; its velocity
    controller follows it with relaxation time ``tau_ctrl`` and acceleration cap
    ``a_max`` under velocity noise.  Agents see their own GPS fix (time-correlated
    error, updated at ``gps_rate``) and what their neighbours broadcast: GPS fixes
    that arrive ``comm_delay +- comm_jitter`` seconds late, only from within
    ``comm_range``, and may be lost.

    ## Action Space
    ``Box(-1, 1, (dim,), float32)`` per agent: the desired velocity divided by
    ``v_max`` in the world frame.  Its norm is clipped to 1 (so the desired speed
    is at most ``v_max``).  It is held for the whole decision interval.

    ## Observation Space
    ``Box(-inf, inf, (obs_dim,), float32)`` per agent; ``env.obs_layout`` maps each
    field to its slice.  With ``D = dim`` and ``K = n_neighbors`` slots (default
    ``n_agents - 1``: no heard neighbour is dropped), the fields the config enables, in
    this order (only messages younger than ``comm_timeout`` are shown; neighbour fields are
    field-major: ``obs[env.obs_layout["neighbor_rel_pos"]].reshape(K, D)``):

    <observation table>

    ## Rewards
    Per agent, the sum of these terms (each in ``infos[agent]["reward_terms"]``):

    <reward table>

    ## Infos
    ``infos[agent]`` holds the flock metrics of the step (true states): ``time``,
    ``phi`` (eq. 10), ``phi_local``, ``collisions`` (collision events in the step),
    ``in_collision`` (pairs in collision now), ``collision_time`` (pair-seconds),
    ``agents_in_collision``, ``nn_mean``, ``nn_std``, ``n_outside``, ``max_outside``,
    ``n_clusters``, ``largest_cluster``, ``mean_speed``; and of the agent:
    ``agent_collisions`` and ``reward_terms``.  At the last step ``infos[agent]
    ["episode"]`` holds the episode summary (``engine.SUMMARY_METRICS``).

    ## Starting State
    Copters start on a lattice of spacing ``init_spacing`` (uniform jitter
    ``init_jitter`` x spacing) around ``init_center`` (default: the arena centre, or
    the target's start), each with speed ``init_speed`` in a random direction.
    GPS errors start from their stationary distribution.

    ## Episode End
    Truncation after ``max_seconds`` of simulated time (``max_seconds /
    dt_decision`` steps).  Collisions are counted, not resolved, and do not end the
    episode.  An agent terminates only when a ``lost`` fault takes its copter out
    (``faults``, ``fault_lost_fraction``, ``fault_rate_lost``): it then leaves
    ``env.agents`` with ``infos[agent]["lost"] = True`` and its teammates fly on.

    ## Arguments
    ``parallel_env(scenario="flocking", render_mode=None, config=None, max_cycles=None,
    **overrides)``:
    ``scenario`` is one of :func:`flockenv.list_scenarios`; ``config`` a
    :class:`FlockConfig` to use instead of the scenario's; ``overrides`` are flat
    config keys (all listed by :func:`flockenv.config.flat_keys`), e.g.
    ``n_agents``, ``max_seconds``, ``dt_physics``, ``dt_decision``, ``tau_ctrl``,
    ``a_max``, ``v_max``, ``noise_sigma``, ``gps_sigma``, ``gps_vel_sigma``,
    ``gps_tau``, ``gps_rate``, ``comm_range``, ``comm_delay``, ``comm_jitter``,
    ``comm_rate``, ``comm_timeout``, ``packet_loss``, ``packet_loss_exponent``,
    ``outage_rate``, ``r_collision``, ``arena_shape``, ``arena_size``,
    ``target_kind``, ``target_speed``, ``r0``, ``v_flock``, ``n_neighbors``,
    ``w_phi``, ``w_collision``, ...  Invalid values raise ``ValueError`` naming the
    parameter and its allowed range.

    ``max_cycles`` (PettingZoo's name, as in its ``max_cycles_test``) is the episode's
    length in decisions: it sets ``max_seconds = max_cycles * dt_decision`` (with the
    ``dt_decision`` of the config).  Giving ``max_seconds`` too is allowed only when the two
    agree; otherwise it is a ``ValueError``.

    ``state()`` returns the true positions then the true velocities of all agents,
    agent-major, flattened (``2 * n_agents * dim`` float32, like the observations).

    ## Rendering
    ``render_mode="rgb_array"``: ``render()`` returns a 480 x 480 x 3 uint8 top-down
    frame of the true state (arena, obstacles, target and path, copters with velocity
    arrows, collision circles, communication links, a readout of time, Phi and
    collisions), drawn by ``env.renderer``, a :class:`flockenv.render.Renderer` whose
    ``world_to_pixel`` gives the mapping.  ``render_mode="human"`` shows the same
    frame in a window (pygame, or an interactive matplotlib backend) at each
    ``render()`` call, paced to real time, and returns None; where no window can open
    (no display, no toolkit) the constructor warns once and the frames are drawn but not
    shown (:class:`flockenv.render.HumanWindow`).  ``env.render_links = False`` hides the
    communication links.  With ``render_mode=None``, ``render()`` warns and returns None.
    """

    metadata = {"name": "flockenv_v0", "render_modes": ["rgb_array", "human"], "render_fps": 5,
                "is_parallelizable": True}

    def __init__(self, scenario: str = "flocking", render_mode: str | None = None,
                 config: FlockConfig | None = None, max_cycles: int | None = None, **overrides):
        if config is None:
            config = make_config(scenario, **overrides)
        elif not isinstance(config, FlockConfig):
            raise ValueError(f"config must be a FlockConfig (got {type(config).__name__})")
        elif overrides:
            config = config.replace(**overrides)
        if max_cycles is not None:
            config = _with_max_cycles(config, max_cycles, overrides.get("max_seconds"))
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise ValueError(f"render_mode must be None or one of {self.metadata['render_modes']} "
                             f"(got {render_mode!r})")
        self.render_mode = render_mode
        self.config = config
        self.core = BatchedFlock(config, batch_size=1)
        memory.check(self.core.sim, memory.Interface(obs_dim=self.core.obs_dim, per_agent=True))
        self.metadata = {**self.metadata, "render_fps": 1.0 / config.physics.dt_decision}
        self.render_links = True   # draw the communication links
        self.renderer = self._window = None
        if render_mode is not None:
            from flockenv import render

            self.renderer = render.Renderer(self.core)
            if render_mode == "human":
                self._window = render.HumanWindow(f"flockenv: {config.scenario}",
                                                  self.metadata["render_fps"])
        self.obs_layout = dict(self.core.layout)
        n, d = config.n_agents, config.physics.dim
        self.possible_agents = [f"drone_{i}" for i in range(n)]
        self._index = {a: i for i, a in enumerate(self.possible_agents)}
        self.agents: list[str] = []
        self.observation_spaces = {
            a: spaces.Box(-np.inf, np.inf, (self.core.obs_dim,), np.float32) for a in self.possible_agents}
        self.action_spaces = {
            a: spaces.Box(-1.0, 1.0, (d,), np.float32) for a in self.possible_agents}
        self.state_space = spaces.Box(-np.inf, np.inf, (2 * n * d,), np.float32)
        self._root: np.random.SeedSequence | None = None
        self._episode = 0
        self._obs: np.ndarray | None = None

    # ------------------------------------------------------------------ spaces
    def _check_agent(self, agent) -> str:
        if agent not in self._index:
            raise ValueError(f"unknown agent {agent!r}; agents are drone_0 ... "
                             f"drone_{len(self.possible_agents) - 1}")
        return agent

    def observation_space(self, agent):
        return self.observation_spaces[self._check_agent(agent)]

    def action_space(self, agent):
        return self.action_spaces[self._check_agent(agent)]

    # -------------------------------------------------------------------- api
    #: the keys ``reset(options=...)`` accepts
    RESET_OPTIONS = ("positions", "velocities")

    def reset(self, seed: int | None = None, options: dict | None = None):
        """Start an episode.  ``options`` may hold ``positions`` and ``velocities``
        ((n_agents, dim) arrays, m and m/s) to replace the random start; any other key
        is an error."""
        options = {} if options is None else options
        if not isinstance(options, Mapping):
            raise ValueError(f"options must be a dict or None (got {type(options).__name__})")
        self._check_options(options)
        start = [self._start_option(options, k) for k in self.RESET_OPTIONS]
        root, episode = self._root, self._episode
        if seed is not None:
            seed = check_seed(seed)
            root, episode = np.random.SeedSequence(seed), 0
        elif root is None:
            root, episode = np.random.SeedSequence(), 0
        obs = self.core.reset([episode_seed(root, episode)], *start)  # validates the options
        self._root, self._episode = root, episode + 1
        if seed is not None:
            for i, a in enumerate(self.possible_agents):
                self.observation_spaces[a].seed(int(seed) + i)
                self.action_spaces[a].seed(int(seed) + i)
        self.agents = list(self.possible_agents)
        self._obs = obs[0]
        return self._dict(self._obs), {a: {} for a in self.agents}

    def step(self, actions):
        if self._obs is None:
            raise RuntimeError("step() called before reset(); call reset() first")
        if not self.agents:
            raise RuntimeError("step() called after the episode ended; call reset() first")
        act = self._actions(actions)
        tr = self.core.step(act[None])
        obs = tr.obs[0]
        self._obs = obs
        # the flock's metrics of this step, as Python numbers (counts as int)
        flock = {k: int(v) if k in INT_METRICS else v
                 for k, v in zip(tr.metric_names, tr.table[0].tolist())}
        terms = list(zip(*[v[0].tolist() for v in tr.terms.values()]))  # [agent][term]
        collisions = tr.agent_collisions[0].tolist()
        reward = tr.reward[0].tolist()
        truncated = bool(tr.truncated[0])
        agents, ix = self.agents, self._index
        lost = {a: bool(tr.terminated[0, ix[a]]) for a in agents}
        last = bool(tr.over[0])
        summary = self.core.stats.summary(0) if last else None
        infos = {}
        for a in agents:
            i = ix[a]
            info = dict(flock)
            info["agent_collisions"] = collisions[i]
            info["reward_terms"] = dict(zip(tr.terms, terms[i]))
            if lost[a]:
                info["lost"] = True
            if summary is not None:
                info["episode"] = dict(summary)
            infos[a] = info
        rewards = {a: reward[ix[a]] for a in agents}
        terminations = lost
        truncations = {a: truncated and not lost[a] for a in agents}
        observations = self._dict(obs)
        self.agents = [] if truncated else [a for a in agents if not lost[a]]
        return observations, rewards, terminations, truncations, infos

    def _actions(self, actions) -> np.ndarray:
        """Validate the action dict completely before anything changes; (N, D) array."""
        if not isinstance(actions, Mapping):
            raise ValueError(f"actions must be a dict {{agent: action}} (got {type(actions).__name__})")
        live = self.agents
        if len(actions) != len(live) or not all(a in actions for a in live):
            self._check_agents(actions)
        d = self.config.physics.dim
        given = [actions[a] for a in live]
        try:  # the common case, real arrays, in one go; anything else is checked per agent
            if not all(isinstance(x, np.ndarray) and x.dtype.kind in "iuf" for x in given):
                raise ValueError
            x = as_actions(given, (len(live), d))
        except ValueError:
            x = np.stack([self._action(a, actions[a]) for a in live])
        if len(live) == len(self.possible_agents):  # every copter flies, in index order
            return x
        out = np.zeros((len(self.possible_agents), d))
        out[[self._index[a] for a in live]] = x
        return out

    def _action(self, agent: str, action) -> np.ndarray:
        """The action of one agent as a ``(dim,)`` float array, or a ``ValueError`` naming
        the agent and what is wrong."""
        return as_actions(action, (self.config.physics.dim,), f"action for {agent}")

    def _check_agents(self, actions: Mapping) -> None:
        """The ValueError of an action dict whose agents are not exactly ``self.agents``."""
        unknown = [a for a in actions if a not in self._index]
        if unknown:
            raise ValueError(f"unknown agent(s) {unknown!r} in actions; live agents are "
                             f"drone_0 ... drone_{len(self.possible_agents) - 1}")
        gone = [a for a in actions if a not in self.agents]
        if gone:
            raise ValueError(f"agent(s) {gone!r} are no longer flying (lost); act only for "
                             "env.agents")
        missing = [a for a in self.agents if a not in actions]
        if missing:
            raise ValueError(f"actions missing for agent(s) {missing!r}: every live agent must act")

    def _check_options(self, options: Mapping) -> None:
        """A key close to an option's name is a misspelling (an error); any other key is
        not ours (tools and wrappers pass their own; PettingZoo's API test does) and is
        ignored with a warning."""
        for k in options:
            if k in self.RESET_OPTIONS:
                continue
            close = difflib.get_close_matches(str(k), self.RESET_OPTIONS, n=1, cutoff=0.8)
            if close:
                raise ValueError(f"unknown reset option {k!r}; did you mean {close[0]!r}? "
                                 f"(options are {list(self.RESET_OPTIONS)})")
            warnings.warn(f"reset option {k!r} is not one of {list(self.RESET_OPTIONS)}; it is "
                          "ignored", stacklevel=3)

    def _start_option(self, options: Mapping, key: str):
        """``options[key]`` as a (1, N, D) array, or None; raises naming the key."""
        if options.get(key) is None:
            return None
        shape = (self.config.n_agents, self.config.physics.dim)
        a = as_actions(options[key], shape, f"options[{key!r}]")
        if np.abs(a).max(initial=0.0) > LENGTH_MAX:
            raise ValueError(f"options[{key!r}] must lie in [-{LENGTH_MAX:g}, {LENGTH_MAX:g}]")
        return a[None]

    def _dict(self, obs: np.ndarray) -> dict:
        return {a: obs[self._index[a]] for a in self.agents}

    def observe(self, agent):
        return self._obs[self._index[self._check_agent(agent)]]

    def state(self) -> np.ndarray:
        if self._obs is None:
            raise RuntimeError("state() called before reset(); call reset() first")
        st, n = self.core.state, self.config.n_agents
        return np.concatenate([st.pos[0, :n].ravel(), st.vel[0, :n].ravel()]).astype(np.float32)

    def render(self):
        """The frame of the true state (``rgb_array``), or show it (``human``; returns None)."""
        if self.render_mode is None:
            gymnasium.logger.warn("render() called without a render_mode; make the env with "
                                  "render_mode='rgb_array' or 'human' to get frames")
            return None
        if self._obs is None:
            raise RuntimeError("render() called before reset(); call reset() first")
        frame = self.renderer.frame(0, links=self.render_links)
        if self._window is None:
            return frame
        self._window.show(frame)
        return None

    def close(self):
        if self._window is not None:
            self._window.close()


def _with_max_cycles(config: FlockConfig, max_cycles, max_seconds) -> FlockConfig:
    """``config`` with episodes of ``max_cycles`` decisions; ``max_seconds``, if the caller
    gave it as well, must say the same."""
    if isinstance(max_cycles, (bool, np.bool_)) or not isinstance(max_cycles, (int, np.integer)) \
            or max_cycles < 1:
        raise ValueError(f"max_cycles must be an integer >= 1 (got {max_cycles!r})")
    dt = config.physics.dt_decision
    most = math.floor(TIME_MAX / dt + 1e-9)  # max_seconds' bound, in decisions
    if max_cycles > most:
        raise ValueError(f"max_cycles must be an integer in [1, {most}]: max_seconds = max_cycles "
                         f"* dt_decision is at most {TIME_MAX:g} s (dt_decision={dt:g})")
    seconds = int(max_cycles) * dt
    if max_seconds is not None and not math.isclose(float(max_seconds), seconds, rel_tol=1e-9):
        raise ValueError(f"max_cycles={max_cycles} and max_seconds={max_seconds:g} disagree: "
                         f"max_cycles sets max_seconds = max_cycles * dt_decision = {seconds:g} "
                         f"(dt_decision={dt:g}); give one of them")
    return config.replace(max_seconds=seconds)


def _indented(table: str) -> str:
    return table.replace("\n", "\n    ")


FlockEnv.__doc__ = FlockEnv.__doc__.replace("<observation table>", _indented(docs.observation_table())) \
    .replace("<reward table>", _indented(docs.reward_table()))


def parallel_env(scenario: str = "flocking", render_mode: str | None = None,
                 config: FlockConfig | None = None, max_cycles: int | None = None,
                 **overrides) -> FlockEnv:
    """The PettingZoo parallel env of ``scenario`` (see :class:`FlockEnv`; ``max_cycles``
    is the episode's length in decisions)."""
    return FlockEnv(scenario=scenario, render_mode=render_mode, config=config,
                    max_cycles=max_cycles, **overrides)


def env(scenario: str = "flocking", render_mode: str | None = None,
        config: FlockConfig | None = None, max_cycles: int | None = None, **overrides):
    """The AEC form of :func:`parallel_env`, for PettingZoo tools that need it.  Each agent's
    action is checked at its own ``step`` (as the parallel env checks it): a bad one raises
    ``ValueError`` there and is not kept, so the agent can step again with a valid one."""
    return OrderEnforcingWrapper(_AECFlockEnv(
        parallel_env(scenario, render_mode, config, max_cycles, **overrides)))


class _AECFlockEnv(parallel_to_aec_wrapper):
    """PettingZoo's AEC form of a parallel env, checking each action as it is given."""

    def step(self, action):
        agent = self.agent_selection
        if self.terminations[agent] or self.truncations[agent]:
            if action is not None:
                raise ValueError(f"{agent} is done (terminated or truncated): its step takes "
                                 f"None (got {action!r})"[:300])
        else:
            self.env._action(agent, action)
        super().step(action)
