"""Faults of single copters: lost, radio off, GPS jumps and freezes; scheduled and random."""

import numpy as np
import pytest

import flockenv.baselines as baselines
import flockenv
from flockenv.engine import BatchedFlock

QUIET = dict(noise_sigma=0.0, gps_sigma=0.0, gps_vel_sigma=0.0, comm_jitter=0.0)


def fly(env, steps, policy=None):
    obs = env.reset(seed=0)[0]
    out = []
    for _ in range(steps):
        live = {a: obs[a] for a in env.agents}
        act = policy.act(live) if policy else {a: np.zeros(2) for a in live}
        obs, rew, term, trunc, infos = env.step(act)
        out.append((obs, rew, term, trunc, infos))
    return out


def test_lost_copter_terminates_and_its_teammates_fly_on():
    env = flockenv.parallel_env(max_seconds=20, faults=[(3, "lost", 2.0)])
    steps = fly(env, 30, baselines.VasarhelyiPolicy(env))
    for k, (obs, rew, term, trunc, infos) in enumerate(steps, start=1):
        if k < 10:
            assert "drone_3" in term and not term["drone_3"]
        elif k == 10:  # the step that ends at t = 2 s
            assert term["drone_3"] and infos["drone_3"]["lost"] and not trunc["drone_3"]
            assert sum(term.values()) == 1
        else:
            assert "drone_3" not in obs and len(rew) == 9
    assert env.agents == [f"drone_{i}" for i in range(10) if i != 3]
    assert steps[-1][4]["drone_0"]["n_alive"] == 9


def test_lost_copter_lands_falls_silent_and_is_forgotten():
    env = flockenv.parallel_env(max_seconds=20, faults=[(3, "lost", 2.0)], **QUIET)
    steps = fly(env, 10)
    landed = env.core.state.pos[0, 3].copy()
    steps += fly_on(env, 15)
    np.testing.assert_array_equal(env.core.state.pos[0, 3], landed)
    np.testing.assert_array_equal(env.core.state.vel[0, 3], 0.0)
    heard = steps[-1][0]["drone_0"][env.obs_layout["neighbor_mask"]].sum()
    assert heard == 8  # its last message aged out after comm_timeout


def fly_on(env, steps):
    out = []
    for _ in range(steps):
        out.append(env.step({a: np.zeros(2) for a in env.agents}))
    return out


def test_acting_for_a_lost_copter_is_an_error_and_changes_nothing():
    env = flockenv.parallel_env(max_seconds=20, faults=[(3, "lost", 0.2)])
    env.reset(seed=0)
    env.step({a: np.zeros(2) for a in env.agents})
    before = env.state().copy()
    with pytest.raises(ValueError, match=r"\['drone_3'\] are no longer flying"):
        env.step({a: np.zeros(2) for a in env.possible_agents})
    np.testing.assert_array_equal(env.state(), before)
    env.step({a: np.zeros(2) for a in env.agents})


def test_radio_off_neither_sends_nor_receives():
    env = flockenv.parallel_env(max_seconds=20, comm_delay=0.2, faults=[(0, "radio_off", 1.0, 3.0)],
                                **QUIET)
    steps = fly(env, 25)
    lay = env.obs_layout
    age = lambda o: o[lay["neighbor_age"]][o[lay["neighbor_mask"]] > 0]  # noqa: E731
    during = steps[13][0]                     # t = 2.8 s
    assert age(during["drone_0"]).min() >= 1.6  # it has heard nothing since t <= 1.2 s
    slot = np.argmax(during["drone_1"][lay["neighbor_age"]])
    assert during["drone_1"][lay["neighbor_age"]][slot] >= 1.6   # nobody hears it either
    after = steps[24][0]                      # t = 5 s
    assert age(after["drone_0"]).max() <= 0.4 and age(after["drone_1"]).max() <= 0.4


def test_gps_jump_offsets_the_fix_and_freeze_holds_it():
    cfg = flockenv.make_config("flocking", gps_jump_size=10.0, init_speed=1.0,
                               faults=[(0, "gps_jump", 1.0, 2.0), (1, "gps_freeze", 1.0, 2.0)], **QUIET)
    core = BatchedFlock(cfg)
    core.reset([0])
    err, frozen = [], []
    for _ in range(15):
        core.step(np.tile([0.3, 0.0], (1, 10, 1)))
        st = core.state
        err.append(np.linalg.norm(st.fix_pos[0, 0] - st.pos[0, 0]))
        frozen.append(st.fix_pos[0, 1].copy())
    err = np.array(err)
    # faults switch at decisions: the fixes taken at t = 1.2 ... 2.0 s are affected
    np.testing.assert_allclose(err[5:10], 10.0, atol=1e-9)
    np.testing.assert_allclose(err[[0, 1, 2, 3, 4, 10, 11]], 0.0, atol=1e-9)
    for k in range(5, 10):
        np.testing.assert_array_equal(frozen[k], frozen[4])   # held while it moves
    assert not np.array_equal(frozen[10], frozen[4])


def test_lost_fraction_takes_out_that_share_at_that_time():
    env = flockenv.parallel_env(max_seconds=10, fault_lost_fraction=0.3, fault_lost_at=4.0)
    steps = fly(env, 50)
    lost = [k for k, s in enumerate(steps, start=1) if any(s[2].values())]
    assert lost == [20] and sum(steps[19][2].values()) == 3
    assert len(env.agents) == 0  # truncated at the end
    assert steps[-1][4]["drone_0"]["episode"]["steps"] == 50


def test_random_faults_are_seeded_and_happen_at_their_rate():
    kw = dict(max_seconds=200, fault_rate_radio=0.01, fault_rate_gps=0.01, fault_rate_lost=0.001)
    a = BatchedFlock(flockenv.make_config("flocking", **kw), batch_size=20)
    b = BatchedFlock(flockenv.make_config("flocking", **kw), batch_size=20)
    a.reset(range(20))
    b.reset(range(20))
    np.testing.assert_array_equal(a.state.fault_start, b.state.fault_start)
    kinds = a.state.fault_kind[np.isfinite(a.state.fault_start)]
    # 20 flocks x 10 copters x 200 s: about 400 radio faults, 400 GPS glitches, 39 losses
    assert 320 < (kinds == 1).sum() < 480 and 320 < np.isin(kinds, [2, 3]).sum() < 480
    assert 20 < (kinds == 0).sum() < 60


def test_default_config_draws_no_faults():
    core = BatchedFlock(flockenv.make_config("flocking"))
    core.reset([0])
    assert core.state.fault_start.shape == (1, 0)


def test_analytic_flock_flies_on_when_30_percent_are_lost():
    """The survivors fly on safely and stay locally aligned.  (Global order is not assured:
    in some flights the survivors split into groups that fly apart, as in unfaulted flights.)"""
    cfg = flockenv.make_config("flocking", max_seconds=120, fault_lost_fraction=0.3, fault_lost_at=30.0)
    from flockenv.rollout import rollout

    res = rollout(cfg, baselines.VasarhelyiPolicy(cfg), range(8))
    assert all(s["collision_events"] == 0 for s in res.summaries)
    late = res.times > 60
    assert res.metrics["phi_local"][late].mean() > 0.6  # (the copters' 1.5 s lag included)
    assert (res.metrics["mean_speed"][late].mean(0) > 1.2).all()
    assert (res.metrics["n_alive"][-1] == 7).all()


def test_vec_env_lost_slot_terminates_once_then_spectates():
    pytest.importorskip("stable_baselines3")
    venv = flockenv.make_vec_env(num_envs=2, max_seconds=4, faults=[(3, "lost", 2.0)])
    venv.seed(0)
    venv.reset()
    for k in range(1, 21):
        obs, rew, done, infos = venv.step(np.zeros((20, 2)))
        if k < 10:
            assert not done.any()
        elif k == 10:
            assert done.tolist() == [i in (3, 13) for i in range(20)]
            assert infos[3]["lost"] and infos[3]["TimeLimit.truncated"] is False
            assert "terminal_observation" in infos[3] and "episode" in infos[3]
        elif k < 20:
            assert done[[3, 13]].all() and not np.delete(done, [3, 13]).any()
            assert infos[3] == {"lost": True} and rew[3] == 0.0 and not obs[3].any()
    assert done.all() and infos[3] == {"lost": True} and infos[4]["TimeLimit.truncated"]
    obs, *_ = venv.step(np.zeros((20, 2)))
    assert obs[3].any()  # the flock has reset: the copter flies again


def test_ppo_trains_through_faults(tmp_path):
    pytest.importorskip("stable_baselines3")
    from flockenv.training.train import TrainArgs, train

    train(TrainArgs(timesteps=1280, num_envs=2, n_steps=64, batch_size=640, n_epochs=1,
                    out=str(tmp_path), progress=False,
                    overrides={"max_seconds": 6.0, "fault_lost_fraction": 0.3, "fault_lost_at": 2.0,
                               "fault_rate_radio": 0.05}))
    assert (tmp_path / "policy.npz").exists()


@pytest.mark.parametrize("faults, match", [
    ([(1, "melt", 2.0)], "kind must be one of"),
    ([(10, "lost", 2.0)], r"agent must be in \[0, n_agents - 1 = 9\]"),
    ([(1, "radio_off", 5.0, 2.0)], "start < end"),
    ([(1, "lost")], r"\(agent, kind, start\[, end\]\)"),
    ([{"agent": 1, "kind": "lost", "start": 1.0, "when": 2}], "unknown keys"),
    ([(-1, "lost", 2.0)], "agent must be an integer >= 0"),
])
def test_bad_fault_schedules_are_rejected(faults, match):
    with pytest.raises(ValueError, match=match):
        flockenv.make_config("flocking", faults=faults)


def test_faulty_runs_are_deterministic():
    kw = dict(max_seconds=30, fault_rate_radio=0.05, fault_rate_gps=0.05, fault_rate_lost=0.01)
    runs = []
    for _ in range(2):
        env = flockenv.parallel_env(**kw)
        steps = fly(env, 150, baselines.VasarhelyiPolicy(env))
        runs.append([(s[1], s[2]) for s in steps])
    assert runs[0] == runs[1]


def test_compare_takes_a_fault_setting(capsys):
    pytest.importorskip("stable_baselines3")  # the pretrained policy
    from flockenv.app.cli import main

    assert main(["compare", "vasarhelyi", "pretrained", "--episodes", "2", "--set", "max_seconds=20",
                 "--set", "fault_lost_fraction=0.3", "--set", "fault_lost_at=5"]) == 0
    out = capsys.readouterr().out
    assert "| pretrained |" in out and "| vasarhelyi |" in out


def test_a_gps_jump_from_the_start_is_in_the_first_fix():
    from flockenv.engine import BatchedFlock

    cfg = flockenv.make_config("flocking", gps_sigma=0.0, gps_vel_sigma=0.0,
                               faults=((3, "gps_jump", 0.0, 5.0),), gps_jump_size=7.0)
    core = BatchedFlock(cfg)
    core.reset([0])
    st = core.state
    offset = np.linalg.norm(st.fix_pos[0] - st.pos[0], axis=-1)
    assert offset[3] == pytest.approx(7.0) and np.allclose(np.delete(offset, 3), 0.0)
