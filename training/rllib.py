"""Train one policy shared by every copter with PPO on RLlib (Ray's new API stack).

    flockenv train --algo rllib-ppo --timesteps 2000000 --seed 0 --out runs/rllib-ppo-flocking

Reads top to bottom like :mod:`training.train`: the environment, the observation
filter, the flock metrics, the PPO config, learning, saving.  The run folder then
holds ``checkpoint/`` (the RLlib algorithm checkpoint: the shared RLModule, its
optimiser, the observation filter, the counters), ``run.json`` (the same keys as
the stable-baselines3 path), ``progress.csv`` (one row per iteration, with the
flock's Φ and collisions) and ``curve.png``.  ``flockenv evaluate`` / ``flockenv
compare`` load it with :class:`training.policy.RLlibPolicy`; ``--resume``
continues from the checkpoint.

RLlib writes its checkpoints with pickle (``class_and_ctor_args.pkl``, ``*state.pkl``),
and loading one can run any code in it.  So the run folder also holds
``policy.npz`` (:mod:`flockenv.training.runfolder`): the module's weights and the
observation filter's statistics as plain arrays, with the module's architecture in
``run.json`` (``policy``); evaluation rebuilds the module's actor from those with
torch alone (:mod:`flockenv.training.rllib_files`), so the run folder flies where
RLlib is not installed.  ``--resume``
restores the whole algorithm from ``checkpoint/`` and so needs ``--trust-pickles``
(``TrainArgs.trust``).

Every copter is an agent of :class:`ray.rllib.env.wrappers.pettingzoo_env.
ParallelPettingZooEnv` over :func:`flockenv.parallel_env` and all of them map to
one RLModule (``shared``), so, as in the stable-baselines3 path, one policy learns
from every agent.  TrainArgs maps onto RLlib as follows: ``gamma``, ``gae_lambda``
(lambda_), ``learning_rate`` (lr), ``clip_range`` (clip_param), ``n_epochs``
(num_epochs), ``batch_size`` (minibatch_size, agent-steps), ``ent_coef``
(entropy_coeff), ``net_arch`` (separate policy and value networks, tanh),
``seed``; an update takes ``num_envs x n_steps x n_agents`` agent-steps, from
``num_envs`` flocks spread over the env runners (a ``batch_size`` above that is
the whole batch, as in stable-baselines3).  The rest is set to the
stable-baselines3 defaults, so that the two paths differ in the framework rather
than in the algorithm: no KL penalty, value-loss weight 0.5, no value clipping,
global gradient-norm clip 0.5, a state-independent log-std.  Two differences
remain: the log-std starts at 0 (``log_std_init`` has no RLlib equivalent), and,
with ``normalize``, observations go through :class:`SharedObsFilter` (running
mean and std over all agents, the formula of stable-baselines3's VecNormalize)
while rewards are scaled by the fixed factor ``1 - gamma`` rather than by a
running estimate, which keeps the discounted returns the value net learns of
order one.  ``progress.csv`` reports the unscaled return.

``num_env_runners`` remote EnvRunner actors sample (0: the driver samples
itself); ``address`` joins an existing Ray cluster (``ray start --head`` on one
machine, ``ray start --address=HEAD:6379`` on the others; each needs this
package installed), so the env runners can live on other machines.  Without it a
local Ray instance is started and stopped again.

Determinism: seed, config, ``num_envs`` and ``num_env_runners`` fix a run.  The
initial weights, every flock's episodes (see :class:`FlockRLlibEnv`), each env
runner's exploration noise (its torch generator is seeded with ``seed + w``), the
order of agents in every batch and the minibatch shuffling are all seeded, and
sampling is synchronous (runners' samples are joined in runner order; the
observation statistics are merged after each iteration, before the next
sample).  So two runs with the same arguments on the same machine give identical
weights and filter statistics (tested in one process with 0 env runners;
checked by hand in separate processes with 0, 1 and 2).  Not deterministic: a different number of
env runners or flocks per runner (another split of seeds and batches), another
machine or torch build (floating-point), and a remote runner that is lost or
exceeds RLlib's sample timeout (60 s), since its samples are then dropped or a
restarted runner begins anew.

Over 500 lines because it reads top to bottom as one training script (the environment,
the filter, the metrics, the config, learning, saving, the safe policy file).
"""

from __future__ import annotations

import contextlib
import csv
import dataclasses
import logging
import math
import sys
import time
from pathlib import Path

import gymnasium
import numpy as np
from ray.rllib.callbacks.callbacks import RLlibCallback
from ray.rllib.connectors.connector_v2 import ConnectorV2
from ray.rllib.env.wrappers.pettingzoo_env import ParallelPettingZooEnv

__all__ = ["ENV_NAME", "MODULE_ID", "CHECKPOINT", "FlockRLlibEnv", "SharedObsFilter",
           "train_rllib", "module_path", "filter_path", "quiet_rllib", "build_module",
           "mean_action", "policy_groups", "export_policy"]

ENV_NAME = "flockenv"
MODULE_ID = "shared"         # the one RLModule every copter maps to
CHECKPOINT = "checkpoint"    # folder of the algorithm checkpoint inside the run folder
DEFAULT_ENV_RUNNERS = 1      # see TrainArgs.num_env_runners
FLOCK_KEYS = ("phi_mean", "collision_events", "collision_ratio", "nn_mean", "outside_fraction",
              "mean_speed")


# 1. The environment: the PettingZoo parallel env of one flock, as an RLlib MultiAgentEnv.
class FlockRLlibEnv(ParallelPettingZooEnv):
    """``ParallelPettingZooEnv`` over ``flockenv.parallel_env(scenario, **overrides)``.

    ``env_config`` holds ``scenario``, ``overrides``, ``reward_scale`` (rewards are
    multiplied by it; 1 leaves them alone), and ``seed`` and ``flocks_per_runner``:
    RLlib resets flock i of env runner w with seed ``seed + w + i``, so runners
    would fly the same episodes; this env flies those of ``parallel_env`` reset
    with ``seed + w * flocks_per_runner + i`` instead, distinct across runners
    (w = 0 is the driver, remote runners count from 1).  RLlib sees copter
    ``drone_i`` as agent ``i``: RLlib orders the agents of a step (and so the rows
    of its batches, which copter draws which exploration noise, and the
    minibatches) by iterating over sets of agent IDs, and the order of a set of
    strings changes with every process's hash seed while that of small integers
    does not.  The episode ends (``__all__``) exactly when the flock env's does: at
    the time limit, or once every copter is lost, also when a copter is lost at the
    last step.
    """

    def __init__(self, env_config: dict):
        import flockenv

        self.reward_scale = float(env_config.get("reward_scale", 1.0))
        self.base_seed, self.flocks = env_config.get("seed"), env_config.get("flocks_per_runner", 1)
        self.runner = getattr(env_config, "worker_index", 0)     # an EnvContext inside RLlib
        super().__init__(flockenv.parallel_env(env_config["scenario"],
                                               **env_config.get("overrides", {})))
        self.names = list(self.par_env.possible_agents)          # index -> drone name
        self.index = {name: i for i, name in enumerate(self.names)}
        self.agents = self.possible_agents = list(range(len(self.names)))
        self.observation_spaces = {i: self.par_env.observation_space(n)
                                   for i, n in enumerate(self.names)}
        self.action_spaces = {i: self.par_env.action_space(n) for i, n in enumerate(self.names)}
        self.observation_space = gymnasium.spaces.Dict(self.observation_spaces)
        self.action_space = gymnasium.spaces.Dict(self.action_spaces)

    def _ids(self, d: dict) -> dict:
        return {self.index[a]: v for a, v in d.items()}

    def reset(self, *, seed=None, options=None):
        if seed is not None and self.base_seed is not None:
            i = seed - self.base_seed - self.runner           # this env's place in its runner
            if 0 <= i < self.flocks:
                seed = self.base_seed + self.runner * self.flocks + i
        obs, infos = self.par_env.reset(seed=seed, options=options)
        return self._ids(obs), self._ids(infos)

    def step(self, action_dict):
        actions = {self.names[i]: a for i, a in action_dict.items()}
        obs, rewards, terminated, truncated, infos = (
            self._ids(d) for d in self.par_env.step(actions))
        over = not self.par_env.agents
        terminated["__all__"] = over and all(terminated.values())
        truncated["__all__"] = over and not terminated["__all__"]
        if self.reward_scale != 1.0:
            rewards = {a: r * self.reward_scale for a, r in rewards.items()}
        return obs, rewards, terminated, truncated, infos


def make_env(env_config: dict) -> FlockRLlibEnv:
    return FlockRLlibEnv(env_config)


# 2. Observation normalisation: one running mean / std for all copters.
class SharedObsFilter(ConnectorV2):
    """Env-to-module connector: normalises every agent's observation with running
    statistics shared by all agents (one policy, one normaliser, as VecNormalize
    pools all slots), ``clip((x - mean) / sqrt(var + 1e-8), -clip, clip)``.

    Statistics are updated with every new observation while sampling (when
    ``update`` is set) and then applied; the learner trains on the normalised
    observations stored in the episodes.  Each env runner keeps what it saw since
    the last synchronisation apart (``delta``) so that merging the runners' states
    counts every observation exactly once.  :meth:`normalize` is the function the
    evaluated policy applies too.
    """

    EPSILON = 1e-8

    def __init__(self, input_observation_space=None, input_action_space=None, *,
                 clip: float = 10.0, update: bool = True, **kwargs):
        super().__init__(input_observation_space, input_action_space, **kwargs)
        self.clip, self.update = float(clip), bool(update)
        self.total = self.delta = None    # (count, mean, M2) of all / of new observations

    def _shape(self) -> tuple:
        space = self.input_observation_space
        spaces = getattr(space, "spaces", None)
        return tuple(next(iter(spaces.values())).shape if spaces else space.shape)

    def _ensure(self) -> None:
        if self.total is None:
            zero = (0, np.zeros(self._shape()), np.zeros(self._shape()))
            self.total, self.delta = zero, (0, zero[1].copy(), zero[2].copy())

    @staticmethod
    def _combine(a, b):
        """Chan et al.'s merge of two (count, mean, M2) summaries."""
        (na, ma, qa), (nb, mb, qb) = a, b
        if nb == 0:
            return a
        if na == 0:
            return b
        n = na + nb
        d = mb - ma
        return n, ma + d * (nb / n), qa + qb + d * d * (na * nb / n)

    @staticmethod
    def _summary(x: np.ndarray):
        m = x.mean(axis=0)
        return x.shape[0], m, ((x - m) ** 2).sum(axis=0)

    @property
    def mean(self) -> np.ndarray:
        self._ensure()
        return self.total[1]

    @property
    def var(self) -> np.ndarray:
        self._ensure()
        n, _, q = self.total
        return q / n if n > 0 else np.ones_like(q)

    @property
    def count(self) -> int:
        self._ensure()
        return int(self.total[0])

    def normalize(self, x: np.ndarray) -> np.ndarray:
        """(M, obs_dim) raw observations -> the normalised ones the module sees (float32)."""
        x = np.asarray(x, dtype=np.float64)
        y = (x - self.mean) / np.sqrt(self.var + self.EPSILON)
        return np.clip(y, -self.clip, self.clip).astype(np.float32)

    def __call__(self, *, rl_module, batch, episodes, explore=None, persistent_data=None,
                 **kwargs):
        self._ensure()
        agent_episodes = list(self.single_agent_episode_iterator(episodes))
        if not agent_episodes:
            return batch
        x = np.stack([e.get_observations(-1) for e in agent_episodes]).astype(np.float64)
        if self.update:
            new = self._summary(x)
            self.total = self._combine(self.total, new)
            self.delta = self._combine(self.delta, new)
        for e, row in zip(agent_episodes, self.normalize(x)):
            e.set_observations(at_indices=-1, new_data=row)
        return batch

    def get_state(self, components=None, *, not_components=None, **kwargs) -> dict:
        self._ensure()
        return {"total": _pack(self.total), "delta": _pack(self.delta), "clip": self.clip}

    def set_state(self, state: dict) -> None:
        self.total, self.delta = _unpack(state["total"]), _unpack(state["delta"])
        self.clip = float(state["clip"])

    def merge_states(self, states: list) -> dict:
        """This (driver-side) filter's statistics plus every runner's new observations."""
        self._ensure()
        total = self.total
        for s in states:
            total = self._combine(total, _unpack(s["delta"]))
        self.total = total
        self.delta = (0, np.zeros_like(total[1]), np.zeros_like(total[2]))
        return self.get_state()


def _pack(summary) -> dict:
    n, m, q = summary
    return {"count": int(n), "mean": np.asarray(m, dtype=np.float64).tolist(),
            "m2": np.asarray(q, dtype=np.float64).tolist()}


def _unpack(d: dict):
    return (int(d["count"]), np.asarray(d["mean"], dtype=np.float64),
            np.asarray(d["m2"], dtype=np.float64))


# 3. Flock metrics: each finished episode's summary, summed per iteration (means below).
class FlockMetrics(RLlibCallback):
    def on_episode_end(self, *, episode, metrics_logger=None, **kwargs) -> None:
        infos = episode.get_infos(-1)
        summary = next((i["episode"] for i in infos.values() if "episode" in i), None)
        if summary is None or metrics_logger is None:
            return
        metrics_logger.log_value(("flock", "episodes"), 1, reduce="sum")
        for k in FLOCK_KEYS:
            metrics_logger.log_value(("flock", k), float(summary[k]), reduce="sum")


# 4. The PPO config: one shared module, TrainArgs' hyper-parameters (module docstring).
def build_config(args, config):
    """The PPOConfig of a run of ``args`` (TrainArgs) on flocks of ``config``."""
    from ray.rllib.algorithms.ppo import PPOConfig
    from ray.rllib.core.rl_module.default_model_config import DefaultModelConfig

    runners = args.num_env_runners
    per_runner = math.ceil(args.num_envs / max(runners, 1))
    batch = args.num_envs * args.n_steps * config.n_agents
    env_config = {"scenario": args.scenario, "overrides": dict(args.overrides),
                  "reward_scale": (1.0 - args.gamma) if args.normalize else 1.0,
                  "seed": args.seed, "flocks_per_runner": per_runner}
    return (
        PPOConfig()
        .environment(ENV_NAME, env_config=env_config)
        .multi_agent(policies={MODULE_ID}, policy_mapping_fn=_to_shared,
                     count_steps_by="agent_steps")
        .env_runners(num_env_runners=runners, num_envs_per_env_runner=per_runner,
                     env_to_module_connector=_obs_filter if args.normalize else None)
        .training(train_batch_size_per_learner=batch,
                  minibatch_size=min(args.batch_size, batch), num_epochs=args.n_epochs,
                  lr=args.learning_rate, gamma=args.gamma, lambda_=args.gae_lambda,
                  clip_param=args.clip_range, entropy_coeff=args.ent_coef,
                  use_kl_loss=False, vf_loss_coeff=0.5, vf_clip_param=float("inf"),
                  grad_clip=0.5, grad_clip_by="global_norm")
        .rl_module(model_config=DefaultModelConfig(
            fcnet_hiddens=list(args.net_arch), fcnet_activation="tanh",
            vf_share_layers=False, free_log_std=True))
        .callbacks(FlockMetrics)
        .debugging(seed=args.seed, log_level="ERROR")
        .reporting(metrics_num_episodes_for_smoothing=100)
    )


def _to_shared(agent_id, episode=None, **kwargs) -> str:
    return MODULE_ID


def _obs_filter(env=None, spaces=None, device=None) -> SharedObsFilter:
    return SharedObsFilter()


@contextlib.contextmanager
def quiet_rllib():
    """Hide RLlib's notices about its own API changes (new API stack, deprecated
    internal constructors) for the duration; warnings about our use stay visible."""
    loggers = [logging.getLogger(n) for n in ("ray.rllib", "ray._common.deprecation")]
    levels = [lg.level for lg in loggers]
    for lg in loggers:
        lg.setLevel(logging.ERROR)
    try:
        yield
    finally:
        for lg, level in zip(loggers, levels):
            lg.setLevel(level)


def module_path(checkpoint) -> Path:
    """Where the shared RLModule lies inside an algorithm checkpoint."""
    from ray.rllib.core import COMPONENT_LEARNER, COMPONENT_LEARNER_GROUP, COMPONENT_RL_MODULE

    return (Path(checkpoint) / COMPONENT_LEARNER_GROUP / COMPONENT_LEARNER / COMPONENT_RL_MODULE
            / MODULE_ID)


def filter_path(checkpoint) -> Path:
    """Where the observation filter lies inside an algorithm checkpoint."""
    from ray.rllib.core import COMPONENT_ENV_RUNNER, COMPONENT_ENV_TO_MODULE_CONNECTOR

    return (Path(checkpoint) / COMPONENT_ENV_RUNNER / COMPONENT_ENV_TO_MODULE_CONNECTOR
            / SharedObsFilter.__name__)


def build_module(arch: dict, source="run.json"):
    """A new shared RLModule of architecture ``arch`` (the ``policy`` record of
    :func:`flockenv.training.rllib_files.architecture`)."""
    from ray.rllib.algorithms.ppo.ppo_catalog import PPOCatalog
    from ray.rllib.algorithms.ppo.torch.default_ppo_torch_rl_module import DefaultPPOTorchRLModule
    from ray.rllib.core.rl_module.default_model_config import DefaultModelConfig

    from flockenv.training.rllib_files import check_architecture

    check_architecture(arch, source)
    model_config = dataclasses.asdict(DefaultModelConfig(
        fcnet_hiddens=arch["fcnet_hiddens"], fcnet_activation=arch["fcnet_activation"],
        vf_share_layers=arch["vf_share_layers"], free_log_std=arch["free_log_std"]))
    obs = gymnasium.spaces.Box(-np.inf, np.inf, tuple(arch["observation_shape"]), np.float32)
    act = gymnasium.spaces.Box(np.array(arch["action_low"], np.float32),
                               np.array(arch["action_high"], np.float32), dtype=np.float32)
    with quiet_rllib():
        return DefaultPPOTorchRLModule(observation_space=obs, action_space=act, inference_only=False,
                                       learner_only=False, model_config=model_config,
                                       catalog_class=PPOCatalog)


def mean_action(module):
    """The deterministic actor of an RLlib module: a function (M, obs) float32
    observations -> (M, dim) mean actions, by RLlib's own inference pass."""
    import torch
    from ray.rllib.core import Columns

    module.eval()
    dist = module.get_inference_action_dist_cls()

    def act(x: np.ndarray) -> np.ndarray:
        with torch.no_grad():
            out = module.forward_inference({Columns.OBS: torch.from_numpy(x)})
            mean = dist.from_logits(out[Columns.ACTION_DIST_INPUTS]).to_deterministic()
            return mean.sample().numpy()

    return act


def policy_groups(checkpoint: Path, normalize: bool) -> dict:
    """The groups of ``policy.npz`` from an algorithm checkpoint (which is unpickled): the
    module's weights and, with ``normalize``, the filter's statistics, as plain arrays."""
    from ray.rllib.core.rl_module.rl_module import RLModule

    import torch

    # Building the module draws its initial weights: keep the run's random stream as it was.
    with quiet_rllib(), torch.random.fork_rng(devices=[]):
        module = RLModule.from_checkpoint(module_path(checkpoint))
        groups = {"module": {k: np.asarray(v) for k, v in module.get_state().items()}}
        if normalize:
            f = SharedObsFilter.from_checkpoint(filter_path(checkpoint))
            groups["normalize"] = {"obs_mean": f.mean, "obs_var": f.var, "obs_count": f.count,
                                   "clip_obs": f.clip, "epsilon": f.EPSILON}
    return groups


def export_policy(checkpoint: Path, path: Path, steps: int, normalize: bool) -> None:
    """``policy.npz`` from the checkpoint this process has just written."""
    from flockenv.training.runfolder import write_snapshot

    write_snapshot(path, timesteps=steps, **policy_groups(checkpoint, normalize))


def train_rllib(args, record: dict | None = None) -> Path:
    import ray
    from ray.tune.registry import register_env

    from flockenv.progress import Bar
    from flockenv.provenance import versions, write_json
    from flockenv.config import make_config
    from flockenv.threads import limit_torch
    from flockenv.training.common import command_line, plot_curve
    from flockenv.training.rllib_files import architecture
    from flockenv.training.runfolder import (POLICY_FILE, PROGRESS, RUN_JSON, truncate_progress,
                                             untrusted, warn_pickle)

    if args.num_env_runners is None:
        args = dataclasses.replace(args, num_env_runners=DEFAULT_ENV_RUNNERS)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    limit_torch(args.threads)
    config = make_config(args.scenario, **args.overrides)
    checkpoint = (out / CHECKPOINT).resolve()   # RLlib takes absolute paths (or URIs)
    resuming = args.resume
    if resuming:
        if not checkpoint.is_dir():
            raise ValueError(f"nothing to resume in {out}: no RLlib {CHECKPOINT}/")
        if not args.trust:
            raise untrusted([out / CHECKPOINT], "an RLlib checkpoint, which --resume restores")
        warn_pickle([out / CHECKPOINT], "--resume restores the RLlib algorithm")
    with quiet_rllib():
        ppo = build_config(args, config)
        ppo.validate()                          # bad settings fail before Ray starts
    previous = record or {}
    segments = list(previous.get("segments", []))
    start = steps = 0
    t0 = time.perf_counter()

    def save(status: str) -> None:
        """The checkpoint, its safe export, and the record (in that order)."""
        algo.save_to_path(checkpoint)
        export_policy(checkpoint, out / POLICY_FILE, steps, args.normalize)
        wall = time.perf_counter() - t0
        write_json(out / RUN_JSON, {
            "args": dataclasses.asdict(args), "config": config.to_dict(),
            "scenario": args.scenario, "seed": args.seed, "timesteps": steps,
            "wall_seconds": previous.get("wall_seconds", 0.0) + wall, "versions": versions(),
            "command": command_line(args), "status": status,
            "policy": architecture(config, args.net_arch, args.normalize),
            "segments": segments + [{"from": start, "to": steps, "wall_seconds": wall,
                                     "status": status}],
        })

    started = not ray.is_initialized()
    if started:
        try:
            ray.init(address=args.address, include_dashboard=False, log_to_driver=False,
                     configure_logging=False)
        except ConnectionError as e:
            raise ValueError(f"cannot join the Ray cluster at {args.address!r}: {e}") from None
    try:
        # 5. The algorithm: new, or the last save of this run folder.
        register_env(ENV_NAME, make_env)
        with quiet_rllib():
            algo = ppo.build_algo()
        try:
            if resuming:
                algo.restore_from_path(checkpoint)

            # 6. Learn, one iteration (num_envs x n_steps decisions of every copter) at a time,
            # with a progress bar over agent-steps and a row of progress.csv per iteration
            # (rows logged after the checkpoint, by an interrupted run, are dropped first).
            steps = start = _agent_steps(algo)
            if resuming:
                truncate_progress(out / PROGRESS, start)
            every = args.checkpoint_every
            t0 = time.perf_counter()
            try:
                with _ProgressLog(out / PROGRESS, append=resuming) as log, Bar(
                        total=max(args.timesteps - start, 0), unit=" steps", unit_scale=True,
                        desc="train", disable=not args.progress, mininterval=1.0) as bar:
                    while steps < args.timesteps:
                        result = algo.train()
                        before, steps = steps, _agent_steps(algo)
                        bar.update(min(steps, args.timesteps) - before)
                        log.write(_progress_row(result, steps, time.perf_counter() - t0, args))
                        if steps // every > before // every and steps < args.timesteps:
                            save("training")
            except KeyboardInterrupt:
                save("interrupted")
                print(f"\ninterrupted at {steps:,} agent-steps: saved {out / CHECKPOINT} and "
                      f"{out / POLICY_FILE}; continue with --resume --trust-pickles",
                      file=sys.stderr)
                raise

            # 7. Save the algorithm (module, optimiser, filter, counters), and what made it.
            save("complete")
        finally:
            algo.stop()
    finally:
        if started:
            ray.shutdown()
    plot_curve(out)
    return out


def _agent_steps(algo) -> int:
    """Agent-steps sampled over the algorithm's lifetime (restored with a checkpoint)."""
    from ray.rllib.utils.metrics import ENV_RUNNER_RESULTS, NUM_MODULE_STEPS_SAMPLED_LIFETIME

    return int(algo.metrics.peek((ENV_RUNNER_RESULTS, NUM_MODULE_STEPS_SAMPLED_LIFETIME, MODULE_ID),
                                 default=0))


#: progress.csv columns; the names are the stable-baselines3 logger's where one exists.
PROGRESS_COLUMNS = ("iteration", "time/total_timesteps", "time/env_steps", "time/time_elapsed",
                    "rollout/ep_rew_mean", "rollout/ep_len_mean",
                    *(f"flock/{k}" for k in FLOCK_KEYS), "flock/episodes",
                    "train/policy_gradient_loss", "train/value_loss", "train/entropy_loss",
                    "train/explained_variance", "train/learning_rate")


def _progress_row(result: dict, steps: int, elapsed: float, args) -> dict:
    runners, learner = result.get("env_runners", {}), result.get("learners", {}).get(MODULE_ID, {})
    scale = (1.0 - args.gamma) if args.normalize else 1.0
    returns = runners.get("agent_episode_returns_mean") or {}
    flock = runners.get("flock") or {}
    episodes = flock.get("episodes", 0)       # NaN in an iteration in which no episode ended
    episodes = 0 if not episodes or math.isnan(episodes) else int(episodes)
    row = {
        "iteration": result.get("training_iteration"), "time/total_timesteps": steps,
        "time/env_steps": int(runners.get("num_env_steps_sampled_lifetime", 0)),
        "time/time_elapsed": round(elapsed, 3),
        # per agent and episode (mean of the last 100 episodes), in the env's reward units
        "rollout/ep_rew_mean": float(np.mean(list(returns.values()))) / scale if returns else "",
        "rollout/ep_len_mean": runners.get("episode_len_mean", ""),
        "flock/episodes": episodes,
        "train/policy_gradient_loss": learner.get("policy_loss", ""),
        "train/value_loss": learner.get("vf_loss", ""),
        "train/entropy_loss": -learner["entropy"] if "entropy" in learner else "",
        "train/explained_variance": learner.get("vf_explained_var", ""),
        "train/learning_rate": learner.get("default_optimizer_learning_rate", ""),
    }
    for k in FLOCK_KEYS:   # means over the flock episodes that ended in this iteration
        row[f"flock/{k}"] = float(flock[k]) / episodes if episodes else ""
    # numpy scalars as plain numbers; RLlib's NaN (nothing to report yet) as an empty cell
    row = {k: (float(v) if isinstance(v, np.generic) else v) for k, v in row.items()}
    return {k: "" if isinstance(v, float) and math.isnan(v) else v for k, v in row.items()}


class _ProgressLog:
    """progress.csv, one row per iteration, flushed as it goes (appended on resume)."""

    def __init__(self, path: Path, append: bool):
        fresh = not (append and path.exists())
        self.file = open(path, "w" if fresh else "a", newline="")
        self.writer = csv.DictWriter(self.file, fieldnames=PROGRESS_COLUMNS)
        if fresh:
            self.writer.writeheader()

    def write(self, row: dict) -> None:
        self.writer.writerow(row)
        self.file.flush()

    def __enter__(self):
        return self

    def __exit__(self, *exc) -> None:
        self.file.close()
