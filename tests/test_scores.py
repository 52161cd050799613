"""Tests for the whole-task scores and the 2018 fitness of flockenv.metrics, held to values
computed by hand on small recorded states, and to per-step calls on a short real flight."""

import math

import numpy as np
import pytest

from flockenv import metrics as m
from flockenv.geometry import Arena


def _unit(deg):
    """Unit vectors (k, 2) at the given angles in degrees."""
    a = np.deg2rad(np.asarray(deg, dtype=float))
    return np.stack([np.cos(a), np.sin(a)], axis=-1)


def _rotate(x, deg, shift):
    """Positions (k, 2) rotated by ``deg`` about the origin, then shifted."""
    a = np.deg2rad(deg)
    rot = np.array([[np.cos(a), -np.sin(a)], [np.sin(a), np.cos(a)]])
    return np.asarray(x, float) @ rot.T + shift


# Three clusters for a link distance of 1.5 m: a chain {0, 1, 2}, a pair {3, 4}, and 5 alone.
X6 = np.array([[0.0, 0.0], [1.0, 0.0], [2.0, 0.0], [10.0, 0.0], [11.0, 0.0], [30.0, 0.0]])
V6 = _unit([0, 0, 90, 0, 180, 45])
SQUARE = Arena(shape="square", size=100.0, obstacle_circles=(((0.0, 0.0), 5.0),))
# in the obstacle by 3 m, outside by 10 m and 20 m, inside
X_ARENA = np.array([[0.0, 2.0], [60.0, 0.0], [0.0, -70.0], [20.0, 20.0]])


# --- order within clusters ----------------------------------------------------


def test_cluster_correlation_is_weighted_by_agents():
    # chain: pairs 1, 0, 0 -> Phi = 1/3 over 3 agents; pair: -1 over 2 agents; 5 alone
    # agents: (3 * 1/3 + 2 * -1) / 5 = -0.2 (pairs would give (1 + 0 + 0 - 1) / 4 = 0)
    assert m.cluster_velocity_correlation(X6, V6, 1.5) == pytest.approx(-0.2)


def test_cluster_correlation_single_cluster_is_eq_10():
    v = _unit([0, 90, 180])
    x = [[0.0, 0.0], [1.0, 0.0], [2.0, 0.0]]
    assert m.cluster_velocity_correlation(x, v, 1.5) == pytest.approx(-1.0 / 3.0)
    assert m.cluster_velocity_correlation(x, v, 1.5) == pytest.approx(m.velocity_correlation(v))


def test_cluster_correlation_mask_and_no_cluster():
    # without agent 2 the chain is {0, 1}: (2 * 1 + 2 * -1) / 4 = 0; without 3 the pair is gone
    keep = [True, True, True, False, True, True]
    assert m.cluster_velocity_correlation(X6, V6, 1.5, mask=keep) == pytest.approx(1.0 / 3.0)
    assert m.cluster_velocity_correlation(X6, V6, 0.5) == 0.0  # every agent alone
    assert m.cluster_velocity_correlation(X6, V6, 1.5, mask=[False] * 6) == 0.0


def test_cluster_correlation_shares_distances():
    d = m.pair_distances(X6)
    assert m.cluster_velocity_correlation(X6, V6, 1.5, dist=d) == pytest.approx(-0.2)


# --- speed --------------------------------------------------------------------


def test_speed_ratio_hand_value_and_per_flock_v_flock():
    v = np.array([[3.0, 4.0], [0.0, 2.0], [0.0, 0.0]])  # speeds 5, 2, 0: mean 7/3
    assert m.speed_ratio(v, 2.0) == pytest.approx(7.0 / 6.0)
    got = m.speed_ratio(np.stack([v, 2 * v]), np.array([2.0, 7.0 / 3.0]))
    np.testing.assert_allclose(got, [7.0 / 6.0, 2.0])
    assert m.speed_ratio(v, 2.0, mask=[True, True, False]) == pytest.approx(3.5 / 2.0)


def test_speed_within_tolerance_is_inclusive():
    v = np.array([[3.0, 4.0], [0.0, 2.0], [0.0, 0.0]])  # speeds 5, 2, 0
    # band [2, 6] at 4 m/s +- 50 %: 5 in, 2 on the edge (in), 0 out
    assert m.speed_within_tolerance(v, 4.0, rel_tol=0.5) == pytest.approx(2.0 / 3.0)
    # band [3, 5]: 5 on the edge
    assert m.speed_within_tolerance(v, 4.0, rel_tol=0.25) == pytest.approx(1.0 / 3.0)
    assert m.speed_within_tolerance(v, 4.0, rel_tol=0.2) == 0.0
    got = m.speed_within_tolerance(np.stack([v, v]), np.array([4.0, 2.0]), rel_tol=0.0)
    np.testing.assert_allclose(got, [0.0, 1.0 / 3.0])
    assert m.speed_within_tolerance(v, 4.0, rel_tol=0.5, mask=[False, True, True]) == 0.5


@pytest.mark.parametrize("bad", [0.0, -1.0, np.nan, np.inf, [2.0, 0.0], "fast", None])
def test_speed_scores_reject_a_v_flock_that_is_not_positive(bad):
    v = np.ones((2, 3, 2))
    with pytest.raises(ValueError, match="v_flock must be a finite number > 0"):
        m.speed_ratio(v, bad)
    with pytest.raises(ValueError, match="v_flock must be a finite number > 0"):
        m.speed_within_tolerance(v, bad)


def test_speed_within_tolerance_rejects_a_negative_tolerance():
    with pytest.raises(ValueError, match="rel_tol must be a finite number >= 0"):
        m.speed_within_tolerance(np.ones((3, 2)), 1.0, rel_tol=-0.1)


# --- arena --------------------------------------------------------------------


def test_arena_scores_over_all_agents_and_over_those_outside():
    share, mean_all, mean_out = m.arena_scores(X_ARENA, SQUARE)
    assert share == pytest.approx(3.0 / 4.0)
    assert mean_all == pytest.approx((3.0 + 10.0 + 20.0) / 4.0)
    assert mean_out == pytest.approx((3.0 + 10.0 + 20.0) / 3.0)
    share, mean_all, mean_out = m.arena_scores(X_ARENA, SQUARE, mask=[True, True, False, True])
    assert (share, mean_all, mean_out) == (pytest.approx(2 / 3), pytest.approx(13 / 3), 6.5)


def test_arena_scores_all_inside_is_zero():
    got = m.arena_scores([[20.0, 20.0], [-30.0, 10.0]], SQUARE)
    assert tuple(map(float, got)) == (0.0, 0.0, 0.0)


# --- cohesion -----------------------------------------------------------------


def test_cohesion_scores_hand_values():
    n_disc, share, largest, smallest = m.cohesion_scores(X6, 1.5)
    assert (int(n_disc), int(smallest)) == (1, 1)
    assert (share, largest) == (pytest.approx(1 / 6), pytest.approx(3 / 6))
    n_disc, share, largest, smallest = m.cohesion_scores(X6, 1.5, mask=[True] * 5 + [False])
    assert (int(n_disc), float(share), int(smallest)) == (0, 0.0, 2)
    assert largest == pytest.approx(3 / 5)


def test_cohesion_range_is_strict():
    x = [[0.0, 0.0], [2.0, 0.0]]
    assert [int(a) for a in m.cohesion_scores(x, 2.0)[::3]] == [2, 1]  # 2 m apart: both alone
    assert [int(a) for a in m.cohesion_scores(x, 2.0 + 1e-9)[::3]] == [0, 2]


def test_cohesion_single_cluster():
    n_disc, share, largest, smallest = m.cohesion_scores(X6[:3], 1.5)
    assert (int(n_disc), float(share), float(largest), int(smallest)) == (0, 0.0, 1.0, 3)


# --- task errors --------------------------------------------------------------


def test_target_distance_from_the_flock_centre():
    x = [[0.0, 0.0], [2.0, 0.0], [1.0, 3.0]]  # centre (1, 1)
    assert m.target_distance(x, [4.0, 5.0]) == pytest.approx(5.0)
    assert m.target_distance(x, [4.0, 4.0], mask=[True, True, False]) == pytest.approx(5.0)
    np.testing.assert_allclose(m.flock_center(x), [1.0, 1.0])
    got = m.target_distance(np.stack([x, x]), np.array([[4.0, 5.0], [1.0, 1.0]]))
    np.testing.assert_allclose(got, [5.0, 0.0])
    with pytest.raises(ValueError, match="target must be shaped"):
        m.target_distance(x, [1.0, 2.0, 3.0])


def test_neighbor_distance_error_of_fig_6():
    x = [[0.0, 0.0], [3.0, 0.0], [7.0, 0.0]]  # nearest 3, 3, 4
    err, std = m.neighbor_distance_error(x, 3.0)
    assert err == pytest.approx(1.0 / 3.0)
    assert std == pytest.approx(math.sqrt(2.0) / 3.0)
    with pytest.raises(ValueError, match="r0 must be a finite number > 0"):
        m.neighbor_distance_error(x, 0.0)


def test_ring_radius_error_mean_and_rms():
    # distances 4, 4, 2, 2 from the centre against 3: errors 1, 1, -1, -1
    x = _rotate([[4.0, 0.0], [-4.0, 0.0], [0.0, 2.0], [0.0, -2.0]], 25.0, [10.0, -7.0])
    mean, rms = m.ring_radius_error(x, 3.0)
    assert mean == pytest.approx(0.0, abs=1e-12)
    assert rms == pytest.approx(1.0)
    mean, rms = m.ring_radius_error(x, 1.0)
    assert (mean, rms) == (pytest.approx(2.0), pytest.approx(math.sqrt((9 + 9 + 1 + 1) / 4)))


def test_line_straightness_rms_off_the_principal_axis():
    # principal axis x; off it by 0, 0, 1, 1: RMS sqrt(2 / 4)
    x = [[-2.0, 0.0], [2.0, 0.0], [0.0, 1.0], [0.0, -1.0]]
    assert m.line_straightness(x) == pytest.approx(math.sqrt(0.5))
    assert m.line_straightness(_rotate(x, 30.0, [5.0, 9.0])) == pytest.approx(math.sqrt(0.5))
    line = _rotate([[0.0, 0.0], [3.0, 0.0], [7.0, 0.0], [8.0, 0.0]], 40.0, [1.0, 1.0])
    assert m.line_straightness(line) == pytest.approx(0.0, abs=1e-9)
    # the agent off the line masked out: straight
    bent = np.vstack([line, [[50.0, -20.0]]])
    assert m.line_straightness(bent, mask=[True] * 4 + [False]) == pytest.approx(0.0, abs=1e-9)
    assert m.line_straightness(bent) > 1.0


def test_ring_and_line_offsets_per_agent():
    # the ring: signed offsets 1, 1, -1, -1 from a radius of 3, 0 for a masked agent
    x = _rotate([[4.0, 0.0], [-4.0, 0.0], [0.0, 2.0], [0.0, -2.0]], 25.0, [10.0, -7.0])
    np.testing.assert_allclose(m.ring_offsets(x, 3.0), [1.0, 1.0, -1.0, -1.0], atol=1e-12)
    far = np.vstack([x, [[90.0, 90.0]]])
    mask = [True] * 4 + [False]
    np.testing.assert_allclose(m.ring_offsets(far, 3.0, mask), [1, 1, -1, -1, 0], atol=1e-12)
    # the line: off the principal axis by 0, 0, 1, 1, whatever the rotation and shift
    x = _rotate([[-2.0, 0.0], [2.0, 0.0], [0.0, 1.0], [0.0, -1.0]], 30.0, [5.0, 9.0])
    np.testing.assert_allclose(m.line_offsets(x), [0.0, 0.0, 1.0, 1.0], atol=1e-9)
    # their RMS is line_straightness, masked agents and batches included
    rng = np.random.default_rng(3)
    x = rng.normal(size=(5, 7, 3)) * [9.0, 2.0, 1.0]
    mask = rng.random((5, 7)) > 0.3
    off = m.line_offsets(x, mask)
    assert (off[~mask] == 0).all()
    np.testing.assert_allclose(np.sqrt((off ** 2).sum(-1) / mask.sum(-1)),
                               m.line_straightness(x, mask), rtol=1e-9)
    assert (m.line_offsets([[1.0], [4.0]]) == 0).all()   # one dimension: on its line


def test_collision_ratio_hand_value_and_strict_distance():
    # pairs: (0,1) 2 m, (0,2) 2.5 m in collision; (1,2) 3.2 m and the far agent not: 2 of 6
    x = [[0.0, 0.0], [2.0, 0.0], [0.0, 2.5], [10.0, 10.0]]
    assert m.collision_ratio(x, 3.0) == pytest.approx(1.0 / 3.0)
    assert m.collision_ratio(x, 3.0, mask=[True, True, True, False]) == pytest.approx(2.0 / 3.0)
    assert m.collision_ratio([[0.0, 0.0], [3.0, 0.0]], 3.0) == 0.0


# --- the 2018 fitness ---------------------------------------------------------


def test_smooth_step_f1():
    got = m.smooth_step([0.0, 2.0, 3.0, 4.0 - 2.0 / 3.0, 4.0, 9.0], 4.0, 2.0)
    np.testing.assert_allclose(got, [0.0, 0.0, 0.5, 0.75, 1.0, 1.0], atol=1e-15)


def test_gaussian_and_rational_f2_f3():
    np.testing.assert_allclose(m.gaussian_decay([0.0, 2.0, -4.0], 2.0),
                               [1.0, math.exp(-1), math.exp(-4)])
    np.testing.assert_allclose(m.rational_decay([0.0, 0.5, 1.5], 0.5), [1.0, 0.25, 1.0 / 16.0])


@pytest.mark.parametrize("call, message", [
    (lambda: m.smooth_step(1.0, 1.0, 0.0),
     "d \\(the width of the step\\) must be a finite number > 0"),
    (lambda: m.gaussian_decay(1.0, -1.0), "sigma must be a finite number > 0"),
    (lambda: m.rational_decay(1.0, 0.0), "a must be a finite number > 0"),
    (lambda: m.rational_decay(-1.0, 1.0), "phi must be a finite number >= 0"),
])
def test_fitness_shapes_reject_bad_widths(call, message):
    with pytest.raises(ValueError, match=message):
        call()


def test_fitness_tolerances_defaults_and_validation():
    tol = m.FitnessTolerances()
    assert (tol.v_tol, tol.a_tol, tol.r_tol, tol.disconnected, tol.cluster) == (
        0.375, 3e-5, 2.0, 0.2, 0.2)
    with pytest.raises(ValueError, match="FitnessTolerances.a_tol must be a finite number > 0"):
        m.FitnessTolerances(a_tol=0.0)
    with pytest.raises(ValueError, match="FitnessTolerances.r_tol"):
        m.FitnessTolerances(r_tol=float("nan"))


def _hand_flight(**over):
    """Time averages of a flight of 10 agents at 4 m/s, each part at a hand value."""
    inputs = dict(speed=3.25,            # v_tol 1.5 m/s: half way up the step -> 0.5
                  collision_ratio=3e-5,  # = a_tol -> 0.25
                  wall_distance=2.0,     # = r_tol -> exp(-1)
                  correlation=0.8,
                  disconnected=2.0,      # = N / 5 -> 0.25
                  smallest_cluster=1.0,  # F1(1, 2, 2) -> 0.5
                  v_flock=4.0, n_agents=10)
    inputs.update(over)
    return m.fitness_2018(**inputs)


def test_fitness_2018_parts_and_product():
    f = _hand_flight()
    parts = (0.5, 0.25, math.exp(-1), 0.8, 0.25, 0.5)
    np.testing.assert_allclose(f[1:], parts)
    assert f.total == pytest.approx(np.prod(parts))
    assert f._fields == ("total", "speed", "collisions", "wall", "correlation",
                         "disconnected", "cluster")
    assert _hand_flight(correlation=-0.3).correlation == 0.0
    assert _hand_flight(correlation=-0.3).total == 0.0


def test_fitness_2018_tolerances_are_used():
    tol = m.FitnessTolerances(v_tol=0.75, a_tol=0.03, r_tol=4.0, disconnected=0.4, cluster=0.1)
    f = _hand_flight(tolerances=tol)
    # speed: F1(3.25, 4, 3) = sin^2(pi 2.25 / 6); collisions (0.03 / 0.03003)^2;
    # wall exp(-1/4); disconnected F3(2, 4) = 4/9; cluster F1(1, 1, 1) = 1
    np.testing.assert_allclose(
        f[1:], (math.sin(math.pi * 2.25 / 6) ** 2, (0.03 / 0.03003) ** 2, math.exp(-0.25), 0.8,
                4.0 / 9.0, 1.0))


def test_fitness_2018_batches_flights():
    f = _hand_flight(speed=np.array([3.25, 4.0, 6.0]), v_flock=np.array([4.0, 4.0, 6.0]))
    np.testing.assert_allclose(f.speed, [0.5, 1.0, 1.0])
    assert f.total.shape == (3,)


@pytest.mark.parametrize("name, value, message", [
    ("v_flock", 0.0, "v_flock must be a finite number > 0"),
    ("n_agents", 0, "n_agents must be a finite number > 0"),
    ("collision_ratio", -0.1, "collision_ratio must be a finite number >= 0"),
    ("wall_distance", np.nan, "wall_distance must be a finite number >= 0"),
    ("disconnected", -1.0, "disconnected must be a finite number >= 0"),
])
def test_fitness_2018_rejects_bad_inputs(name, value, message):
    with pytest.raises(ValueError, match=message):
        _hand_flight(**{name: value})


# --- edge cases: no agent, one agent, all masked -----------------------------


def _scores(x, v, mask=None):
    """Every per-step score of one state, as a flat list of arrays."""
    out = [m.cluster_velocity_correlation(x, v, 1.5, mask=mask),
           m.speed_ratio(v, 2.0, mask), m.speed_within_tolerance(v, 2.0, 0.2, mask),
           *m.arena_scores(x, SQUARE, mask), *m.cohesion_scores(x, 1.5, mask),
           m.target_distance(x, [1.0, 2.0], mask), *m.neighbor_distance_error(x, 3.0, mask),
           *m.ring_radius_error(x, 2.0, mask), m.line_straightness(x, mask),
           m.collision_ratio(x, 3.0, mask)]
    return [np.asarray(a) for a in out]


@pytest.mark.parametrize("n, masked", [(0, False), (1, True), (3, True)])
def test_no_agent_gives_zero_everywhere(n, masked):
    x = np.full((2, n, 2), 60.0)  # (outside the arena, were they there)
    v = np.ones((2, n, 2))
    mask = np.zeros((2, n), bool) if masked else None
    for a in _scores(x, v, mask):
        assert a.shape == (2,)
        np.testing.assert_array_equal(a, 0.0)


def test_one_agent():
    x, v = np.array([[60.0, 0.0]]), np.array([[0.0, 2.0]])
    got = [float(a) for a in _scores(x, v)]
    # Phi, ratio, share, outside share/mean/mean outside, disconnected n/share, largest,
    # smallest, target, nn error/std, ring mean/rms, straightness, collision ratio
    assert got == pytest.approx([0.0, 1.0, 1.0, 1.0, 10.0, 10.0, 1, 1.0, 1.0, 1,
                                 math.hypot(59.0, 2.0), 0.0, 0.0, -2.0, 2.0, 0.0, 0.0])


# --- a short real flight --------------------------------------------------------


@pytest.fixture(scope="module")
def flight():
    """(T, B, N, D) true positions and velocities of 8 steps of 2 flocks of 5 flying apart
    in a small arena, and the arena."""
    import flockenv
    from flockenv.engine import BatchedFlock

    cfg = flockenv.make_config("flocking", n_agents=5, arena_size=10.0, init_spacing=2.0)
    core = BatchedFlock(cfg, 2)
    core.reset([11, 12])
    apart = _unit(72.0 * np.arange(5))
    actions = np.stack([apart, 0.5 * apart[::-1]])
    xs, vs = [], []
    for _ in range(8):
        core.step(actions)
        xs.append(core.state.pos[:, :5].copy())
        vs.append(core.state.vel[:, :5].copy())
    return np.stack(xs), np.stack(vs), core.arena


def test_batched_scores_on_a_flight_equal_per_step_calls(flight):
    x, v, arena = flight
    mask = np.ones(x.shape[:-1], bool)
    mask[2, 1, 3] = False  # one agent gone at one step of one flock
    calls = {
        "corr": lambda x, v, k: m.cluster_velocity_correlation(x, v, 4.0, mask=k),
        "speed": lambda x, v, k: (m.speed_ratio(v, 1.5, k),
                                  m.speed_within_tolerance(v, 1.5, 0.3, k)),
        "arena": lambda x, v, k: m.arena_scores(x, arena, k),
        "cohesion": lambda x, v, k: m.cohesion_scores(x, 4.0, k),
        "target": lambda x, v, k: m.target_distance(x, [1.0, -2.0], k),
        "nn": lambda x, v, k: m.neighbor_distance_error(x, 3.0, k),
        "ring": lambda x, v, k: m.ring_radius_error(x, 3.0, k),
        "line": lambda x, v, k: m.line_straightness(x, k),
        "coll": lambda x, v, k: m.collision_ratio(x, 3.0, k),
    }
    for name, call in calls.items():
        batched = np.asarray(call(x, v, mask))
        for t in range(x.shape[0]):
            for b in range(x.shape[1]):
                one = np.asarray(call(x[t, b], v[t, b], mask[t, b]))
                assert one.shape == batched[..., t, b].shape, name
                np.testing.assert_allclose(batched[..., t, b], one, err_msg=name, atol=1e-12)
    share, _, _ = m.arena_scores(x, arena)
    assert share.shape == (8, 2) and share.max() > 0  # the small arena was left
    assert m.cohesion_scores(x, 4.0)[0].max() > 0 and m.collision_ratio(x, 3.0).max() > 0


def test_fitness_of_a_flight_from_time_averaged_scores(flight):
    x, v, arena = flight
    n_disc, _, _, smallest = m.cohesion_scores(x, 4.0)
    f = m.fitness_2018(speed=m.mean_speed(v).mean(0),
                       collision_ratio=m.collision_ratio(x, 3.0).mean(0),
                       wall_distance=m.arena_scores(x, arena)[2].mean(0),
                       correlation=m.cluster_velocity_correlation(x, v, 4.0).mean(0),
                       disconnected=n_disc.mean(0), smallest_cluster=smallest.mean(0),
                       v_flock=2.0, n_agents=5)
    assert f.total.shape == (2,)
    np.testing.assert_allclose(f.total, np.prod(np.stack(f[1:]), axis=0))
    assert ((f.total >= 0) & (f.total <= 1)).all()


@pytest.mark.parametrize("call", [
    lambda: m.speed_ratio(np.ones((3, 2)), [1.0, 2.0, 3.0]),
    lambda: m.speed_within_tolerance(np.ones((3, 2)), [1.0, 2.0, 3.0]),
    lambda: m.neighbor_distance_error(np.ones((2, 3, 2)), [1.0, 2.0, 3.0]),
    lambda: m.ring_radius_error(np.ones((2, 3, 2)), [[1.0], [2.0]]),
    lambda: m.target_distance(np.ones((3, 2)), np.ones((3, 2))),
])
def test_per_flock_arguments_must_fit_the_flocks(call):
    """A per-flock value with more flocks than the states: an error, not a wider result."""
    with pytest.raises(ValueError, match="one per flock"):
        call()


@pytest.mark.parametrize("name, value", [("speed", -1.0), ("correlation", 1.5),
                                         ("correlation", np.nan), ("smallest_cluster", -2.0)])
def test_fitness_2018_rejects_values_out_of_range(name, value):
    with pytest.raises(ValueError, match=name):
        _hand_flight(**{name: value})


@pytest.mark.parametrize("value", [True, "2", None])
def test_fitness_tolerances_reject_non_numbers(value):
    with pytest.raises(ValueError, match="FitnessTolerances.r_tol must be a finite number > 0"):
        m.FitnessTolerances(r_tol=value)


def test_fitness_tolerances_take_numpy_numbers():
    assert m.FitnessTolerances(r_tol=np.float32(3.0)).r_tol == 3.0


def test_precomputed_components_give_the_same_cluster_scores():
    rng = np.random.default_rng(3)
    x = rng.uniform(0.0, 60.0, (3, 12, 2))
    v = rng.normal(size=(3, 12, 2))
    mask = rng.uniform(size=(3, 12)) > 0.2
    linked = m.clusters(x, 15.0, mask=mask)
    assert np.array_equal(m.cluster_velocity_correlation(x, v, 15.0, mask=mask, components=linked),
                          m.cluster_velocity_correlation(x, v, 15.0, mask=mask))
    for a, b in zip(m.cohesion_scores(x, 15.0, mask=mask, components=linked),
                    m.cohesion_scores(x, 15.0, mask=mask)):
        assert np.array_equal(a, b)
    # they are used, not recomputed: other components give other scores
    other = m.clusters(x, 40.0, mask=mask)
    assert not np.array_equal(m.cohesion_scores(x, 15.0, mask=mask, components=other)[2],
                              m.cohesion_scores(x, 15.0, mask=mask)[2])
