"""Tests for flockenv.metrics against hand-computed values."""

import numpy as np
import pytest

from flockenv import metrics as m


def _unit(deg):
    """Unit vectors (k, 2) at the given angles in degrees."""
    a = np.deg2rad(np.asarray(deg, dtype=float))
    return np.stack([np.cos(a), np.sin(a)], axis=-1)


def _pair(p0, p1, r):
    """segment_collisions for agent 0 fixed at the origin, agent 1 moving p0 -> p1."""
    x0 = np.array([[0.0, 0.0], p0])
    x1 = np.array([[0.0, 0.0], p1])
    touched, fraction, entered = m.segment_collisions(x0, x1, r)
    return touched[0, 1], fraction[0, 1], entered[0, 1]


# --- unit vectors / velocity correlation (eq. 10) ---------------------------


def test_unit_vectors_normalise_and_zero_below_eps():
    v = np.array([[3.0, 4.0], [0.0, 0.0], [1e-12, 0.0]])
    u = m.unit_vectors(v)
    np.testing.assert_allclose(u, [[0.6, 0.8], [0.0, 0.0], [0.0, 0.0]])


def test_phi_aligned_is_one():
    v = np.tile([[2.0, 1.0]], (5, 1)) * np.arange(1, 6)[:, None]
    assert m.velocity_correlation(v) == pytest.approx(1.0)


def test_phi_two_opposed_is_minus_one():
    assert m.velocity_correlation([[1.0, 0.0], [-3.0, 0.0]]) == pytest.approx(-1.0)


def test_phi_three_at_0_90_180():
    # pairs: cos 90 + cos 180 + cos 90 over 3 pairs
    assert m.velocity_correlation(_unit([0, 90, 180])) == pytest.approx(-1.0 / 3.0)


def test_phi_isotropic_is_small():
    rng = np.random.default_rng(0)
    v = rng.normal(size=(2000, 2))
    assert abs(m.velocity_correlation(v)) < 0.01


def test_phi_zero_speed_agent_counts_in_denominator():
    # pairs (0,1)=1, (0,2)=0, (1,2)=0 -> 1/3
    v = [[1.0, 0.0], [2.0, 0.0], [0.0, 0.0]]
    assert m.velocity_correlation(v) == pytest.approx(1.0 / 3.0)


def test_phi_single_and_empty_flock_is_zero():
    assert m.velocity_correlation(np.ones((1, 2))) == 0.0
    assert m.velocity_correlation(np.zeros((0, 2))) == 0.0


def test_phi_matches_pairwise_definition_in_3d():
    rng = np.random.default_rng(1)
    v = rng.normal(size=(7, 3))
    u = v / np.linalg.norm(v, axis=-1, keepdims=True)
    i, j = np.triu_indices(7, 1)
    expected = np.mean(np.sum(u[i] * u[j], axis=-1))
    assert m.velocity_correlation(v) == pytest.approx(expected)


# --- batching -----------------------------------------------------------------


def test_batched_inputs_match_per_element():
    rng = np.random.default_rng(2)
    x = rng.uniform(0, 10, size=(3, 4, 6, 2))
    v = rng.normal(size=(3, 4, 6, 2))
    phi = m.velocity_correlation(v)
    loc, cnt = m.local_velocity_correlation(x, v, 5.0, return_count=True)
    agent = m.agent_velocity_correlation(x, v, 5.0)
    mean, std = m.nearest_neighbor_stats(x)
    labels, ncl, big = m.clusters(x, 3.0)
    assert phi.shape == loc.shape == cnt.shape == mean.shape == ncl.shape == (3, 4)
    assert agent.shape == labels.shape == (3, 4, 6)
    for a in range(3):
        for b in range(4):
            xs, vs = x[a, b], v[a, b]
            assert phi[a, b] == pytest.approx(m.velocity_correlation(vs))
            lv, lc = m.local_velocity_correlation(xs, vs, 5.0, return_count=True)
            assert (loc[a, b], cnt[a, b]) == (pytest.approx(lv), lc)
            np.testing.assert_allclose(agent[a, b], m.agent_velocity_correlation(xs, vs, 5.0))
            mu, sd = m.nearest_neighbor_stats(xs)
            assert (mean[a, b], std[a, b]) == (pytest.approx(mu), pytest.approx(sd))
            lab, n_, g = m.clusters(xs, 3.0)
            np.testing.assert_array_equal(labels[a, b], lab)
            assert (ncl[a, b], big[a, b]) == (n_, g)


# --- pair distances / neighbourhood correlations ------------------------------


def test_pair_distances_symmetric_zero_diagonal():
    d = m.pair_distances([[0.0, 0.0], [3.0, 4.0], [0.0, 4.0]])
    np.testing.assert_allclose(d, [[0, 5, 4], [5, 0, 3], [4, 3, 0]])


def test_agent_correlation_radius_excludes_far_agent():
    # agents 0,1 at distance 1 with 90 deg between them; agent 2 far, opposite to 0
    x = [[0.0, 0.0], [1.0, 0.0], [10.0, 0.0]]
    v = _unit([0, 90, 180])
    got = m.agent_velocity_correlation(x, v, 2.0)
    np.testing.assert_allclose(got, [0.0, 0.0, 0.0], atol=1e-12)
    got_inf = m.agent_velocity_correlation(x, v, np.inf)
    # agent 0: (cos90 + cos180)/2, agent 1: (cos90 + cos90)/2, agent 2: (-1 + 0)/2
    np.testing.assert_allclose(got_inf, [-0.5, 0.0, -0.5], atol=1e-12)


def test_agent_correlation_hand_value_with_two_neighbours():
    x = [[0.0, 0.0], [1.0, 0.0], [0.0, 1.0], [50.0, 0.0]]
    v = _unit([0, 0, 60, 0])
    got = m.agent_velocity_correlation(x, v, 2.0)
    # agent 0: (1 + 0.5)/2; agent 1: (1 + 0.5)/2; agent 2: (0.5 + 0.5)/2; agent 3: none
    np.testing.assert_allclose(got, [0.75, 0.75, 0.5, 0.0], atol=1e-12)


def test_agent_correlation_mask_removes_agent():
    x = [[0.0, 0.0], [1.0, 0.0], [2.0, 0.0]]
    v = _unit([0, 180, 0])
    got = m.agent_velocity_correlation(x, v, np.inf, mask=[True, False, True])
    np.testing.assert_allclose(got, [1.0, 0.0, 1.0], atol=1e-12)


def test_local_correlation_value_and_pair_count():
    # headings 0, 0, 180 deg; pairs closer than 2: (0,1) -> +1 and (1,2) -> -1
    x = [[0.0, 0.0], [1.5, 0.0], [3.0, 0.0], [20.0, 0.0]]
    v = _unit([0, 0, 180, 0])
    value, count = m.local_velocity_correlation(x, v, 2.0, return_count=True)
    assert count == 2  # (0,1) and (1,2)
    assert value == pytest.approx((1.0 - 1.0) / 2)
    value, count = m.local_velocity_correlation(x[:3], v[:3], 3.5, return_count=True)
    assert count == 3
    assert value == pytest.approx((1.0 - 1.0 - 1.0) / 3)


def test_local_correlation_no_pair_is_zero():
    value, count = m.local_velocity_correlation(
        [[0.0, 0.0], [10.0, 0.0]], [[1.0, 0.0], [1.0, 0.0]], 1.0, return_count=True
    )
    assert (value, count) == (0.0, 0)


# --- nearest neighbours -------------------------------------------------------


def test_nearest_neighbor_stats_on_a_line():
    x = [[0.0, 0.0], [3.0, 0.0], [7.0, 0.0]]
    np.testing.assert_allclose(m.nearest_neighbor_distances(x), [3.0, 3.0, 4.0])
    mean, std = m.nearest_neighbor_stats(x)
    assert mean == pytest.approx(10.0 / 3.0)
    # deviations -1/3, -1/3, 2/3 -> variance (1 + 1 + 4) / 27 = 2/9
    assert std == pytest.approx(np.sqrt(2.0) / 3.0)


def test_nearest_neighbor_single_agent_conventions():
    x = [[1.0, 2.0]]
    assert np.isinf(m.nearest_neighbor_distances(x)).all()
    mean, std = m.nearest_neighbor_stats(x)
    assert (mean, std) == (0.0, 0.0)


def test_nearest_neighbor_coincident_agents():
    mean, std = m.nearest_neighbor_stats([[1.0, 1.0], [1.0, 1.0]])
    assert (mean, std) == (0.0, 0.0)


# --- collisions ---------------------------------------------------------------


def test_collision_matrix_and_count():
    x = [[0.0, 0.0], [0.5, 0.0], [0.0, 0.9], [5.0, 5.0]]
    c = m.collision_matrix(x, 1.0)
    expected = np.zeros((4, 4), dtype=bool)
    expected[[0, 1, 0, 2], [1, 0, 2, 0]] = True  # (1,2) are 1.03 apart
    np.testing.assert_array_equal(c, expected)
    assert m.count_collisions(x, 1.0) == 2


def test_count_collisions_coincident_agents():
    assert m.count_collisions(np.zeros((3, 2)), 0.1) == 3


def test_segment_fly_through():
    touched, fraction, entered = _pair([-10.0, 0.0], [10.0, 0.0], 3.0)
    assert fraction == pytest.approx(0.3)
    assert touched and entered


def test_segment_stays_inside():
    touched, fraction, entered = _pair([1.0, 0.0], [0.0, 2.0], 3.0)
    assert fraction == pytest.approx(1.0)
    assert touched and not entered


def test_segment_never_near():
    touched, fraction, entered = _pair([-10.0, 5.0], [10.0, 5.0], 3.0)
    assert fraction == 0.0
    assert not touched and not entered


def test_segment_zero_relative_motion():
    # both agents translate together: relative position constant
    x0 = np.array([[0.0, 0.0], [1.0, 0.0], [10.0, 0.0]])
    touched, fraction, entered = m.segment_collisions(x0, x0 + [4.0, -2.0], 3.0)
    assert fraction[0, 1] == 1.0 and touched[0, 1] and not entered[0, 1]
    assert fraction[0, 2] == 0.0 and not touched[0, 2] and not entered[0, 2]


def test_segment_coincident_agents():
    x0 = np.zeros((2, 2))
    touched, fraction, entered = m.segment_collisions(x0, x0, 1.0)
    np.testing.assert_array_equal(fraction, [[0.0, 1.0], [1.0, 0.0]])
    np.testing.assert_array_equal(touched, [[False, True], [True, False]])
    assert not entered.any()


def test_segment_tangent_pass_has_zero_fraction():
    with np.errstate(all="raise"):
        touched, fraction, entered = _pair([-10.0, 3.0], [10.0, 3.0], 3.0)
    assert fraction == 0.0
    assert not touched and not entered


def test_segment_moving_in_from_outside():
    # distance 10 -> 0 along a line, inside (|p| < 2) for s in (0.8, 1]
    touched, fraction, entered = _pair([10.0, 0.0], [0.0, 0.0], 2.0)
    assert fraction == pytest.approx(0.2)
    assert touched and entered


def test_segment_outputs_symmetric_and_finite():
    rng = np.random.default_rng(3)
    x0 = rng.uniform(0, 5, size=(2, 8, 2))
    x1 = x0 + rng.normal(size=(2, 8, 2))
    x1[:, 1] = x0[:, 1]  # some pairs with one agent static
    touched, fraction, entered = m.segment_collisions(x0, x1, 1.5)
    assert np.isfinite(fraction).all()
    assert ((fraction >= 0) & (fraction <= 1)).all()
    for arr in (touched, fraction, entered):
        np.testing.assert_array_equal(arr, np.swapaxes(arr, -1, -2))
        assert not np.diagonal(arr, axis1=-2, axis2=-1).any()
    assert (entered <= touched).all()


# --- clusters -----------------------------------------------------------------


def test_clusters_two_groups_and_isolated_agent():
    x = [[0, 0], [20, 0], [1, 0], [21, 0], [22, 0], [50, 50]]
    labels, n_clusters, largest = m.clusters(x, 1.5)
    np.testing.assert_array_equal(labels, [0, 1, 0, 1, 1, 5])
    assert n_clusters == 3
    assert largest == 3


def test_clusters_transitive_chain():
    # consecutive agents 1 apart, listed out of order: only linked transitively
    x = [[4.0, 0.0], [0.0, 0.0], [3.0, 0.0], [1.0, 0.0], [2.0, 0.0]]
    labels, n_clusters, largest = m.clusters(x, 1.1)
    np.testing.assert_array_equal(labels, [0, 0, 0, 0, 0])
    assert (n_clusters, largest) == (1, 5)


def test_clusters_mask_breaks_chain():
    x = [[0.0, 0.0], [1.0, 0.0], [2.0, 0.0], [3.0, 0.0]]
    labels, n_clusters, largest = m.clusters(x, 1.1, mask=[True, False, True, True])
    np.testing.assert_array_equal(labels, [0, -1, 2, 2])
    assert (n_clusters, largest) == (2, 2)


def test_clusters_all_masked():
    labels, n_clusters, largest = m.clusters(np.zeros((3, 2)), 1.0, mask=[False] * 3)
    np.testing.assert_array_equal(labels, [-1, -1, -1])
    assert (n_clusters, largest) == (0, 0)


# --- speed --------------------------------------------------------------------


def test_mean_speed():
    assert m.mean_speed([[3.0, 4.0], [0.0, 0.0], [0.0, 2.0]]) == pytest.approx(7.0 / 3.0)


def test_arena_exits_counts_agents_outside_and_how_far():
    from flockenv.geometry import Arena

    arena = Arena(shape="square", size=100.0, obstacle_circles=(((0.0, 0.0), 5.0),))
    x = np.array([[[0.0, 2.0], [60.0, 0.0], [0.0, -70.0], [20.0, 20.0]]])  # obstacle, 10 m, 20 m, in
    n, far, dist = m.arena_exits(x, arena)
    assert n.tolist() == [3]
    assert far.tolist() == [20.0]
    np.testing.assert_allclose(dist, [[3.0, 10.0, 20.0, 0.0]])


def test_masked_metrics_ignore_masked_out_agents():
    x = np.array([[0.0, 0.0], [3.0, 0.0], [7.0, 0.0], [100.0, 0.0]])
    v = np.array([[1.0, 0.0], [1.0, 0.0], [1.0, 0.0], [-1.0, 0.0]])
    keep = np.array([True, True, True, False])
    assert m.velocity_correlation(v, mask=keep) == pytest.approx(1.0)
    assert m.velocity_correlation(v) == pytest.approx((3 - 3) / 6)
    assert m.local_velocity_correlation(x, v, np.inf, mask=keep) == pytest.approx(1.0)
    mean, std = m.nearest_neighbor_stats(x, mask=keep)
    assert mean == pytest.approx(10 / 3) and std == pytest.approx(np.std([3, 3, 4]))
    assert m.mean_speed(v * [[1], [2], [3], [9]], mask=keep) == pytest.approx(2.0)
    assert m.velocity_correlation(v, mask=[True, False, False, False]) == 0.0
