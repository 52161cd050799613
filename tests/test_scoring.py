"""Tests for the whole-task scores of flockenv.scoring: which scores a task has, and
FlightScores held to values computed by hand on small recorded flights (true states set
step by step), plus one short real flight through the benchmark's ``fly``."""

import math
from types import SimpleNamespace

import numpy as np
import pytest

from flockenv.evaluation.fly import fly
from flockenv.config import make_config
from flockenv.scoring import FlightScores, applicable, deciding
from flockenv.task.target import Target

FITNESS_PARTS = ("speed", "collisions", "wall", "correlation", "disconnected", "cluster")


class RecordedFlight:
    """``B`` flocks of ``cfg`` whose true states a test sets before every decision step,
    scored by a :class:`FlightScores` that reads them as it reads a
    :class:`~flockenv.engine.BatchedFlock`: the config, the episode's commands, the state
    (a leader, where the task has one, in the slot after the copters), the real arena and
    the real target."""

    def __init__(self, cfg, batch_size=1, v_flock=None):
        self.cfg, self.B, self.N = cfg, batch_size, cfg.n_agents
        slots, dim = cfg.n_agents + cfg.n_leaders, cfg.physics.dim
        self.state = SimpleNamespace(pos=np.zeros((batch_size, slots, dim)),
                                     vel=np.zeros((batch_size, slots, dim)),
                                     alive=np.ones((batch_size, slots), dtype=bool), tick=0)
        speed = cfg.task.v_flock if v_flock is None else v_flock
        self.episode = SimpleNamespace(r0=np.full(batch_size, cfg.task.r0),
                                       v_flock=np.broadcast_to(np.asarray(speed, float),
                                                               (batch_size,)).copy())
        self.arena = self.area = cfg.make_arena()   # (no task of its own owns obstacles)
        self.target = Target(cfg, batch_size)
        self.scores = FlightScores(self)
        self.steps = 0

    def step(self, pos=None, vel=None, phi=0.0, collisions=0):
        """One decision step ending in positions ``pos`` and velocities ``vel`` (each
        broadcast to every flock, ``(slots, dim)``; None keeps the last), with the step
        table's order ``phi`` and ``collisions`` events."""
        self.steps += 1
        self.state.tick = self.steps * self.cfg.ticks_per_decision
        if pos is not None:
            self.state.pos[:] = pos
        if vel is not None:
            self.state.vel[:] = vel
        time = self.steps * self.cfg.physics.dt_decision
        metrics = {"time": np.full(self.B, time), "phi": np.full(self.B, float(phi)),
                   "collisions": np.full(self.B, float(collisions)),
                   "n_alive": self.state.alive[:, :self.N].sum(axis=1).astype(float)}
        self.scores.add(SimpleNamespace(metrics=metrics))
        return time

    def fly(self, states):
        """Fly every step of the episode; ``states(time)`` gives that step's ``(pos, vel)``."""
        for _ in range(self.cfg.n_steps):
            time = (self.steps + 1) * self.cfg.physics.dt_decision
            pos, vel = states(time)
            self.step(pos, vel)
        return self.scores.result()


def _along_x(speeds):
    """Velocities (k, 2) along +x with the given speeds."""
    return np.array([[s, 0.0] for s in speeds])


# --- which scores a task has ----------------------------------------------------


def test_flocking_has_speed_and_arena_scores():
    cfg = make_config("flocking")
    assert applicable(cfg) == ("phi", "phi_cluster", "speed_ratio", "speed_error", "at_speed",
                               "collisions", "outside", "outside_distance", "disconnected",
                               "largest_cluster", "fitness")
    assert deciding(cfg) == ("phi", "speed_error", "collisions", "outside", "largest_cluster")


def test_no_arena_drops_outside_scores():
    cfg = make_config("flocking", arena_shape="none")
    keys = applicable(cfg)
    assert "outside" not in keys and "outside_distance" not in keys
    assert "speed_error" in keys
    assert "outside" not in deciding(cfg)


def test_obstacles_without_walls_keep_outside_scores():
    cfg = make_config("flocking", arena_shape="none", obstacle_circles=(((0.0, 0.0), 5.0),))
    assert {"outside", "outside_distance"} <= set(applicable(cfg))


def test_tracking_has_target_and_formation_but_no_speed():
    cfg = make_config("tracking")
    assert cfg.task.v_flock == 0.0
    keys = applicable(cfg)
    assert {"target_distance", "nn_error", "nn_spread"} <= set(keys)
    assert not {"speed_ratio", "speed_error", "at_speed"} & set(keys)
    assert not {"ring_error", "line_error"} & set(keys)
    assert deciding(cfg) == ("phi", "collisions", "largest_cluster", "target_distance",
                             "nn_error", "nn_spread")


def test_rotating_ring_has_ring_error_and_phi_does_not_decide():
    cfg = make_config("fig6-ring")
    assert cfg.task.v_rot > 0
    assert "ring_error" in applicable(cfg) and "line_error" not in applicable(cfg)
    assert "phi" in applicable(cfg)
    assert "phi" not in deciding(cfg) and "ring_error" in deciding(cfg)
    assert "phi" in deciding(cfg.replace(v_rot=0.0))   # a still ring is ordered


def test_line_has_line_error():
    cfg = make_config("fig6-line")
    assert "line_error" in applicable(cfg) and "ring_error" not in applicable(cfg)
    assert {"phi", "line_error", "nn_error"} <= set(deciding(cfg))


def test_drawn_speed_has_speed_scores():
    # the tracking task commands no speed (v_flock 0) unless the episode draws one
    cfg = make_config("tracking", v_flock_range=(1.0, 4.0))
    assert cfg.task.v_flock == 0.0
    assert {"speed_ratio", "speed_error", "at_speed"} <= set(applicable(cfg))
    assert "speed_error" in deciding(cfg)


# --- speed, order and collisions ------------------------------------------------


def test_speed_scores_order_and_collisions_hand_values():
    cfg = make_config("flocking", n_agents=4, max_seconds=4.0, arena_shape="none")
    flight = RecordedFlight(cfg)   # v_flock 2 m/s; 20 steps of 0.2 s, samples at 1, 2, 3, 4 s
    pos = [[0.0, 0.0], [5.0, 0.0], [10.0, 0.0], [15.0, 0.0]]
    vel = _along_x([2.0, 2.1, 1.5, 3.0])   # mean 8.6 / 4 = 2.15 m/s
    for k in range(1, 21):
        flight.step(pos, vel, phi=0.5 if k <= 10 else 1.0, collisions=1 if k in (3, 17) else 0)
    r = flight.scores.result()
    assert r["speed_ratio"] == pytest.approx([2.15 / 2.0])
    assert r["speed_error"] == pytest.approx([0.075])
    # within +-10 % of 2 m/s: 2.0 and 2.1 are, 1.5 and 3.0 are not
    assert r["at_speed"] == pytest.approx([0.5])
    assert r["phi"] == pytest.approx([0.75])   # every step: (10 * 0.5 + 10 * 1) / 20
    # 2 events over 4 copters * 20 steps * 0.2 s = 16 copter-s = 16 / 60 copter-min
    assert r["collisions"] == pytest.approx([2.0 / (16.0 / 60.0)])


def test_speed_below_command_is_an_absolute_error_averaged_over_samples():
    cfg = make_config("flocking", n_agents=3, max_seconds=4.0, arena_shape="none")
    flight = RecordedFlight(cfg)
    pos = [[0.0, 0.0], [5.0, 0.0], [10.0, 0.0]]
    # at the command for the samples at 1 and 2 s, at half of it for those at 3 and 4 s
    r = flight.fly(lambda t: (pos, _along_x([2.0] * 3 if t <= 2.0 else [1.0] * 3)))
    assert r["speed_ratio"] == pytest.approx([(1.0 + 1.0 + 0.5 + 0.5) / 4])
    assert r["speed_error"] == pytest.approx([0.25])   # |0.75 - 1|
    assert r["at_speed"] == pytest.approx([0.5])


def test_only_the_last_step_of_each_second_is_sampled():
    cfg = make_config("flocking", n_agents=3, max_seconds=4.0, arena_shape="none")
    flight = RecordedFlight(cfg)
    pos = [[0.0, 0.0], [5.0, 0.0], [10.0, 0.0]]
    for k in range(1, 21):   # 10 m/s between the samples, the command (2 m/s) at them
        flight.step(pos, _along_x([2.0 if k % 5 == 0 else 10.0] * 3))
    r = flight.scores.result()
    assert r["speed_ratio"] == pytest.approx([1.0])
    assert r["at_speed"] == pytest.approx([1.0])


def test_each_flock_has_its_own_commanded_speed():
    cfg = make_config("flocking", n_agents=2, max_seconds=2.0, arena_shape="none",
                      v_flock_range=(1.0, 4.0))
    flight = RecordedFlight(cfg, batch_size=2, v_flock=[2.0, 4.0])
    r = flight.fly(lambda t: ([[0.0, 0.0], [5.0, 0.0]], _along_x([3.8, 3.8])))
    np.testing.assert_allclose(r["speed_ratio"], [3.8 / 2.0, 3.8 / 4.0])
    np.testing.assert_allclose(r["speed_error"], [0.9, 0.05], atol=1e-12)
    # |3.8 - 2| = 1.8 > 0.2; |3.8 - 4| = 0.2 <= 0.4
    np.testing.assert_allclose(r["at_speed"], [0.0, 1.0])


# --- arena and cohesion ----------------------------------------------------------


def test_arena_scores_and_wall_fitness_hand_values():
    # a 20 m square about the origin: walls at +-10 m
    cfg = make_config("flocking", n_agents=4, max_seconds=4.0, arena_size=20.0)
    flight = RecordedFlight(cfg)
    out = [[0.0, 0.0], [15.0, 0.0], [0.0, -13.0], [5.0, 5.0]]   # 5 m and 3 m outside
    back = [[0.0, 0.0], [15.0, 0.0], [0.0, -7.0], [5.0, 5.0]]   # 5 m outside
    r = flight.fly(lambda t: (out if t <= 2.0 else back, _along_x([2.0] * 4)))
    assert r["outside"] == pytest.approx([(0.5 + 0.5 + 0.25 + 0.25) / 4])
    assert r["outside_distance"] == pytest.approx([(2.0 + 2.0 + 1.25 + 1.25) / 4])
    # the wall part reads the distance of those outside: 4 m, 4 m, 5 m, 5 m -> 4.5 m
    assert r["fitness_wall"] == pytest.approx([math.exp(-(4.5 / 2.0) ** 2)])


@pytest.mark.parametrize("comm_range, alone", [(80.0, 1), (100.0, 0)])
def test_disconnected_uses_the_radio_range(comm_range, alone):
    cfg = make_config("flocking", n_agents=4, max_seconds=2.0, arena_shape="none",
                      comm_range=comm_range)
    flight = RecordedFlight(cfg)
    pos = [[0.0, 0.0], [30.0, 0.0], [60.0, 0.0], [150.0, 0.0]]   # the last 90 m from the rest
    r = flight.fly(lambda t: (pos, _along_x([2.0] * 4)))
    assert r["disconnected"] == pytest.approx([alone / 4])
    assert r["largest_cluster"] == pytest.approx([(4 - alone) / 4])
    a = 0.2 * 4   # the disconnected part: a^2 / (n + a)^2
    assert r["fitness_disconnected"] == pytest.approx([a * a / (alone + a) ** 2])


def test_a_copter_rejoining_half_way_counts_half_the_time():
    cfg = make_config("flocking", n_agents=4, max_seconds=4.0, arena_shape="none")
    flight = RecordedFlight(cfg)
    apart = [[0.0, 0.0], [30.0, 0.0], [60.0, 0.0], [150.0, 0.0]]
    joined = [[0.0, 0.0], [30.0, 0.0], [60.0, 0.0], [130.0, 0.0]]   # 70 m < 80 m
    r = flight.fly(lambda t: (apart if t <= 2.0 else joined, _along_x([2.0] * 4)))
    assert r["disconnected"] == pytest.approx([(0.25 + 0.25 + 0 + 0) / 4])
    assert r["largest_cluster"] == pytest.approx([(0.75 + 0.75 + 1 + 1) / 4])


# --- the task's errors, after the approach -------------------------------------------


def test_target_and_formation_errors_count_after_the_approach_only():
    # 8 s: samples at 1 ... 8 s; the approach is the first quarter, so the sample at 1 s
    # is left out of the task's errors and those at 2 ... 8 s (seven) count
    cfg = make_config("tracking", n_agents=3, max_seconds=8.0, target_kind="point",
                      target_position=(10.0, 0.0))
    flight = RecordedFlight(cfg)   # r0 = 10 m
    offsets = np.array([[-9.0, 0.0], [-3.0, 0.0], [12.0, 0.0]])   # centred on 0
    settled = offsets + [13.0, 4.0]   # centre 5 m from the target
    approach = [[200.0, 0.0], [206.0, 0.0], [320.0, 0.0]]   # far, and one copter alone
    r = flight.fly(lambda t: (approach if t < 1.5 else settled, _along_x([0.0] * 3)))
    assert r["target_distance"] == pytest.approx([5.0])
    # closest neighbours 6, 6 and 15 m: mean 9 m, deviations -3, -3, 6 -> std sqrt(18)
    assert r["nn_error"] == pytest.approx([abs(9.0 - 10.0) / 10.0])
    assert r["nn_spread"] == pytest.approx([math.sqrt(18.0) / 10.0])
    # the rest is averaged over the whole flight
    assert r["largest_cluster"] == pytest.approx([(2.0 / 3.0 + 7 * 1.0) / 8])


def test_ring_error_and_a_leader_outside_the_flock():
    cfg = make_config("fig6-ring", n_agents=4, max_seconds=4.0, r0_schedule=(), r0=10.0)
    flight = RecordedFlight(cfg)
    ring = [[6.0, 0.0], [0.0, 8.0], [-6.0, 0.0], [0.0, -8.0]]   # every closest neighbour 10 m
    leader = [[30.0, 40.0]]
    r = flight.fly(lambda t: (ring + leader, np.zeros((5, 2))))
    radius = 10.0 / (2 * math.sin(math.pi / 4))   # 4 copters 10 m apart
    rms = math.sqrt(((6 - radius) ** 2 + (8 - radius) ** 2) / 2)   # radii 6, 8, 6, 8 m
    assert r["ring_error"] == pytest.approx([rms])
    assert r["nn_error"] == pytest.approx([0.0], abs=1e-12)
    assert r["nn_spread"] == pytest.approx([0.0], abs=1e-12)
    assert r["target_distance"] == pytest.approx([50.0])   # the leader from the ring's centre


def test_line_error_hand_value():
    cfg = make_config("fig6-line", n_agents=4, max_seconds=4.0)   # r0 = 7 m until 120 s
    flight = RecordedFlight(cfg)
    line = [[-15.0, 1.0], [-5.0, -1.0], [5.0, -1.0], [15.0, 1.0]]   # best fit: the x axis
    r = flight.fly(lambda t: (line + [[0.0, 0.0]], np.zeros((5, 2))))
    assert r["line_error"] == pytest.approx([1.0])
    far = math.sqrt(10.0 ** 2 + 2.0 ** 2)   # closest neighbours: far, 10, 10, far
    assert r["nn_error"] == pytest.approx([abs((far + 10.0) / 2 - 7.0) / 7.0])
    assert r["nn_spread"] == pytest.approx([(far - 10.0) / 2 / 7.0])


def test_formation_error_follows_the_r0_schedule():
    cfg = make_config("fig6-line", n_agents=4, max_seconds=8.0, r0_schedule=((4.5, 20.0),))
    flight = RecordedFlight(cfg)   # r0 7 m, then 20 m from 4.5 s
    line = [[0.0, 0.0], [10.0, 0.0], [20.0, 0.0], [30.0, 0.0], [0.0, 50.0]]
    r = flight.fly(lambda t: (line, np.zeros((5, 2))))
    # samples at 2, 3, 4 s against 7 m, at 5 ... 8 s against 20 m
    assert r["nn_error"] == pytest.approx([(3 * (3.0 / 7.0) + 4 * 0.5) / 7])


# --- the 2018 fitness -----------------------------------------------------------


def test_speed_part_against_a_moving_target():
    # no speed of its own, so the fitness's speed part reads the target's 2 m/s:
    # a half step at 2 - 0.375 * 2 / 2 = 1.625 m/s
    cfg = make_config("tracking", n_agents=3, max_seconds=2.0)
    flight = RecordedFlight(cfg)
    r = flight.fly(lambda t: ([[0.0, 0.0], [5.0, 0.0], [10.0, 0.0]], _along_x([1.625] * 3)))
    assert r["fitness_speed"] == pytest.approx([0.5])


def test_fitness_is_the_product_of_its_parts():
    cfg = make_config("flocking", n_agents=4, max_seconds=4.0, arena_size=20.0)
    flight = RecordedFlight(cfg, batch_size=2, v_flock=[2.0, 3.0])
    pos = [[0.0, 0.0], [15.0, 0.0], [0.0, -13.0], [5.0, 5.0]]
    vel = [[1.0, 1.0], [2.0, 0.0], [1.5, 0.5], [2.0, -0.3]]
    r = flight.fly(lambda t: (pos, vel))
    product = np.prod([r[f"fitness_{p}"] for p in FITNESS_PARTS], axis=0)
    np.testing.assert_allclose(r["fitness"], product, rtol=1e-12)
    assert 0.0 < r["fitness"][0] < 1.0 and r["fitness"][0] != r["fitness"][1]


# --- bad input ------------------------------------------------------------------


def test_result_before_any_step_raises():
    flight = RecordedFlight(make_config("flocking", n_agents=2, max_seconds=2.0))
    with pytest.raises(ValueError, match="no step"):
        flight.scores.result()


class ConstantVelocity:
    """Every copter is commanded the same velocity."""

    def __init__(self, velocity):
        self.velocity = np.asarray(velocity, dtype=np.float32)

    def act_batch(self, obs):
        return np.tile(self.velocity, (len(obs), 1))


def test_fly_rejects_an_unknown_score_set():
    cfg = make_config("flocking", n_agents=2, max_seconds=1.0)
    with pytest.raises(ValueError, match="scores"):
        fly(cfg, ConstantVelocity([1.0, 0.0]), [0], scores="v3")


# --- a real flight ----------------------------------------------------------------


def test_real_flight_has_every_applicable_score_per_seed_and_repeats():
    cfg = make_config("flocking", n_agents=4, max_seconds=3.0)
    seeds = [3, 4]
    first = fly(cfg, ConstantVelocity([1.0, 0.5]), seeds, scores="task")
    commands = {"r0", "v_flock", "heading", "summary"}
    expected = set(applicable(cfg)) | {f"fitness_{p}" for p in FITNESS_PARTS}
    assert set(first) - commands == expected
    for key in expected:
        assert len(first[key]) == len(seeds) and all(math.isfinite(x) for x in first[key]), key
    again = fly(cfg, ConstantVelocity([1.0, 0.5]), seeds, scores="task")
    for key in expected:
        assert again[key] == first[key], key
