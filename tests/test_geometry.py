"""Tests for flockenv.geometry (hand-computed values)."""

import math

import numpy as np
import pytest

from flockenv.geometry import Arena, WaypointPath

SQ = Arena("square", 100.0)


def sd_vec(fn, p):
    sd, vec = fn(np.asarray(p, dtype=float))
    return float(sd), np.asarray(vec)


# ---------------------------------------------------------------- square wall
def test_square_center_and_near_face():
    sd, vec = sd_vec(SQ.wall, (0.0, 0.0))
    assert sd == pytest.approx(50.0)
    assert np.allclose(np.linalg.norm(vec), 50.0)
    sd, vec = sd_vec(SQ.wall, (45.0, 0.0))
    assert sd == pytest.approx(5.0)
    assert np.allclose(vec, (5.0, 0.0))
    sd, vec = sd_vec(SQ.wall, (0.0, -48.0))
    assert sd == pytest.approx(2.0)
    assert np.allclose(vec, (0.0, -2.0))


def test_square_outside_face_and_corner():
    sd, vec = sd_vec(SQ.wall, (60.0, 0.0))
    assert sd == pytest.approx(-10.0)
    assert np.allclose(vec, (-10.0, 0.0))
    sd, vec = sd_vec(SQ.wall, (60.0, 60.0))
    assert sd == pytest.approx(-math.sqrt(200.0))
    assert np.allclose(vec, (-10.0, -10.0))
    # inside near a corner: nearest face is the closer one
    sd, vec = sd_vec(SQ.wall, (47.0, 49.0))
    assert sd == pytest.approx(1.0)
    assert np.allclose(vec, (0.0, 1.0))


def test_square_offset_center_and_dtype():
    a = Arena("square", 10.0, center=(100.0, -5.0))
    sd, vec = a.wall(np.array([104.0, -5.0], dtype=np.float32))
    assert sd.dtype == np.float64 and vec.dtype == np.float64
    assert float(sd) == pytest.approx(1.0)
    assert np.allclose(vec, (1.0, 0.0))


# ---------------------------------------------------------------- circle / ring
def test_circle_wall():
    c = Arena("circle", 50.0)
    sd, vec = sd_vec(c.wall, (30.0, 40.0))
    assert sd == pytest.approx(0.0, abs=1e-12)
    assert np.allclose(vec, 0.0)
    sd, vec = sd_vec(c.wall, (0.0, 20.0))
    assert sd == pytest.approx(30.0)
    assert np.allclose(vec, (0.0, 30.0))
    sd, vec = sd_vec(c.wall, (60.0, 80.0))  # r = 100
    assert sd == pytest.approx(-50.0)
    assert np.allclose(vec, (-30.0, -40.0))
    sd, vec = sd_vec(c.wall, (0.0, 0.0))
    assert sd == pytest.approx(50.0)
    assert np.all(np.isfinite(vec)) and np.linalg.norm(vec) == pytest.approx(50.0)


def test_ring_wall():
    r = Arena("ring", 45.0, inner_radius=15.0)
    sd, vec = sd_vec(r.wall, (20.0, 0.0))
    assert sd == pytest.approx(5.0)
    assert np.allclose(vec, (-5.0, 0.0))  # toward the center (inner boundary)
    sd, vec = sd_vec(r.wall, (0.0, 40.0))
    assert sd == pytest.approx(5.0)
    assert np.allclose(vec, (0.0, 5.0))  # outward
    sd, vec = sd_vec(r.wall, (-10.0, 0.0))
    assert sd == pytest.approx(-5.0)  # inside the hole
    assert np.allclose(vec, (-5.0, 0.0))  # out of the hole, away from center
    sd, vec = sd_vec(r.wall, (50.0, 0.0))
    assert sd == pytest.approx(-5.0)
    assert np.allclose(vec, (-5.0, 0.0))


def test_ring_center_point_no_nan():
    r = Arena("ring", 45.0, inner_radius=15.0)
    sd, vec = r.wall(np.zeros(2))
    assert float(sd) == pytest.approx(-15.0)
    assert np.all(np.isfinite(vec))
    assert np.linalg.norm(vec) == pytest.approx(15.0)
    sd2, vec2 = r.wall(np.zeros(2))
    assert np.array_equal(vec, vec2)


def test_shape_none():
    a = Arena("none", 1.0)
    sd, vec = a.wall(np.ones((3, 2)))
    assert sd.shape == (3,) and np.all(np.isposinf(sd))
    assert vec.shape == (3, 2) and np.all(vec == 0.0)
    assert np.all(a.contains(np.full((5, 2), 1e9)))


# ---------------------------------------------------------------- obstacles
def test_no_obstacles():
    assert not SQ.has_obstacles
    sd, vec = SQ.obstacles(np.zeros((4, 2)))
    assert np.all(np.isposinf(sd)) and np.all(vec == 0.0)


def test_circle_obstacle():
    a = Arena("square", 100.0, obstacle_circles=(((20.0, 0.0), 5.0),))
    assert a.has_obstacles
    sd, vec = sd_vec(a.obstacles, (10.0, 0.0))
    assert sd == pytest.approx(5.0)
    assert np.allclose(vec, (5.0, 0.0))  # toward the obstacle
    sd, vec = sd_vec(a.obstacles, (22.0, 0.0))
    assert sd == pytest.approx(-3.0)
    assert np.allclose(vec, (3.0, 0.0))  # out of the obstacle
    sd, vec = sd_vec(a.obstacles, (20.0, 0.0))  # at its centre
    assert sd == pytest.approx(-5.0) and np.all(np.isfinite(vec))


def test_nearest_of_two_circles():
    a = Arena("none", 1.0, obstacle_circles=(((20.0, 0.0), 5.0), ((-10.0, 0.0), 2.0)))
    sd, vec = sd_vec(a.obstacles, (0.0, 0.0))
    assert sd == pytest.approx(8.0)
    assert np.allclose(vec, (-8.0, 0.0))


SQUARE_POLY = ((0.0, 0.0), (10.0, 0.0), (10.0, 10.0), (0.0, 10.0))  # ccw
TRIANGLE = ((0.0, 0.0), (0.0, 10.0), (10.0, 0.0))  # cw, hypotenuse x + y = 10


def test_polygon_square_obstacle():
    a = Arena("none", 1.0, obstacle_polygons=(SQUARE_POLY,))
    sd, vec = sd_vec(a.obstacles, (5.0, 5.0))
    assert sd == pytest.approx(-5.0)
    assert np.linalg.norm(vec) == pytest.approx(5.0)
    sd, vec = sd_vec(a.obstacles, (2.0, 5.0))
    assert sd == pytest.approx(-2.0)
    assert np.allclose(vec, (-2.0, 0.0))
    sd, vec = sd_vec(a.obstacles, (15.0, 5.0))  # to an edge
    assert sd == pytest.approx(5.0)
    assert np.allclose(vec, (-5.0, 0.0))
    sd, vec = sd_vec(a.obstacles, (13.0, 14.0))  # to the vertex (10, 10)
    assert sd == pytest.approx(5.0)
    assert np.allclose(vec, (-3.0, -4.0))
    sd, vec = sd_vec(a.obstacles, (10.0, 3.0))  # on the boundary
    assert sd == pytest.approx(0.0, abs=1e-12)


def test_polygon_triangle_obstacle():
    a = Arena("none", 1.0, obstacle_polygons=(TRIANGLE,))
    sd, vec = sd_vec(a.obstacles, (1.0, 1.0))
    assert sd == pytest.approx(-1.0)
    assert np.linalg.norm(vec) == pytest.approx(1.0)
    sd, vec = sd_vec(a.obstacles, (6.0, 6.0))  # beyond the hypotenuse
    assert sd == pytest.approx(2.0 / math.sqrt(2.0))
    assert np.allclose(vec, (-1.0, -1.0))
    sd, vec = sd_vec(a.obstacles, (-3.0, -4.0))  # to vertex (0, 0)
    assert sd == pytest.approx(5.0)
    assert np.allclose(vec, (3.0, 4.0))
    sd, vec = sd_vec(a.obstacles, (4.0, 4.0))  # inside, nearest hypotenuse
    assert sd == pytest.approx(-2.0 / math.sqrt(2.0))
    assert np.allclose(vec, (1.0, 1.0))


def test_polygons_and_circles_mixed():
    a = Arena(
        "none",
        1.0,
        obstacle_circles=(((30.0, 5.0), 2.0),),
        obstacle_polygons=(SQUARE_POLY, ((50.0, 0.0), (60.0, 0.0), (55.0, 8.0))),
    )
    pts = np.array([[5.0, 5.0], [24.0, 5.0], [55.0, 2.0], [15.0, 5.0]])
    sd, vec = a.obstacles(pts)
    assert sd[0] == pytest.approx(-5.0)
    assert sd[1] == pytest.approx(4.0) and np.allclose(vec[1], (4.0, 0.0))
    assert sd[2] == pytest.approx(-2.0) and np.allclose(vec[2], (0.0, -2.0))
    assert sd[3] == pytest.approx(5.0) and np.allclose(vec[3], (-5.0, 0.0))


# ---------------------------------------------------------------- combined
def test_signed_distance_picks_nearer():
    a = Arena("square", 100.0, obstacle_circles=(((20.0, 0.0), 5.0),))
    sd, vec = sd_vec(a.signed_distance, (10.0, 0.0))  # obstacle 5 away, wall 40
    assert sd == pytest.approx(5.0) and np.allclose(vec, (5.0, 0.0))
    sd, vec = sd_vec(a.signed_distance, (-47.0, 0.0))  # wall 3 away
    assert sd == pytest.approx(3.0) and np.allclose(vec, (-3.0, 0.0))
    sd, vec = sd_vec(a.signed_distance, (21.0, 0.0))  # inside obstacle
    assert sd == pytest.approx(-4.0) and np.allclose(vec, (4.0, 0.0))


def test_outside_and_contains():
    a = Arena("circle", 50.0, obstacle_circles=(((20.0, 0.0), 5.0),))
    pts = np.array([[0.0, 0.0], [60.0, 0.0], [20.0, 1.0], [50.0, 0.0]])
    out, dist = a.outside(pts)
    assert out.dtype == bool
    assert out.tolist() == [False, True, True, False]
    assert np.allclose(dist, [0.0, 10.0, 4.0, 0.0])
    assert a.contains(pts).tolist() == [True, False, False, True]
    assert np.all(dist >= 0.0)


def test_batching_matches_per_point():
    rng = np.random.default_rng(0)
    a = Arena(
        "ring",
        45.0,
        inner_radius=15.0,
        obstacle_circles=(((30.0, 0.0), 4.0),),
        obstacle_polygons=(((-35.0, -5.0), (-25.0, -5.0), (-30.0, 5.0)),),
    )
    pts = rng.uniform(-60.0, 60.0, size=(3, 4, 2))
    for fn in (a.wall, a.obstacles, a.signed_distance):
        sd, vec = fn(pts)
        assert sd.shape == (3, 4) and vec.shape == (3, 4, 2)
        for i in range(3):
            for j in range(4):
                s1, v1 = fn(pts[i, j])
                assert s1.shape == () and v1.shape == (2,)
                assert float(s1) == pytest.approx(sd[i, j])
                assert np.allclose(v1, vec[i, j])
                # the vector reaches the boundary: |vec| == |sd|
                assert np.linalg.norm(v1) == pytest.approx(abs(float(s1)))
    out, dist = a.outside(pts)
    assert out.shape == (3, 4) and dist.shape == (3, 4)


def test_dim3_box_and_ball():
    box = Arena("square", 10.0, center=(0.0, 0.0, 0.0))
    assert box.dim == 3
    sd, vec = sd_vec(box.wall, (0.0, 0.0, 4.0))
    assert sd == pytest.approx(1.0) and np.allclose(vec, (0.0, 0.0, 1.0))
    sd, vec = sd_vec(box.wall, (6.0, 7.0, 8.0))
    assert sd == pytest.approx(-math.sqrt(1 + 4 + 9))
    assert np.allclose(vec, (-1.0, -2.0, -3.0))
    ball = Arena("circle", 5.0, center=(0.0, 0.0, 0.0), obstacle_circles=(((0.0, 0.0, 2.0), 1.0),))
    sd, vec = sd_vec(ball.wall, (0.0, 3.0, 4.0))
    assert sd == pytest.approx(0.0, abs=1e-12)
    sd, vec = sd_vec(ball.wall, (0.0, 0.0, 10.0))
    assert sd == pytest.approx(-5.0) and np.allclose(vec, (0.0, 0.0, -5.0))
    sd, vec = sd_vec(ball.obstacles, (0.0, 0.0, -1.0))
    assert sd == pytest.approx(2.0) and np.allclose(vec, (0.0, 0.0, 2.0))
    sd, vec = ball.signed_distance(np.zeros((2, 5, 3)))
    assert sd.shape == (2, 5) and vec.shape == (2, 5, 3)
    with pytest.raises(ValueError):
        box.wall(np.zeros(2))  # wrong point dimension


# ---------------------------------------------------------------- validation
@pytest.mark.parametrize(
    "kwargs, match",
    [
        (dict(shape="hex", size=10.0), "shape"),
        (dict(shape="square", size=0.0), "size"),
        (dict(shape="circle", size=-1.0), "size"),
        (dict(shape="square", size=float("nan")), "size"),
        (dict(shape="ring", size=45.0, inner_radius=50.0), "inner_radius"),
        (dict(shape="ring", size=45.0, inner_radius=45.0), "inner_radius"),
        (dict(shape="ring", size=45.0, inner_radius=-1.0), "inner_radius"),
        (dict(shape="circle", size=10.0, center=()), "center"),
        (dict(shape="circle", size=10.0, obstacle_circles=(((0.0, 0.0), 0.0),)), "radius"),
        (dict(shape="circle", size=10.0, obstacle_circles=(((0.0, 0.0, 0.0), 1.0),)), "center"),
        (dict(shape="circle", size=10.0, obstacle_polygons=(((0.0, 0.0), (1.0, 0.0)),)), "obstacle_polygons"),
        (
            dict(shape="circle", size=10.0, center=(0.0, 0.0, 0.0),
                 obstacle_polygons=(((0.0, 0.0), (1.0, 0.0), (0.0, 1.0)),)),
            "obstacle_polygons",
        ),
    ],
)
def test_arena_validation(kwargs, match):
    with pytest.raises(ValueError, match=match):
        Arena(**kwargs)


def test_arena_validation_messages():
    with pytest.raises(ValueError) as e:
        Arena("hex", 10.0)
    assert "['none', 'circle', 'ring', 'square']" in str(e.value) and "'hex'" in str(e.value)
    with pytest.raises(ValueError) as e:
        Arena("ring", 45.0, inner_radius=50.0)
    assert "[0, size)" in str(e.value) and "50.0" in str(e.value)


def test_arena_is_frozen_and_hashable():
    a = Arena("circle", 10.0, obstacle_circles=(((1.0, 1.0), 1.0),))
    with pytest.raises(Exception):
        a.size = 5.0
    assert a == Arena("circle", 10.0, obstacle_circles=(((1.0, 1.0), 1.0),))
    hash(a)


# ---------------------------------------------------------------- waypoints
RECT = ((0.0, 0.0), (60.0, 0.0), (60.0, 40.0), (0.0, 40.0))


def test_waypoint_length_period():
    w = WaypointPath(RECT, speed=2.0)
    assert w.length == pytest.approx(200.0)
    assert w.period == pytest.approx(100.0)
    assert WaypointPath(RECT, speed=2.0, loop=False).length == pytest.approx(160.0)


def test_waypoint_positions():
    w = WaypointPath(RECT, speed=2.0)
    t = np.array([0.0, 15.0, 30.0, 40.0, 60.0, 90.0, 100.0, 115.0, -5.0])
    pos = w.position(t)
    assert pos.shape == (9, 2) and pos.dtype == np.float64
    expected = [(0, 0), (30, 0), (60, 0), (60, 20), (40, 40), (0, 20), (0, 0), (30, 0), (0, 0)]
    assert np.allclose(pos, expected)
    assert np.allclose(w.position(15.0), (30.0, 0.0))
    assert w.position(np.zeros((2, 3))).shape == (2, 3, 2)


def test_waypoint_velocities():
    w = WaypointPath(RECT, speed=2.0)
    v = w.velocity(np.array([10.0, 40.0, 60.0, 90.0, 30.0, 0.0, 100.0]))
    expected = [(2, 0), (0, 2), (-2, 0), (0, -2), (0, 2), (2, 0), (2, 0)]  # vertices: outgoing edge
    assert np.allclose(v, expected)
    assert np.allclose(np.linalg.norm(v, axis=-1), 2.0)


def test_waypoint_no_loop_stops():
    w = WaypointPath(RECT, speed=2.0, loop=False)
    assert w.period == pytest.approx(80.0)
    t = np.array([79.0, 80.0, 200.0])
    assert np.allclose(w.position(t), [(2.0, 40.0), (0.0, 40.0), (0.0, 40.0)])
    assert np.allclose(w.velocity(t), [(-2.0, 0.0), (0.0, 0.0), (0.0, 0.0)])


def test_waypoint_repeated_points_no_nan():
    w = WaypointPath(((0.0, 0.0), (10.0, 0.0), (10.0, 0.0), (10.0, 10.0)), speed=1.0, loop=False)
    t = np.linspace(0.0, 30.0, 61)
    pos, vel = w.position(t), w.velocity(t)
    assert np.all(np.isfinite(pos)) and np.all(np.isfinite(vel))
    assert np.allclose(w.position(10.0), (10.0, 0.0))
    assert np.allclose(w.velocity(10.0), (0.0, 1.0))
    assert np.allclose(w.position(15.0), (10.0, 5.0))
    still = WaypointPath(((1.0, 2.0), (1.0, 2.0)), speed=1.0)
    assert still.length == 0.0
    assert np.allclose(still.position([0.0, 5.0]), (1.0, 2.0))
    assert np.allclose(still.velocity([0.0, 5.0]), 0.0)


def test_waypoint_3d():
    w = WaypointPath(((0.0, 0.0, 0.0), (0.0, 0.0, 10.0)), speed=1.0)
    assert w.length == pytest.approx(20.0)
    assert np.allclose(w.position(15.0), (0.0, 0.0, 5.0))
    assert np.allclose(w.velocity(15.0), (0.0, 0.0, -1.0))


@pytest.mark.parametrize(
    "kwargs, match",
    [
        (dict(waypoints=((0.0, 0.0),), speed=1.0), "waypoints"),
        (dict(waypoints=((0.0, 0.0), (1.0, 0.0, 0.0)), speed=1.0), "waypoints"),
        (dict(waypoints=RECT, speed=0.0), "speed"),
        (dict(waypoints=RECT, speed=-2.0), "speed"),
        (dict(waypoints=RECT, speed=2.0, loop="yes"), "loop"),
    ],
)
def test_waypoint_validation(kwargs, match):
    with pytest.raises(ValueError, match=match):
        WaypointPath(**kwargs)
