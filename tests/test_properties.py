"""Property-based checks: any valid configuration and any actions keep every number finite."""

import tracemalloc

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

import flockenv
from flockenv.engine import BatchedFlock

ARENAS = st.sampled_from([
    dict(arena_shape="none"),
    dict(arena_shape="square", arena_size=60.0),
    dict(arena_shape="circle", arena_size=30.0),
    dict(arena_shape="ring", arena_size=40.0, arena_inner_radius=10.0),
    dict(arena_shape="square", arena_size=80.0, obstacle_circles=(((0.0, 0.0), 5.0),),
         obstacle_polygons=(((10.0, 10.0), (20.0, 10.0), (15.0, 20.0)),)),
])
TARGETS = st.sampled_from([
    dict(target_kind="none"),
    dict(target_kind="point", target_position=(5.0, -5.0), w_target=1.0),
    dict(target_kind="path", target_waypoints=((0.0, 0.0), (30.0, 0.0), (30.0, 30.0)), w_target=1.0),
    dict(target_kind="leader", target_waypoints=((0.0, 0.0), (30.0, 0.0)), w_target=1.0),
])


@st.composite
def configs(draw):
    n = draw(st.integers(1, 8))
    over = dict(
        n_agents=n, max_seconds=4.0,
        noise_sigma=draw(st.sampled_from([0.0, 0.2, 5.0])),
        gps_sigma=draw(st.sampled_from([0.0, 1.0, 20.0])),
        comm_delay=draw(st.sampled_from([0.0, 0.4, 1.5])),
        comm_jitter=draw(st.sampled_from([0.0, 0.3])),
        comm_range=draw(st.sampled_from([0.0, 15.0, 80.0, float("inf")])),
        packet_loss=draw(st.sampled_from([0.0, 0.5, 1.0])),
        comm_capacity=draw(st.sampled_from([1, 3, 128])),
        outage_rate=draw(st.sampled_from([0.0, 0.5])),
        init_speed=draw(st.sampled_from([0.0, 3.0])),
        init_spacing=draw(st.sampled_from([0.5, 10.0])),
        n_neighbors=draw(st.integers(0, n - 1)),
        fault_rate_gps=draw(st.sampled_from([0.0, 0.2])),
        fault_rate_radio=draw(st.sampled_from([0.0, 0.2])),
        fault_rate_lost=draw(st.sampled_from([0.0, 0.2])),
    )
    over.update(draw(ARENAS))
    over.update(draw(TARGETS))
    return flockenv.make_config("flocking", **over)


EXTREME = st.sampled_from([0.0, 1.0, -1.0, 1e-300, 1e6, -1e6, 3.0])


@settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(cfg=configs(), seed=st.integers(0, 2**31), extreme=EXTREME)
def test_any_config_and_any_actions_stay_finite(cfg, seed, extreme):
    core = BatchedFlock(cfg, batch_size=2)
    obs = core.reset([seed, seed + 1])
    rng = np.random.default_rng(seed)
    for k in range(cfg.n_steps):
        a = rng.uniform(-1, 1, (2, cfg.n_agents, cfg.physics.dim))
        if k % 3 == 0:
            a[:] = extreme
        tr = core.step(a)
        assert np.isfinite(tr.obs).all() and np.isfinite(tr.reward).all()
        for name, value in tr.metrics.items():
            assert np.isfinite(value).all(), name
        assert (np.abs(tr.metrics["phi"]) <= 1 + 1e-9).all()
        assert (np.abs(tr.metrics["phi_local"]) <= 1 + 1e-9).all()
    for b in range(2):
        assert all(np.isfinite(v) for v in core.stats.summary(b).values())
    assert obs.dtype == np.float32


@pytest.mark.parametrize("where", ["coincident", "far outside", "at rest"])
def test_degenerate_starts_stay_finite(where):
    cfg = flockenv.make_config("ring-arena", max_seconds=4.0)
    n = cfg.n_agents
    pos = {"coincident": np.zeros((n, 2)), "far outside": np.full((n, 2), 1e5),
           "at rest": np.column_stack([np.arange(n) * 5.0 + 20.0, np.zeros(n)])}[where]
    env = flockenv.parallel_env(config=cfg)
    obs, _ = env.reset(seed=0, options={"positions": pos, "velocities": np.zeros((n, 2))})
    first = None
    while env.agents:
        obs, rew, _, _, infos = env.step({a: np.zeros(2) for a in env.agents})
        first = first or infos["drone_0"]
        assert all(np.isfinite(o).all() for o in obs.values())
        assert all(np.isfinite(r) for r in rew.values())
        assert all(np.isfinite(v) for v in infos["drone_0"].values() if isinstance(v, float))
    if where == "coincident":  # every pair starts in collision: no event, all in collision
        assert first["collisions"] == 0 and first["in_collision"] == n * (n - 1) // 2


def test_an_hour_of_flight_neither_drifts_nor_grows_memory():
    # coarse steps (1 s decisions of 0.05 s physics) keep an hour of flight quick to run
    cfg = flockenv.make_config("flocking", n_agents=4, max_seconds=3600.0, arena_size=100.0,
                               dt_physics=0.05, dt_decision=1.0)
    core = BatchedFlock(cfg)
    core.reset([0])
    zero = np.zeros((1, 4, 2))
    nbytes = lambda: sum(a.nbytes for a in vars(core.state).values() if isinstance(a, np.ndarray))  # noqa
    for _ in range(1000):
        core.step(zero)
    size = nbytes()
    tracemalloc.start()
    for _ in range(200):
        core.step(zero)
    first, _ = tracemalloc.get_traced_memory()
    for _ in range(400):
        core.step(zero)
    second, _ = tracemalloc.get_traced_memory()
    tracemalloc.stop()
    for _ in range(cfg.n_steps - 1601):
        tr = core.step(zero)
    tr = core.step(zero)
    assert tr.truncated[0] and tr.metrics["time"][0] == pytest.approx(3600.0, abs=1e-9)
    assert core.state.tick[0] == 72_000                      # an exact integer clock
    assert nbytes() == size and second - first < 50_000      # nothing accumulates
    assert np.isfinite(core.state.pos).all() and np.abs(core.state.pos).max() < 1e4
