"""The engine's step table: every metric equals its definition, and each is written to
the column of its name (so the order of :data:`flockenv.engine.STEP_METRICS` is free)."""

import numpy as np

from flockenv import engine, metrics
from flockenv.sim.core import PAIR_METRICS


def _inputs(seed, B=3, N=4, M=5):
    """What :func:`engine._step_table` takes, drawn at random (B flocks, N agents, M copters)."""
    g = np.random.default_rng(seed)
    pair = dict(events=g.integers(0, 5, B), pair_time=g.uniform(0, 3, B),
                touched=g.integers(0, 3, (B, M)), flock=g.normal(size=(B, len(PAIR_METRICS))))
    outside = np.where(g.random((B, N)) < 0.5, g.uniform(0, 4, (B, N)), 0.0)
    return engine.StepInputs(time=g.uniform(0, 9, B), alive=g.random((B, M)) < 0.8,
                             colliding=g.integers(0, 3, (B, M)), outside=outside, **pair), 0.2


def test_step_table_writes_each_metric_to_the_column_of_its_name():
    """The same inputs under any order of the metric names: every column written, each
    metric the same wherever its column is, and the counts as defined."""
    g = np.random.default_rng(0)
    for seed in range(5):
        inputs, dt = _inputs(seed)
        time, alive, colliding, outside = (inputs.time, inputs.alive, inputs.colliding,
                                           inputs.outside)
        names = tuple(g.permutation(engine.STEP_METRICS))
        tables = {}
        for order in (engine.STEP_METRICS, names):
            table = np.full((len(time), len(order)), np.nan)
            engine._step_table(engine.columns(order), tuple(inputs), dt, table)
            assert not np.isnan(table).any()  # every column written
            tables[order] = engine.metrics_dict(table, order)
        for k in engine.STEP_METRICS:
            np.testing.assert_array_equal(tables[names][k], tables[engine.STEP_METRICS][k])
        got = tables[names]
        events, pair_time, touched, flock = (inputs.events, inputs.pair_time, inputs.touched,
                                             inputs.flock)
        np.testing.assert_array_equal(got["time"], time)
        np.testing.assert_array_equal(got["n_alive"], alive[:, :4].sum(1))
        np.testing.assert_array_equal(got["collisions"], events)
        np.testing.assert_array_equal(got["in_collision"], colliding.sum(1) // 2)
        np.testing.assert_array_equal(got["collision_time"], pair_time * dt)
        np.testing.assert_array_equal(got["agents_in_collision"], (touched[:, :4] > 0).sum(1))
        np.testing.assert_array_equal(got["n_outside"], (outside > 0).sum(1))
        np.testing.assert_array_equal(got["max_outside"], outside.max(1))
        for j, k in enumerate(PAIR_METRICS):
            np.testing.assert_array_equal(got[k], flock[:, j].astype(got[k].dtype))  # (counts: int)


def test_engine_step_metrics_match_the_definitions_on_a_flight():
    """A whole env step: every reported metric equals its numpy definition on the true state."""
    from flockenv.engine import BatchedFlock
    from flockenv.config import make_config

    cfg = make_config("flocking", n_agents=12, init_spacing=1.2)  # dense start: collisions
    core = BatchedFlock(cfg, 3)
    core.reset([0, 1, 2])
    g = np.random.default_rng(0)
    seen = 0
    for _ in range(15):
        x0 = core.state.pos[:, :12].copy()
        tr = core.step(g.uniform(-1, 1, (3, 12, 2)))
        x, v = core.state.pos[:, :12], core.state.vel[:, :12]
        t_ref, f_ref, e_ref = metrics.segment_collisions(x0, x, cfg.r_collision)
        iu = np.triu_indices(12, 1)
        np.testing.assert_array_equal(tr.metrics["collisions"], e_ref[:, iu[0], iu[1]].sum(-1))
        np.testing.assert_array_equal(tr.agent_collisions, t_ref.sum(-1))
        np.testing.assert_allclose(tr.metrics["collision_time"],
                                   f_ref[:, iu[0], iu[1]].sum(-1) * cfg.physics.dt_decision)
        np.testing.assert_allclose(tr.metrics["phi"], metrics.velocity_correlation(v))
        np.testing.assert_allclose(tr.metrics["phi_local"],
                                   metrics.local_velocity_correlation(x, v, cfg.phi_radius))
        np.testing.assert_allclose(tr.terms["phi"], cfg.reward.w_phi *
                                   metrics.agent_velocity_correlation(x, v, cfg.phi_radius))
        np.testing.assert_array_equal(tr.metrics["in_collision"],
                                      metrics.count_collisions(x, cfg.r_collision))
        np.testing.assert_array_equal(tr.metrics["n_clusters"],
                                      metrics.clusters(x, cfg.radio.comm_range)[1])
        seen += int(tr.metrics["collisions"].sum())
    assert seen > 0  # the check covered collision events


def test_engine_exits_and_wall_penalty_match_the_definition_with_lost_copters():
    """Copters outside a small arena, some lost: n_outside, max_outside and the wall term
    are :func:`metrics.arena_exits` of the agents still flying."""
    from flockenv.engine import BatchedFlock
    from flockenv.config import make_config

    cfg = make_config("flocking", n_agents=12, arena_size=12.0, init_spacing=6.0,
                      fault_lost_fraction=0.25, fault_lost_at=1.0)
    core = BatchedFlock(cfg, 2)
    core.reset([3, 4])
    g = np.random.default_rng(1)
    outside_seen = lost_outside = 0
    for _ in range(20):
        tr = core.step(g.uniform(-1, 1, (2, 12, 2)))
        alive = core.state.alive[:, :12]
        n, far, dist = metrics.arena_exits(core.state.pos[:, :12], core.sim.arena, alive)
        np.testing.assert_array_equal(tr.metrics["n_outside"], n)
        np.testing.assert_array_equal(tr.metrics["max_outside"], far)
        flying = tr.alive | tr.terminated  # earned this step's reward
        np.testing.assert_array_equal(tr.terms["wall"], np.where(
            flying, -cfg.reward.w_wall * dist / cfg.obs.obs_pos_scale, 0.0))
        outside_seen += int(n.sum())
        lost_outside += int((~alive & ~core.sim.arena.contains(core.state.pos[:, :12])).sum())
    assert outside_seen > 0 and lost_outside > 0  # both cases were in play
