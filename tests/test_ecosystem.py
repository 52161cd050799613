"""flockenv with other projects' tools, as a new user tries them.

- The VecEnv renders (``rgb_array``: one frame per flock; SB3's ``VecVideoRecorder``).
- :class:`flockenv.vector.FlockMonitor` counts one episode per copter per flock episode,
  checked against a count from the true state, where SB3's ``VecMonitor`` counts every
  spectator step of a lost copter as an episode; the training code logs through it.
- ``max_cycles`` (PettingZoo's name for the episode length) and PettingZoo's
  ``max_cycles_test`` on the module.
- Every route of ``examples/`` runs briefly (tiny sizes): PettingZoo's test utilities,
  SB3 PPO, SAC and the video recorder, SuperSuit (with its two known bugs), TorchRL,
  BenchMARL MAPPO and IPPO, RLlib.  A route whose library is not installed is skipped
  (``pip install "flockenv[marl]"``, ``"flockenv[video]"``, ``"flockenv[rllib]"``).
"""

from __future__ import annotations

import csv
import importlib.util
import math
import sys
from pathlib import Path

import numpy as np
import pytest

import flockenv

ROOT = Path(__file__).resolve().parents[1]


def example(name: str):
    """The module ``examples/<name>.py``, loaded as a user's script would be."""
    spec = importlib.util.spec_from_file_location(f"flockenv_example_{name}",
                                                  ROOT / "examples" / f"{name}.py")
    module = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = module       # its classes pickle by name (BenchMARL saves the task)
    spec.loader.exec_module(module)
    return module


# ------------------------------------------------------------------ VecEnv rendering
def test_vec_env_draws_one_frame_per_flock_and_tiles_them():
    pytest.importorskip("stable_baselines3")
    from flockenv.render import Renderer

    venv = flockenv.make_vec_env(num_envs=3, n_agents=4, max_seconds=2.0, render_mode="rgb_array")
    assert venv.render_mode == "rgb_array" and venv.metadata["render_fps"] == pytest.approx(5.0)
    venv.seed(0)
    venv.reset()
    frames = venv.get_images()
    assert len(frames) == 3 and all(f.shape == (480, 480, 3) and f.dtype == np.uint8
                                    for f in frames)
    drawn = Renderer(venv.core)
    for b in range(3):
        assert np.array_equal(frames[b], drawn.frame(b))
    assert not np.array_equal(frames[0], frames[1])           # each flock its own start
    tiled = venv.render()                                     # SB3 tiles them: 2 x 2
    assert tiled.shape == (960, 960, 3)
    assert np.array_equal(tiled[:480, :480], frames[0]) and np.array_equal(tiled[:480, 480:],
                                                                           frames[1])
    assert np.array_equal(tiled[480:, :480], frames[2]) and not tiled[480:, 480:].any()
    for _ in range(3):
        venv.step(np.ones((venv.num_envs, 2), np.float32))
    assert not np.array_equal(venv.get_images()[0], frames[0])  # it follows the flight
    for _ in range(7):                                        # the time limit: auto-reset
        venv.step(np.ones((venv.num_envs, 2), np.float32))
    assert all(np.array_equal(f, drawn.frame(b)) for b, f in enumerate(venv.get_images()))


def test_vec_env_without_rgb_array_has_no_frames_and_says_so():
    pytest.importorskip("stable_baselines3")
    venv = flockenv.make_vec_env(num_envs=2, n_agents=3)
    venv.reset()
    with pytest.warns(UserWarning, match="render_mode='rgb_array'"):
        assert venv.get_images() == [None, None]
    with pytest.warns(UserWarning):
        assert venv.render() is None
    with pytest.raises(ValueError, match=r"render_mode must be None or one of \['rgb_array'\]"):
        flockenv.make_vec_env(num_envs=2, render_mode="human")
    with pytest.raises(RuntimeError, match="before reset"):
        flockenv.make_vec_env(num_envs=1, n_agents=3, render_mode="rgb_array").get_images()


def test_vec_video_recorder_records_the_flocks(tmp_path):
    pytest.importorskip("stable_baselines3")
    pytest.importorskip("moviepy")
    imageio_ffmpeg = pytest.importorskip("imageio_ffmpeg")
    path = example("sb3_video").main(folder=str(tmp_path), length=5, n_flocks=2, n_agents=4)
    assert Path(path).parent == tmp_path and Path(path).stat().st_size > 0
    frames, _ = imageio_ffmpeg.count_frames_and_secs(path)
    assert frames == 6                                        # the reset's frame + 5 steps
    reader = imageio_ffmpeg.read_frames(path)
    assert next(reader)["size"] == (480, 960)                 # two flocks, one above the other


# ------------------------------------------------------------- episode statistics
FAULTY = dict(num_envs=2, n_agents=5, max_seconds=4.0, faults=[(3, "lost", 2.0)],
              fault_rate_lost=0.05)   # one scheduled loss, and about one random loss a flight


def _actions(steps: int, slots: int) -> np.ndarray:
    return np.random.default_rng(7).uniform(-1, 1, (steps, slots, 2)).astype(np.float32)


def _hand_count(steps: int) -> list:
    """Episodes (slot, return, length) counted from the true state: a slot's copter flying
    before a step earns that step's reward; a done slot that was flying ends its episode."""
    venv = flockenv.make_vec_env(**FAULTY)
    venv.seed(0)
    venv.reset()
    N = venv.n_agents
    ret, length, episodes = np.zeros(venv.num_envs), np.zeros(venv.num_envs, int), []
    for a in _actions(steps, venv.num_envs):
        flying = venv.core.state.alive[:, :N].reshape(-1).copy()
        _, rewards, dones, _ = venv.step(a)
        ret[flying] += rewards[flying]
        length[flying] += 1
        for i in np.flatnonzero(dones & flying):
            episodes.append((int(i), float(ret[i]), int(length[i])))
        ret[dones], length[dones] = 0.0, 0
    return episodes


def _monitored(monitor, steps: int, **kw) -> tuple[list, object]:
    venv = monitor(flockenv.make_vec_env(**FAULTY), **kw)
    venv.seed(0)
    venv.reset()
    episodes = []
    for a in _actions(steps, venv.num_envs):
        _, _, _, infos = venv.step(a)
        episodes += [(i, info["episode"]["r"], info["episode"]["l"])
                     for i, info in enumerate(infos) if "episode" in info]
    return episodes, venv


def test_flock_monitor_counts_one_episode_per_copter_per_flight(tmp_path):
    pytest.importorskip("stable_baselines3")
    from stable_baselines3.common.vec_env import VecMonitor

    from flockenv.vector import FlockMonitor

    steps = 60                                                # 3 flights of 20 decisions
    hand = _hand_count(steps)
    assert len(hand) == 3 * 10                                # 2 flocks x 5 copters, each flight
    lost = [e for e in hand if e[2] < 20]
    assert len(lost) >= 6                                     # copter 3 in every flight, and more
    episodes, venv = _monitored(FlockMonitor, steps, filename=str(tmp_path / "m"))
    assert [(i, l) for i, _, l in episodes] == [(i, l) for i, _, l in hand]
    assert [r for _, r, _ in episodes] == pytest.approx([r for _, r, _ in hand], rel=1e-9)
    assert venv.episode_count == 30
    mean = np.mean([r for _, r, _ in hand])
    assert np.mean([r for _, r, _ in episodes]) == pytest.approx(mean, rel=1e-9)
    venv.close()
    with open(tmp_path / "m.monitor.csv") as f:
        rows = list(csv.DictReader(line for line in f if not line.startswith("#")))
    assert len(rows) == 30 and [int(r["l"]) for r in rows] == [l for _, _, l in hand]

    # SB3's VecMonitor counts each spectator step of a lost slot as an episode of its own.
    plain, _ = _monitored(VecMonitor, steps)
    spectator_steps = sum(20 - l for _, _, l in lost)
    assert len(plain) == 30 + spectator_steps
    assert np.mean([r for _, r, _ in plain]) != pytest.approx(mean, rel=0.1)


def test_sb3_training_logs_the_monitors_episodes(tmp_path, monkeypatch):
    pytest.importorskip("stable_baselines3")
    import flockenv.vector
    from flockenv.training.train import TrainArgs, train

    class Recording(flockenv.vector.FlockMonitor):
        made = []

        def __init__(self, venv, **kw):
            super().__init__(venv, **kw)
            self.episodes = []
            Recording.made.append(self)

        def step_wait(self):
            obs, rewards, dones, infos = super().step_wait()
            self.episodes += [info["episode"] for info in infos if "episode" in info]
            return obs, rewards, dones, infos

    monkeypatch.setattr(flockenv.vector, "FlockMonitor", Recording)
    # 2 flocks x 4 copters, 5 rollouts of 32 decisions = 160 decisions, flights of 30 in
    # which 2 copters of each flock are lost at decision 10: 5 whole flights (one episode
    # per copter: 40) and the 6th's 4 losses at decision 160; 44 (SB3 logs the last 100).
    train(TrainArgs(timesteps=1280, num_envs=2, n_steps=32, batch_size=256, n_epochs=1,
                    out=str(tmp_path / "run"), progress=False,
                    overrides={"n_agents": 4, "max_seconds": 6.0, "fault_lost_fraction": 0.5,
                               "fault_lost_at": 2.0}))
    (monitor,) = Recording.made
    lengths = [e["l"] for e in monitor.episodes]
    assert len(lengths) == 44 and lengths.count(10) == 24 and lengths.count(30) == 20
    with open(tmp_path / "run" / "progress.csv") as f:
        last = list(csv.DictReader(f))[-1]
    assert float(last["rollout/ep_rew_mean"]) == pytest.approx(
        np.mean([e["r"] for e in monitor.episodes]), rel=1e-6)
    assert float(last["rollout/ep_len_mean"]) == pytest.approx((24 * 10 + 20 * 30) / 44)


# ----------------------------------------------------------------------- max_cycles
def test_max_cycles_sets_the_episode_length_in_decisions():
    env = flockenv.parallel_env(n_agents=3, max_cycles=7, dt_decision=0.1)
    assert env.config.n_steps == 7 and env.config.max_seconds == pytest.approx(0.7)
    env.reset(seed=0)
    for k in range(1, 8):
        _, _, _, trunc, _ = env.step({a: env.action_space(a).sample() for a in env.agents})
        assert all(trunc.values()) == (k == 7)
    assert flockenv.parallel_env(max_cycles=5, max_seconds=1.0).config.n_steps == 5
    config = flockenv.make_config("flocking", max_seconds=60.0)
    assert flockenv.env(config=config, max_cycles=4).unwrapped.config.n_steps == 4
    with pytest.raises(ValueError, match=r"max_cycles=5 and max_seconds=2 disagree.*= 1\b"):
        flockenv.parallel_env(max_cycles=5, max_seconds=2.0)
    for bad in (0, -3, 2.5, True, "4"):
        with pytest.raises(ValueError, match="max_cycles must be an integer >= 1"):
            flockenv.parallel_env(max_cycles=bad)


def test_pettingzoo_max_cycles_test_passes_on_the_module():
    from pettingzoo.test import max_cycles_test

    max_cycles_test(flockenv)


# ---------------------------------------------------------------- ecosystem routes
def test_pettingzoo_test_utilities_example():
    example("pettingzoo_tests").main(n_agents=3, max_cycles=10)


def test_sb3_ppo_example():
    pytest.importorskip("stable_baselines3")
    model = example("sb3_ppo").main(timesteps=512, n_flocks=2, n_agents=4, max_seconds=4.0,
                                    n_steps=32, eval_episodes=8)
    assert model.num_timesteps == 512 and model._n_updates > 0
    lengths = {e["l"] for e in model.ep_info_buffer}
    assert lengths and min(lengths) > 1                       # no one-step spectator episodes


def test_sb3_sac_example():
    pytest.importorskip("stable_baselines3")
    from gymnasium import spaces

    model = example("sb3_sac").main(timesteps=400, n_flocks=2, n_agents=4, max_seconds=4.0,
                                    learning_starts=100)
    assert isinstance(model.action_space, spaces.Box) and model.action_space.shape == (2,)
    assert model.num_timesteps == 400 and model._n_updates > 0
    assert model.replay_buffer.size() == 400 // 8             # env steps of 8 slots each
    assert {e["l"] for e in model.ep_info_buffer} == {20}     # 2 flights ended, 20 decisions


def test_supersuit_route_trains_and_shows_its_two_known_bugs():
    pytest.importorskip("stable_baselines3")
    pytest.importorskip("supersuit")
    from stable_baselines3 import PPO

    ex = example("supersuit_sb3")
    found = ex.main(n_flocks=2, n_agents=3, max_seconds=2.0, n_steps=8)
    # 1. PPO(seed=) breaks: SuperSuit's ConcatVecEnv has no seed(); seeded by hand, two
    #    runs still fly other episodes.
    with pytest.raises(AttributeError, match="seed"):
        PPO("MlpPolicy", ex.supersuit_vec_env(2, n_agents=3, max_seconds=2.0), seed=0)
    assert "AttributeError" in found["supersuit"]["seeding"]
    assert found["supersuit"]["reproducible"] is False
    # 2. TimeLimit.truncated is dropped at the time limit.
    assert found["supersuit"]["time_limit_flagged"] is False
    # The way around both: flockenv's own VecEnv.
    assert found["flockenv"] == {"reproducible": True, "time_limit_flagged": True,
                                 "seeding": "PPO(seed=0)"}


def test_torchrl_pettingzoo_wrapper_example():
    pytest.importorskip("torchrl")
    rollouts = example("torchrl_pettingzoo").main(n_agents=3, max_seconds=2.0, steps=30)
    plain, faults = rollouts["plain"], rollouts["faults"]
    assert plain.batch_size[0] == 10 and bool(plain["next", "truncated"][-1])
    assert plain["state"].shape == (10, 12) and plain["drone", "observation"].shape[:2] == (10, 3)
    mask = faults["next", "drone", "mask"]
    assert faults.batch_size[0] == 10                         # copter 1 lost at 0.5 s, flight on
    assert mask[:2, 1].all() and not mask[2:, 1].any() and mask[:-1, [0, 2]].all()
    reward = faults["next", "drone", "reward"][:, 1, 0]
    assert (reward[:3] != 0).all() and (reward[3:] == 0).all()   # its last: the step it is lost


def test_benchmarl_mappo_and_ippo_on_a_flockenv_task(tmp_path):
    pytest.importorskip("benchmarl")
    ex = example("benchmarl_mappo_ippo")
    experiments = ex.main(frames=240, frames_per_batch=120, n_agents=4, max_seconds=6.0,
                          folder=str(tmp_path))
    for name, experiment in experiments.items():
        assert experiment.total_frames == 240 and experiment.n_iters_performed == 2, name
        assert experiment.group_map == {"drone": [f"drone_{i}" for i in range(4)]}
        assert experiment.max_steps == 30 and experiment.folder_name.is_relative_to(tmp_path)
    critic = {name: e.losses["drone"].critic_network.in_keys for name, e in experiments.items()}
    assert "state" in critic["mappo"] and ("drone", "observation") not in critic["mappo"]
    assert ("drone", "observation") in critic["ippo"] and "state" not in critic["ippo"]
    task = ex.FlockTask.RING_ARENA.get_task(config={"n_agents": 3})
    assert task.max_steps(None) == flockenv.make_config("ring-arena", n_agents=3).n_steps


def test_rllib_example(tmp_path):
    ray = pytest.importorskip("ray")
    pytest.importorskip("ray.rllib")
    if ray.is_initialized():
        pytest.skip("a Ray instance is already running; the example starts its own")
    doc = example("rllib_ppo").main(timesteps=1024, n_agents=4, max_seconds=6.0, num_envs=2,
                                    n_steps=32, num_env_runners=0, out=str(tmp_path / "run"),
                                    episodes=2)
    assert [r["policy"] for r in doc["results"]] == ["rllib:run", "vasarhelyi"]
    for r in doc["results"]:
        assert len(r["per_episode"]["return_mean"]) == 2
        assert all(map(math.isfinite, r["per_episode"]["return_mean"]))
