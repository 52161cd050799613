"""Every bad input gets a clear ValueError naming the parameter, valid extremes stay finite,
and nothing is silently coerced: the cases a careless or hostile user found."""

from __future__ import annotations

import math
import warnings

import numpy as np
import pytest

import flockenv
from flockenv.engine import BatchedFlock

# (override, the parameter the message must name): values that are numbers but not
# physically meaningful, so they overflow, divide by ~0 or ask for absurd memory
OUT_OF_RANGE = [
    ({"tau_ctrl": 0.004, "a_max": math.inf}, "tau_ctrl"),  # explicit Euler blows up
    ({"tau_ctrl": 1e-308}, "tau_ctrl"),
    ({"v_max": 1e-40}, "v_max"),
    ({"obs_pos_scale": 1e-308}, "obs_pos_scale"),
    ({"obs_age_scale": 1e-308}, "obs_age_scale"),
    ({"gps_sigma": 1e308}, "gps_sigma"),
    ({"noise_sigma": 1e308}, "noise_sigma"),
    ({"arena_size": 1e308}, "arena_size"),
    ({"target_speed": 1e308}, "target_speed"),
    ({"gps_jump_size": 1e308}, "gps_jump_size"),
    ({"w_phi": 1e308}, "w_phi"),
    ({"w_collision": 1e300}, "w_collision"),
    ({"leader_tau": 1e-308}, "leader_tau"),
    ({"max_seconds": 1e308}, "max_seconds"),
    ({"dt_decision": math.inf}, "dt_decision"),
    ({"comm_delay": 1e308}, "comm_delay"),
    ({"comm_delay": 1e6}, "comm_delay"),
    ({"dt_physics": 1e-308}, "dt_physics"),
    ({"gps_rate": 1e-6}, "gps_rate"),
    ({"fault_rate_radio": 1e308}, "fault_rate_radio"),
    ({"fault_rate_lost": 1e6}, "fault_rate_lost"),
    ({"fault_rate_gps": 0.5, "max_seconds": 1e6}, "fault_rate"),
    ({"init_center": (1e300, 0.0)}, "init_center"),
    ({"obstacle_circles": (((0.0, 0.0), 1e300),)}, "obstacle_circles"),
    ({"r0_schedule": ((1.0, 1e300),)}, "r0_schedule"),
    ({"n_agents": 10**7}, "n_agents"),
]


@pytest.mark.parametrize("overrides, name", OUT_OF_RANGE, ids=[n for _, n in OUT_OF_RANGE])
def test_values_outside_the_physical_range_are_refused_by_name(overrides, name):
    with pytest.raises(ValueError, match=name):
        flockenv.make_config("flocking", **overrides)


WRONG_TYPES = [("faults", 5), ("obstacle_polygons", 5), ("obstacle_circles", 5),
               ("r0_schedule", 5), ("target_waypoints", 5), ("faults", "lost"),
               ("arena_center", 5), ("n_agents", 3.5), ("n_agents", True), ("comm_delay", "1"),
               ("comm_delay", 1j), ("target_loop", 1)]


@pytest.mark.parametrize("key, value", WRONG_TYPES, ids=[f"{k}={v!r}" for k, v in WRONG_TYPES])
def test_wrong_types_are_a_value_error_naming_the_parameter(key, value):
    with pytest.raises(ValueError, match=key):
        flockenv.make_config("flocking", **{key: value})


def test_numpy_scalars_are_numbers():
    cfg = flockenv.make_config("flocking", n_agents=np.int64(3), comm_delay=np.float32(0.5),
                               target_loop=np.bool_(False))
    assert cfg.n_agents == 3 and type(cfg.n_agents) is int
    assert cfg.radio.comm_delay == 0.5 and type(cfg.radio.comm_delay) is float
    assert cfg.target.target_loop is False


def test_infinite_range_and_cap_are_allowed():
    cfg = flockenv.make_config("flocking", comm_range=math.inf, a_max=math.inf, tau_ctrl=0.5)
    env = flockenv.parallel_env(config=cfg)
    obs, _ = env.reset(seed=0)
    for _ in range(20):
        obs, *_ = env.step({a: np.array([1.0, 0.0]) for a in env.agents})
    assert all(np.isfinite(o).all() for o in obs.values())


def test_extreme_but_valid_values_stay_finite():
    cfg = flockenv.make_config("flocking", tau_ctrl=0.01, a_max=math.inf, v_max=1e-3,
                               obs_pos_scale=1e-3, obs_age_scale=1e-3, gps_sigma=1e3,
                               noise_sigma=100.0, arena_size=1e6, w_phi=1e6, w_collision=1e6,
                               gps_jump_size=1e5, fault_rate_gps=0.1, max_seconds=10.0)
    env = flockenv.parallel_env(config=cfg)
    obs, _ = env.reset(seed=1, options={"positions": np.full((10, 2), 9e5)})
    rng = np.random.default_rng(0)
    while env.agents:
        obs, rew, *_ = env.step({a: rng.uniform(-1, 1, 2) for a in env.agents})
        assert all(np.isfinite(o).all() for o in obs.values())
        assert all(math.isfinite(r) for r in rew.values())


def test_a_large_flock_has_bounded_neighbour_slots():
    cfg = flockenv.make_config("flocking", n_agents=20000)
    assert cfg.n_neighbors == cfg.radio.comm_capacity == 128
    assert flockenv.make_config("flocking", n_agents=50).n_neighbors == 49


def test_reset_positions_far_away_are_refused():
    env = flockenv.parallel_env("flocking")
    with pytest.raises(ValueError, match="positions"):
        env.reset(seed=0, options={"positions": np.full((10, 2), 1e300)})
    env.reset(seed=0)


# --- the env: seeds, actions, options --------------------------------------------------


@pytest.mark.parametrize("seed", [3.5, True, -1, "3", np.float64(2.0)])
def test_env_seeds_are_never_coerced(seed):
    env = flockenv.parallel_env("flocking")
    with pytest.raises(ValueError, match="seed"):
        env.reset(seed=seed)


@pytest.mark.parametrize("action", [np.array([0.5 + 1j, 0.0]), ["0.5", "0.1"], np.array(["1", "0"]),
                                    [True, False], np.array([None, None])])
def test_env_actions_must_be_real_numbers(action):
    env = flockenv.parallel_env("flocking")
    env.reset(seed=0)
    acts = {a: np.zeros(2) for a in env.agents}
    acts["drone_2"] = action
    with pytest.raises(ValueError, match="drone_2"):
        env.step(acts)
    env.step({a: np.zeros(2) for a in env.agents})  # still usable


def test_a_misspelt_reset_option_is_an_error_and_a_foreign_one_a_warning():
    env = flockenv.parallel_env("flocking")
    with pytest.raises(ValueError, match="did you mean 'positions'"):
        env.reset(seed=0, options={"positons": np.zeros((10, 2))})
    with pytest.warns(UserWarning, match="'render_fps' is not one of"):
        env.reset(seed=0, options={"render_fps": 3})
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        env.reset(seed=0, options={"positions": np.zeros((10, 2))})


# --- the AEC env: each action checked at its own agent's step ------------------------


def _aec_cycle(env, action) -> None:
    """Step every agent of one cycle with ``action``."""
    for _ in env.agents:
        env.step(action)


@pytest.mark.parametrize("bad", [np.array([np.nan, 0.0]), np.array([0.0, np.inf]), np.zeros(3),
                                 ["0.5", "0.1"], np.array([None, None])])
def test_a_bad_action_in_the_aec_env_is_refused_at_its_own_step(bad):
    env, clean = flockenv.env("flocking", n_agents=3), flockenv.env("flocking", n_agents=3)
    for e in (env, clean):
        e.reset(seed=0)
    _aec_cycle(env, np.array([0.3, 0.1]))
    _aec_cycle(clean, np.array([0.3, 0.1]))
    env.step(np.array([0.5, 0.0]))  # drone_0
    clean.step(np.array([0.5, 0.0]))
    with pytest.raises(ValueError, match="action for drone_1"):
        env.step(bad)
    assert env.agent_selection == "drone_1"  # nothing kept: drone_1 steps again
    for e in (env, clean):
        e.step(np.array([0.0, -0.5]))
        e.step(np.array([0.2, 0.2]))
    assert env.agent_selection == clean.agent_selection == "drone_0"
    assert env.rewards == clean.rewards
    assert all(np.array_equal(env.observe(a), clean.observe(a)) for a in env.agents)


def test_the_aec_env_refuses_an_action_for_a_copter_that_is_gone():
    env = flockenv.env("flocking", n_agents=3, faults=((1, "lost", 0.0),))
    env.reset(seed=0)
    _aec_cycle(env, np.zeros(2))
    assert env.agent_selection == "drone_1" and env.terminations["drone_1"]
    with pytest.raises(ValueError, match="drone_1 is done.*None"):
        env.step(np.zeros(2))
    env.step(None)
    assert env.agents == ["drone_0", "drone_2"] and env.agent_selection == "drone_0"


@pytest.mark.parametrize("cycles", [10**12, 10**400, 10**5000], ids=["1e12", "1e400", "1e5000"])
def test_too_many_cycles_are_refused_by_name(cycles):
    for make in (flockenv.parallel_env, flockenv.env):
        with pytest.raises(ValueError, match=r"max_cycles must be an integer in \[1, 50000000\]"):
            make("flocking", max_cycles=cycles)


def test_the_command_line_refuses_a_huge_integer_in_one_line(capsys):
    from flockenv.app.cli import main

    assert main(["config", "--set", "comm_delay=" + "9" * 400]) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("flockenv: error: comm_delay must be") and "\n" not in err
    assert len(err) < 300


# --- faults at the start ---------------------------------------------------------------


@pytest.mark.parametrize("kw", [{"faults": ((2, "lost", 0.0),)},
                                {"fault_lost_fraction": 0.3, "fault_lost_at": 0.0}])
def test_a_copter_lost_at_the_start_terminates_at_the_first_step(kw):
    env = flockenv.parallel_env("flocking", **kw)
    obs, _ = env.reset(seed=4)
    lost = [a for a in env.agents if not env.core.state.alive[0, env._index[a]]]
    assert lost and all(not obs[a].any() for a in lost)
    _, _, term, trunc, info = env.step({a: np.zeros(2) for a in env.agents})
    assert all(term[a] and info[a]["lost"] and not trunc[a] for a in lost)
    assert not any(term[a] for a in env.agents)
    assert not set(lost) & set(env.agents)
    _, _, term, _, _ = env.step({a: np.zeros(2) for a in env.agents})
    assert not any(term.values())


def test_a_flock_with_nobody_left_ends_its_episode():
    env = flockenv.parallel_env("flocking", fault_lost_fraction=1.0, fault_lost_at=1.0)
    env.reset(seed=0)
    steps = 0
    while env.agents:
        _, _, term, _, info = env.step({a: np.zeros(2) for a in env.agents})
        steps += 1
    assert steps == 5 and all(term.values())
    assert info["drone_0"]["episode"]["steps"] == 5
    vec = flockenv.make_vec_env("flocking", num_envs=2, fault_lost_fraction=1.0, fault_lost_at=1.0)
    vec.seed(0)
    vec.reset()
    for _ in range(5):
        _, _, done, infos = vec.step(np.zeros((20, 2)))
    assert done.all() and infos[0]["flock"]["steps"] == 5
    assert vec.core.state.alive.all() and (vec.core.steps == 0).all()  # reset at once


# --- the VecEnv --------------------------------------------------------------------------


def test_vec_env_step_before_reset_is_a_runtime_error():
    vec = flockenv.make_vec_env("flocking", num_envs=2)
    with pytest.raises(RuntimeError, match="before reset"):
        vec.step(np.zeros((20, 2)))


@pytest.mark.parametrize("actions", [{"drone_0": np.zeros(2)}, "north", np.full((20, 2), "1"),
                                     np.zeros((20, 2), complex)])
def test_vec_env_actions_must_be_a_real_array(actions):
    vec = flockenv.make_vec_env("flocking", num_envs=2)
    vec.reset()
    with pytest.raises(ValueError, match="actions"):
        vec.step(actions)
    vec.step(np.zeros((20, 2)))


@pytest.mark.parametrize("seed", [-1, 3.5, True])
def test_vec_env_seed_is_checked_when_given(seed):
    vec = flockenv.make_vec_env("flocking", num_envs=2)
    with pytest.raises(ValueError, match="seed"):
        vec.seed(seed)


@pytest.mark.parametrize("n", [True, 2.0, 0])
def test_vec_env_size_is_an_integer(n):
    with pytest.raises(ValueError, match="num_envs"):
        flockenv.make_vec_env("flocking", num_envs=n)


def test_batched_seeds_are_checked():
    core = BatchedFlock(flockenv.make_config("flocking"), batch_size=2)
    with pytest.raises(ValueError, match="seeds"):
        core.reset([1, 2.5])


def test_a_state_that_overflows_is_a_clear_error_not_garbage():
    env = flockenv.parallel_env("flocking")
    env.reset(seed=0)
    env.core.state.vel[0, 3, 0] = np.inf  # as an overflow inside the loops would leave it
    with pytest.raises(RuntimeError, match=r"no longer finite.*tau_ctrl"):
        env.step({a: np.zeros(2) for a in env.agents})
    env.reset(seed=0)
    env.step({a: np.zeros(2) for a in env.agents})


def test_a_config_too_large_for_memory_is_refused_before_allocating(monkeypatch):
    # 4000 copters hearing all 4000 others through a 60 s delay: about 40 GiB of
    # broadcasts in flight; with a 1 GiB limit the refusal names what drives it.
    monkeypatch.setenv("FLOCKENV_MAX_MEMORY", "1")
    with pytest.raises(ValueError, match=r"needs about 39\.\d GiB.*broadcasts.*comm_delay"):
        flockenv.parallel_env("flocking", n_agents=4000, comm_capacity=4000, comm_delay=60.0)
    with pytest.raises(ValueError, match="FLOCKENV_MAX_MEMORY must be a positive"):
        monkeypatch.setenv("FLOCKENV_MAX_MEMORY", "lots")
        flockenv.parallel_env("flocking")
    monkeypatch.setenv("FLOCKENV_MAX_MEMORY", "0.5")
    flockenv.parallel_env("flocking").reset(seed=0)  # the default fits in far less


def test_the_memory_estimate_matches_what_the_state_holds():
    import dataclasses

    from flockenv.config import make_config
    from flockenv.sim import memory
    from flockenv.sim.core import Simulator

    for kw, batch in [({"n_agents": 300, "comm_delay": 5.0}, 4),
                      ({"n_agents": 40, "comm_capacity": 40, "comm_delay": 10.0}, 8)]:
        sim = Simulator(make_config("flocking", **kw), batch_size=batch)
        st = sim.init_state(list(range(batch)))
        arrays = []
        for f in dataclasses.fields(st):  # (a record: its arrays)
            value = getattr(st, f.name)
            arrays += list(value) if isinstance(value, tuple) else [value]
        bases = {id(a.base): a.base for a in arrays if a.base is not None}
        held = (sum(a.nbytes for a in arrays if a.base is None)
                + sum(b.nbytes for b in bases.values()))
        assert 0.9 * held <= memory.needed_bytes(sim) <= 1.5 * held
