"""Reward terms against hand-computed values on constructed flocks."""

import numpy as np
import pytest

import flockenv

QUIET = dict(noise_sigma=0.0, gps_sigma=0.0, gps_vel_sigma=0.0, init_speed=0.0,
             max_seconds=10.0, tau_ctrl=1e-2, a_max=1e6)


def one_step(positions, velocities, actions=None, **overrides):
    env = flockenv.parallel_env(n_agents=len(positions), **{**QUIET, **overrides})
    env.reset(seed=0, options={"positions": positions, "velocities": velocities})
    v = np.asarray(velocities if actions is None else actions, float) / env.config.physics.v_max
    _, rewards, _, _, infos = env.step({a: v[i] for i, a in enumerate(env.agents)})
    return env, rewards, infos


def test_aligned_flock_earns_w_phi_and_nothing_else():
    pos = [[0.0, 0.0], [10.0, 0.0], [0.0, 10.0]]
    vel = [[2.0, 0.0]] * 3
    _, rewards, infos = one_step(pos, vel, w_phi=0.7, w_speed=0.5, v_flock=2.0)
    for a, r in rewards.items():
        terms = infos[a]["reward_terms"]
        assert terms["phi"] == pytest.approx(0.7)
        assert terms["collision"] == 0.0 and terms["wall"] == 0.0 and terms["target"] == 0.0
        assert terms["speed"] == pytest.approx(0.0, abs=1e-6)
        assert r == pytest.approx(sum(terms.values()))
    assert infos["drone_0"]["phi"] == pytest.approx(1.0)


def test_phi_term_is_local_to_phi_radius():
    # drone_2 flies the other way 100 m off: outside phi_radius of the other two
    pos = [[0.0, 0.0], [10.0, 0.0], [100.0, 0.0]]
    vel = [[2.0, 0.0], [2.0, 0.0], [-2.0, 0.0]]
    _, _, infos = one_step(pos, vel, phi_radius=50.0)
    assert infos["drone_0"]["reward_terms"]["phi"] == pytest.approx(1.0)
    assert infos["drone_2"]["reward_terms"]["phi"] == 0.0  # nobody within 50 m
    assert infos["drone_0"]["phi"] == pytest.approx((1 - 1 - 1) / 3)  # eq. 10 over all pairs


def test_collision_term_counts_copters_touched():
    pos = [[0.0, 0.0], [2.0, 0.0], [0.0, 2.5], [50.0, 0.0]]
    vel = [[0.0, 0.0]] * 4
    _, _, infos = one_step(pos, vel, w_collision=2.0)
    assert infos["drone_0"]["reward_terms"]["collision"] == -4.0  # two copters within 3 m
    assert infos["drone_1"]["reward_terms"]["collision"] == -2.0  # drone_2 is 3.2 m away
    assert infos["drone_3"]["reward_terms"]["collision"] == 0.0
    assert infos["drone_0"]["agent_collisions"] == 2


def test_wall_term_grows_with_distance_outside():
    pos = [[110.0, 0.0], [0.0, 0.0]]
    vel = [[0.0, 0.0]] * 2
    _, _, infos = one_step(pos, vel, arena_size=200.0, w_wall=1.0, obs_pos_scale=25.0)
    assert infos["drone_0"]["reward_terms"]["wall"] == pytest.approx(-10.0 / 25.0, abs=1e-6)
    assert infos["drone_1"]["reward_terms"]["wall"] == 0.0
    assert infos["drone_0"]["n_outside"] == 1


def test_target_term_penalises_distance_beyond_target_radius():
    pos = [[0.0, 0.0], [40.0, 0.0]]
    vel = [[0.0, 0.0]] * 2
    _, _, infos = one_step(pos, vel, target_kind="point", target_position=(0.0, 0.0),
                           target_radius=10.0, w_target=1.0, arena_shape="none")
    assert infos["drone_0"]["reward_terms"]["target"] == 0.0
    assert infos["drone_1"]["reward_terms"]["target"] == pytest.approx(-30.0 / 25.0, abs=1e-6)


def test_speed_term_penalises_departure_from_the_command_and_is_0_without_one():
    pos = [[0.0, 0.0], [10.0, 0.0]]
    vel = [[3.5, 0.0]] * 2
    env, _, infos = one_step(pos, vel, w_speed=2.0, v_flock=2.0)
    v_max = env.config.physics.v_max
    assert infos["drone_0"]["reward_terms"]["speed"] == pytest.approx(-2.0 * 1.5 / v_max, abs=1e-6)
    _, _, infos = one_step(pos, vel, w_speed=2.0, v_flock=0.0)   # no commanded speed
    assert infos["drone_0"]["reward_terms"]["speed"] == 0.0


def test_spacing_term_penalises_the_closest_neighbour_off_r0():
    # closest neighbours: drone_0 and drone_1 6 m apart, drone_2 15 m from drone_1
    pos = [[0.0, 0.0], [6.0, 0.0], [21.0, 0.0]]
    vel = [[0.0, 0.0]] * 3
    _, rewards, infos = one_step(pos, vel, w_spacing=0.5, r0=10.0, arena_shape="none")
    assert infos["drone_0"]["reward_terms"]["spacing"] == pytest.approx(-0.5 * 4 / 10, abs=1e-6)
    assert infos["drone_1"]["reward_terms"]["spacing"] == pytest.approx(-0.5 * 4 / 10, abs=1e-6)
    assert infos["drone_2"]["reward_terms"]["spacing"] == pytest.approx(-0.5 * 5 / 10, abs=1e-6)
    assert rewards["drone_2"] == pytest.approx(sum(infos["drone_2"]["reward_terms"].values()))
    # the drawn r0 of the episode is the one the term reads
    env, _, infos = one_step(pos, vel, w_spacing=1.0, r0_range=(6.0, 16.0), arena_shape="none")
    r0 = env.core.episode.r0[0]
    assert 6.0 <= r0 <= 16.0
    assert infos["drone_0"]["reward_terms"]["spacing"] == pytest.approx(-abs(6 - r0) / r0, abs=1e-6)
    _, _, infos = one_step(pos, vel, r0=10.0, arena_shape="none")   # weight 0: no term
    assert infos["drone_2"]["reward_terms"]["spacing"] == 0.0


def test_spacing_term_is_0_for_a_copter_flying_alone():
    _, _, infos = one_step([[0.0, 0.0]], [[0.0, 0.0]], w_spacing=1.0, arena_shape="none")
    assert infos["drone_0"]["reward_terms"]["spacing"] == 0.0


def test_target_radius_by_default_follows_the_current_r0():
    # two copters: on station within the packing radius 0.5 r0 sqrt(2 / 0.9069) at the drawn r0
    pos = [[0.0, 0.0], [40.0, 0.0]]
    vel = [[0.0, 0.0]] * 2
    env, _, infos = one_step(pos, vel, target_kind="point", target_position=(0.0, 0.0),
                             r0_range=(6.0, 16.0), w_target=1.0, arena_shape="none")
    r0 = env.core.episode.r0[0]
    radius = 0.5 * r0 * np.sqrt(2 / 0.9069)
    assert r0 != env.config.task.r0
    assert infos["drone_1"]["reward_terms"]["target"] == pytest.approx(-(40.0 - radius) / 25.0,
                                                                        abs=1e-6)


def test_formation_term_penalises_distance_from_the_commanded_ring():
    # 4 copters about the origin at 8, 8, 6 and 6 m; the ring of 4 at r0 10 m has radius
    # 10 / (2 sin(pi / 4)) = 7.071 m
    pos = [[8.0, 0.0], [-8.0, 0.0], [0.0, 6.0], [0.0, -6.0]]
    vel = [[0.0, 0.0]] * 4
    _, rewards, infos = one_step(pos, vel, formation="ring", w_formation=2.0, r0=10.0,
                                 arena_shape="none")
    radius = 10.0 / (2 * np.sin(np.pi / 4))
    for i, d in enumerate((8.0, 8.0, 6.0, 6.0)):
        terms = infos[f"drone_{i}"]["reward_terms"]
        assert terms["formation"] == pytest.approx(-2.0 * abs(d - radius) / 25.0, abs=1e-6)
        assert rewards[f"drone_{i}"] == pytest.approx(sum(terms.values()))


def test_formation_term_penalises_distance_from_the_best_fit_line():
    # 1 m either side of the x axis, symmetric: the best-fit line is the axis
    pos = [[0.0, 1.0], [10.0, -1.0], [20.0, -1.0], [30.0, 1.0]]
    vel = [[0.0, 0.0]] * 4
    _, _, infos = one_step(pos, vel, formation="line", w_formation=0.5, r0=10.0,
                           arena_shape="none")
    for i in range(4):
        assert infos[f"drone_{i}"]["reward_terms"]["formation"] == pytest.approx(-0.5 / 25.0,
                                                                                  abs=1e-6)


@pytest.mark.parametrize("overrides", [dict(formation="grid", w_formation=2.0),
                                       dict(formation="none", w_formation=2.0),
                                       dict(formation="ring")])   # weight 0 by default
def test_formation_term_is_0_in_a_grid_without_a_formation_and_at_weight_0(overrides):
    pos = [[8.0, 0.0], [-8.0, 0.0], [0.0, 6.0], [0.0, -6.0]]
    _, _, infos = one_step(pos, [[0.0, 0.0]] * 4, r0=10.0, arena_shape="none", **overrides)
    assert all(i["reward_terms"]["formation"] == 0.0 for i in infos.values())


def test_target_radius_by_default_is_the_commanded_shape_s_reach():
    # a line of 2 at r0 10 m reaches 5 m from its centre; a ring of 2, 5 m; a grid of 2,
    # the packing radius 0.5 r0 sqrt(2 / 0.9069) = 7.42 m
    pos = [[0.0, 0.0], [40.0, 0.0]]
    vel = [[0.0, 0.0]] * 2
    for formation, reach in (("line", 5.0), ("ring", 5.0),
                             ("grid", 5.0 * np.sqrt(2 / 0.9069))):
        _, _, infos = one_step(pos, vel, target_kind="point", target_position=(0.0, 0.0),
                               r0=10.0, formation=formation, w_target=1.0, arena_shape="none")
        assert infos["drone_1"]["reward_terms"]["target"] == pytest.approx(-(40.0 - reach) / 25.0,
                                                                            abs=1e-6)
