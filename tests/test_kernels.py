"""The compiled pair pass gives exactly the flock metrics of :mod:`flockenv.metrics`.

The simulator computes collisions, alignment, nearest neighbours and clusters in one
compiled pass over the pairs; :mod:`flockenv.metrics` is the numpy definition of
each.  These tests hold the two to the same numbers on random states, with lost
copters, a hidden leader, zero velocities and infinite radii.
"""

import numba
import numpy as np
import pytest

from flockenv import metrics
from flockenv.sim import kernels
from flockenv.sim.core import PAIR_METRICS


def _pass(x0, x, v, n_agents, r, fly, alive, agents, phi_radius, link_radius, grid_from=10**9,
          split=1):
    B, M, _ = x.shape
    res = kernels.PairResults(touched=np.empty((B, M), np.int64), events=np.empty(B, np.int64),
                              fraction=np.empty(B), colliding=np.empty((B, M), np.int64),
                              phi_agent=np.empty((B, n_agents)),
                              flock=np.empty((B, len(PAIR_METRICS))))
    pairs = kernels.Pairs(n_agents=n_agents, r_collision=r, phi_radius=phi_radius,
                          link_radius=link_radius, grid_from=grid_from)
    args = (x0, x, v, fly, alive, agents, kernels.packed(pairs), kernels.packed(res))
    if split > 1:
        kernels.pair_pass_parts(*args, split)
    else:
        kernels.pair_pass(*args)
    return (res.touched, res.events, res.fraction, res.colliding, res.phi_agent,
            dict(zip(PAIR_METRICS, res.flock.T)))


def _case(seed):
    g = np.random.default_rng(seed)
    B, D = int(g.integers(1, 4)), int(g.integers(2, 4))
    N = int(g.integers(1, 12))
    M = N + int(g.integers(0, 2))
    x0 = g.uniform(0, 60 if seed % 4 == 1 else 6, (B, M, D))  # sparse: neighbours beyond reach
    x = x0 + g.normal(0, 1.5, (B, M, D))
    v = g.normal(0, 1, (B, M, D))
    v[g.random((B, M)) < 0.15] = 0.0
    fly = g.random((B, M)) < 0.85
    alive = fly & (g.random((B, M)) < 0.9)
    if seed % 3 == 0:
        fly[:] = alive[:] = True
    phi_radius = [np.inf, 2.5, 4.0][seed % 3]
    link_radius = [3.0, np.inf, 1.5][seed % 3]
    return x0, x, v, N, 1.0, fly, alive, phi_radius, link_radius


@pytest.mark.parametrize("grid_from, split", [(10**9, 1), (1, 1), (1, 3), (10**9, 4)],
                         ids=["all-pairs", "grid", "grid-in-parts", "all-pairs-in-parts"])
@pytest.mark.parametrize("seed", range(40))
def test_pair_pass_matches_the_numpy_metrics(seed, grid_from, split):
    """Both neighbour searches (all pairs, and the cell list large flocks use), with
    each flock's pairs in one part or shared out in several (as for large flocks)."""
    x0, x, v, N, r, fly, alive, phi_radius, link_radius = _case(seed)
    agents = alive[:, :N]
    touched, events, frac, colliding, phi_agent, flock = _pass(
        x0, x, v, N, r, fly, alive, agents, phi_radius, link_radius, grid_from, split)

    pair_fly = fly[:, :, None] & fly[:, None, :]
    t_ref, f_ref, e_ref = metrics.segment_collisions(x0, x, r)
    iu = np.triu_indices(x.shape[1], 1)
    np.testing.assert_array_equal(touched, (t_ref & pair_fly).sum(-1))
    np.testing.assert_array_equal(events, (e_ref & pair_fly)[:, iu[0], iu[1]].sum(-1))
    np.testing.assert_allclose(frac, (f_ref * pair_fly)[:, iu[0], iu[1]].sum(-1), atol=1e-12)
    pair_alive = alive[:, :, None] & alive[:, None, :]
    np.testing.assert_array_equal(colliding, (metrics.collision_matrix(x, r) & pair_alive).sum(-1))

    xa, va = x[:, :N], v[:, :N]
    np.testing.assert_allclose(
        phi_agent, metrics.agent_velocity_correlation(xa, va, phi_radius, mask=agents), atol=1e-12)
    ref = {
        "phi": metrics.velocity_correlation(va, agents),
        "phi_local": metrics.local_velocity_correlation(xa, va, phi_radius, mask=agents),
        "mean_speed": metrics.mean_speed(va, agents),
    }
    ref["nn_mean"], ref["nn_std"] = metrics.nearest_neighbor_stats(xa, agents)
    _, ref["n_clusters"], ref["largest_cluster"] = metrics.clusters(xa, link_radius, agents)
    for k in PAIR_METRICS:
        np.testing.assert_allclose(flock[k], ref[k], atol=1e-12, err_msg=k)


def test_pair_pass_unmasked_equals_the_unmasked_definitions():
    """With every copter flying, the masked and the unmasked numpy forms agree with it."""
    x0, x, v, N, r, fly, alive, phi_radius, link_radius = _case(3)
    _, _, _, _, phi_agent, flock = _pass(x0, x, v, N, r, fly, alive, alive[:, :N],
                                         phi_radius, link_radius)
    xa, va = x[:, :N], v[:, :N]
    mean, std = metrics.nearest_neighbor_stats(xa)
    np.testing.assert_allclose(flock["nn_mean"], mean, atol=1e-12)
    np.testing.assert_allclose(flock["nn_std"], std, atol=1e-12)
    np.testing.assert_allclose(flock["phi"], metrics.velocity_correlation(va), atol=1e-12)
    np.testing.assert_allclose(phi_agent, metrics.agent_velocity_correlation(xa, va, phi_radius),
                               atol=1e-12)


def test_stream_normals_and_uniforms_have_their_laws():
    """The counter-based stream: normals match N(0, 1) to the tails, uniforms U(0, 1),
    and consecutive numbers are uncorrelated."""
    from scipy import stats

    key = np.array([12345], np.uint64)
    normal, uniform = np.empty((1, 1_000_000)), np.empty((1, 200_000))
    kernels.draw(key, np.zeros(1, np.uint64), normal, uniform)
    x, u = normal[0], uniform[0]
    assert abs(x.mean()) < 0.005 and abs(x.std() - 1) < 0.005
    assert stats.kstest(x, "norm").pvalue > 1e-3
    for t in (1.0, 2.0, 3.0, 3.8):  # 3.8 is beyond the ziggurat's base strip (R = 3.654)
        expected = 2 * stats.norm.sf(t)
        assert abs((np.abs(x) > t).mean() - expected) < 5 * np.sqrt(expected / x.size) + 1e-6
    assert stats.kstest(u, "uniform").pvalue > 1e-3 and u.min() >= 0 and u.max() < 1
    assert abs(np.corrcoef(x[:-1], x[1:])[0, 1]) < 0.005


def test_stream_numbers_are_pinned():
    """Every recorded result rests on the stream's exact numbers: 100,000 normals and 1,000
    uniforms of two keys, hashed bit for bit, and the words they took (the ziggurat's
    wedges and tail take more than one), as the stream has drawn them since it was made."""
    import hashlib

    key = np.array([12345, 2**63 + 5], np.uint64)
    normal, uniform = np.empty((2, 100_000)), np.empty((2, 1000))
    counter = np.array([0, 77], np.uint64)
    kernels.draw(key, counter, normal, uniform)
    digest = hashlib.sha256(normal.tobytes() + uniform.tobytes()).hexdigest()
    assert digest == "4fe0571cc36ca536e86338fbf1df16eced98041f546a43960e1b97dcdde31d7f"
    assert counter.tolist() == [103166, 103352]


def test_stream_depends_on_key_and_counter_only():
    keys = np.array([7, 8, 9], np.uint64)
    a_n, a_u = np.empty((3, 50)), np.empty((3, 30))
    counter = np.zeros(3, np.uint64)
    kernels.draw(keys, counter, a_n, a_u)
    kernels.draw(keys, counter, a_n, a_u)  # the second block
    b_n, b_u = np.empty((1, 50)), np.empty((1, 30))
    one = np.zeros(1, np.uint64)
    kernels.draw(keys[1:2], one, b_n, b_u)
    kernels.draw(keys[1:2], one, b_n, b_u)
    np.testing.assert_array_equal(a_n[1], b_n[0])  # same numbers alone or in a batch
    np.testing.assert_array_equal(a_u[1], b_u[0])
    assert counter[1] == one[0] and not np.array_equal(a_n[0], a_n[1])
    par = kernels.BUILDS[1].draw  # the multi-core build draws the same numbers
    c_n, c_u, c = np.empty((3, 50)), np.empty((3, 30)), np.zeros(3, np.uint64)
    par(keys, c, c_n, c_u)
    par(keys, c, c_n, c_u)
    np.testing.assert_array_equal(c_n, a_n)
    np.testing.assert_array_equal(c_u, a_u)


@pytest.mark.parametrize("scenario", ["flocking", "ring-arena"])
def test_multi_core_build_flies_flocks_exactly_as_the_serial_one(scenario):
    """Large batches run the loops across cores (and the observation, reward and arena
    loops); each flock still flies bit for bit as alone in a batch of one (serially)."""
    from flockenv.engine import BatchedFlock
    from flockenv.config import make_config

    B = kernels.PARALLEL_BATCH
    cfg = make_config(scenario, packet_loss=0.2, comm_jitter=0.05)
    big, small = BatchedFlock(cfg, B), BatchedFlock(cfg, 1)
    assert (big.sim.par, small.sim.par) == (int(numba.config.NUMBA_NUM_THREADS > 1), 0)
    big.reset(range(100, 100 + B))
    small.reset([100 + B - 3])
    g = np.random.default_rng(1)
    for _ in range(30):
        a = g.uniform(-1, 1, (B, cfg.n_agents, 2))
        tb, ts = big.step(a), small.step(a[B - 3:B - 2])
        np.testing.assert_array_equal(tb.obs[B - 3], ts.obs[0])
        np.testing.assert_array_equal(tb.reward[B - 3], ts.reward[0])
    np.testing.assert_array_equal(big.state.msg_pos[B - 3], small.state.msg_pos[0])


def test_large_flocks_shared_out_among_cores_fly_as_in_one_part():
    """A flock of SPLIT_MIN copters or more has its copters shared out in parts (across
    cores): the same flight, messages and observations as in one part on one core; only
    the pair sums (rewards, metrics) add up in another order."""
    from flockenv.engine import BatchedFlock
    from flockenv.config import make_config

    n = kernels.SPLIT_MIN
    cfg = make_config("flocking", n_agents=n, comm_range=30.0, packet_loss=0.2, comm_capacity=24,
                      n_neighbors=6, arena_size=1000.0, init_spacing=8.0)
    parts, whole = BatchedFlock(cfg, 1), BatchedFlock(cfg, 1)
    assert parts.sim.split == kernels.SPLIT_PARTS > 1
    whole.sim.dispatch = kernels.Dispatch(loops=kernels.BUILDS[0], split=1, par=0)
    parts.reset([5])
    whole.reset([5])
    g = np.random.default_rng(2)
    for _ in range(12):
        a = g.uniform(-1, 1, (1, n, 2))
        tp, tw = parts.step(a), whole.step(a)
        np.testing.assert_array_equal(tp.obs, tw.obs)
        np.testing.assert_allclose(tp.reward, tw.reward, rtol=0, atol=1e-12)
        np.testing.assert_allclose(tp.table, tw.table, rtol=1e-12, atol=1e-12)
    for name in ("pos", "vel", "msg_count", "msg_from", "msg_pos", "msg_time", "ring_count"):
        np.testing.assert_array_equal(getattr(parts.state, name), getattr(whole.state, name))
    assert 0 < parts.state.msg_count.mean() < 24  # the range limit and capacity in play


def test_grid_radio_hears_exactly_what_all_pairs_hear(monkeypatch):
    """Large flocks find who hears whom with a cell list; the messages, observations and
    rewards are those of the all-pairs search."""
    from flockenv.engine import BatchedFlock
    from flockenv.config import make_config

    monkeypatch.setattr(kernels, "PAIRS_MAX", 0)  # the radio kept in lists, as large flocks keep it
    cfg = make_config("flocking", n_agents=60, comm_range=25.0, packet_loss=0.3,
                      packet_loss_exponent=2.0, comm_jitter=0.1, n_neighbors=8)
    monkeypatch.setattr(kernels, "GRID_MIN", 1)  # this flock both ways
    grid = BatchedFlock(cfg, 2)
    monkeypatch.setattr(kernels, "GRID_MIN", 10**9)
    pairs = BatchedFlock(cfg, 2)
    assert (grid.sim.grid_from, pairs.sim.grid_from) == (1, 10**9)
    grid.reset([3, 4])
    pairs.reset([3, 4])
    g = np.random.default_rng(0)
    for _ in range(25):
        a = g.uniform(-1, 1, (2, 60, 2))
        tg, tp = grid.step(a), pairs.step(a)
        np.testing.assert_array_equal(tg.obs, tp.obs)
        np.testing.assert_allclose(tg.reward, tp.reward, atol=1e-12)
        np.testing.assert_array_equal(tg.agent_collisions, tp.agent_collisions)
    # the same messages and broadcasts (each table and list in its own order)
    for (table, count, fields) in (("msg_from", "msg_count", ("msg_pos", "msg_vel", "msg_time")),
                                   ("ring_from", "ring_count", ())):
        sg, sp = grid.state, pairs.state
        np.testing.assert_array_equal(getattr(sg, count), getattr(sp, count))
        for idx in np.ndindex(getattr(sg, count).shape):
            n = getattr(sg, count)[idx]
            og, op = (np.argsort(getattr(x, table)[idx][:n]) for x in (sg, sp))
            np.testing.assert_array_equal(getattr(sg, table)[idx][og], getattr(sp, table)[idx][op])
            for f in fields:
                np.testing.assert_array_equal(getattr(sg, f)[idx][og], getattr(sp, f)[idx][op])
    np.testing.assert_array_equal(grid.state.ring_upto, pairs.state.ring_upto)  # by merge
    heard = grid.state.msg_count[:, :60]
    assert 0 < heard.mean() < 59  # the range limit was in play


def test_radio_capacity_keeps_the_nearest_senders():
    """With comm_capacity C below the flock size, each copter hears the C nearest senders
    in range and its table holds at most C."""
    from flockenv.engine import BatchedFlock
    from flockenv.config import make_config

    cfg = make_config("flocking", n_agents=30, comm_capacity=5, noise_sigma=0.0, init_speed=0.0,
                      gps_sigma=0.0, gps_vel_sigma=0.0, comm_jitter=0.0, comm_range=35.0)
    core = BatchedFlock(cfg, 1)
    core.reset([0])
    for _ in range(5):
        tr = core.step(np.zeros((1, 30, 2)))  # hover: nobody moves
    st, sim = core.state, core.sim
    assert sim.capacity == 5 and st.msg_count.max() == 5
    x = st.pos[0]
    for i in range(30):
        d = np.linalg.norm(x - x[i], axis=-1)
        d[i] = np.inf
        in_range = np.flatnonzero(d <= 35.0)
        expected = in_range[np.argsort(d[in_range], kind="stable")[:5]]
        held = st.msg_from[0, i, :st.msg_count[0, i]]
        assert sorted(held) == sorted(expected)
    assert tr.obs[0][:, core.layout["neighbor_mask"]].sum(-1).max() <= 5


@pytest.mark.parametrize("comm_range", [0.0, 1e-9, 25.0])
def test_grid_search_copes_with_any_radius(comm_range, monkeypatch):
    """A radio range of zero or next to nothing, far from the origin, with the cell list:
    the same messages as all pairs (none, for a zero range)."""
    from flockenv.engine import BatchedFlock
    from flockenv.config import make_config

    monkeypatch.setattr(kernels, "PAIRS_MAX", 0)
    cfg = make_config("flocking", n_agents=20, comm_range=comm_range, arena_shape="none",
                      init_center=(1e6, -1e6), init_spacing=1e-3 if comm_range < 1 else 10.0)
    monkeypatch.setattr(kernels, "GRID_MIN", 1)
    grid = BatchedFlock(cfg, 1)
    monkeypatch.setattr(kernels, "GRID_MIN", 10**9)
    pairs = BatchedFlock(cfg, 1)
    grid.reset([0])
    pairs.reset([0])
    for _ in range(5):
        tg, tp = grid.step(np.zeros((1, 20, 2))), pairs.step(np.zeros((1, 20, 2)))
        np.testing.assert_array_equal(tg.obs, tp.obs)
    np.testing.assert_array_equal(grid.state.msg_count, pairs.state.msg_count)
    if comm_range == 0.0:
        assert grid.state.msg_count.max() == 0


def test_merge_takes_each_arrival_once_and_a_full_table_forgets_the_oldest():
    """Receiver 0 of 4, room for C = 2 messages, holds sender 1 (fix of t = 1.0) and sender 2
    (t = 0.5).  Broadcast 0 (fixes of t = 0.8) brings sender 3 by decision 10 and sender 1
    by decision 15; broadcast 1 (fixes of t = 0.2) brings sender 2 again by decision 10.
    Both were sent after decision 8 (their lists count from the merge of decision 9)."""
    L, B, M, C, D, G = 2, 1, 4, 2, 2, 8  # ring slots, flocks, copters, capacity, dim, merge spread
    ring_from, ring_count = np.zeros((L, B, M, C), np.int32), np.zeros((L, B, M), np.int32)
    ring_done, ring_upto = np.zeros((L, B, M), np.int32), np.zeros((L, B, M, G), np.int32)
    ring_pos = np.arange(L * B * M * D, dtype=float).reshape(L, B, M, D)
    ring_vel = -ring_pos
    ring_time = np.array([[0.8], [0.2]])
    ring_from[0, 0, 0, :2], ring_count[0, 0, 0] = (3, 1), 2
    ring_upto[0, 0, 0] = (0, 1, 1, 1, 1, 1, 2, 2)  # by the merges of decisions 9, 10, ...
    ring_from[1, 0, 0, 0], ring_count[1, 0, 0] = 2, 1
    ring_upto[1, 0, 0] = (0, 1, 1, 1, 1, 1, 1, 1)
    ring_k0 = np.array([[9], [9]])
    ring_first, ring_last = np.array([[10], [10]]), np.array([[15], [10]])
    msg_from, msg_count = np.zeros((B, M, C), np.int32), np.zeros((B, M), np.int32)
    msg_pos, msg_vel, msg_time = np.zeros((B, M, C, D)), np.zeros((B, M, C, D)), np.full((B, M, C), -np.inf)
    msg_from[0, 0], msg_time[0, 0], msg_count[0, 0] = (1, 2), (1.0, 0.5), 2

    lists = kernels.RingLists(senders=ring_from, count=ring_count, done=ring_done, upto=ring_upto,
                              k0=ring_k0, first=ring_first, last=ring_last)
    ring = kernels.Ring(pos=ring_pos, vel=ring_vel, time=ring_time, src=np.array([[0], [1]]),
                        head=np.zeros(B, np.int64))
    messages = kernels.Messages(senders=msg_from, count=msg_count, pos=msg_pos, vel=msg_vel,
                                time=msg_time)
    # one physics step a decision
    clock = kernels.Clock(dt=1.0, ticks=1, gps_ticks=1, comm_ticks=1, tolerance=0.0)

    def merge(k):  # the merge of decision k
        kernels.merge(np.array([0]), np.array([k]), kernels.packed(lists), kernels.packed(ring),
                      kernels.packed(messages), kernels.packed(clock))
        return {int(j): float(tm) for j, tm in zip(msg_from[0, 0], msg_time[0, 0])}

    assert merge(9) == {1: 1.0, 2: 0.5}  # nothing has arrived yet
    # sender 3 (0.8) replaces the oldest, sender 2 (0.5); sender 2's older fix (0.2) is dropped
    assert merge(10) == {1: 1.0, 3: 0.8}
    np.testing.assert_array_equal(msg_pos[0, 0, list(msg_from[0, 0]).index(3)], ring_pos[0, 0, 3])
    np.testing.assert_array_equal(ring_done[:, 0, 0], (1, 1))  # sender 1's arrival is not due
    assert ring_last[1, 0] == -1 and ring_last[0, 0] == 15  # broadcast 1 is done
    assert merge(10) == {1: 1.0, 3: 0.8}  # nothing is taken twice
    # by decision 15, sender 1's fix of 0.8 is older than the one held (1.0): kept as it was
    assert merge(15) == {1: 1.0, 3: 0.8}
    assert ring_done[0, 0, 0] == 2 and ring_last[0, 0] == -1
    assert msg_count[0, 0] == 2


RADIO_CASES = {  # a lossless radio whose arrivals go to at most four merges takes every pair
    # at once (the first four cases), the others pair by pair
    "default": ("flocking", {}),
    "range-limited, silent copters and outages": ("flocking", dict(
        comm_range=30.0, arena_size=120.0, fault_rate_radio=0.05, fault_rate_lost=0.005,
        outage_rate=0.2, max_seconds=30.0)),
    "no jitter (fig8's radio)": ("flocking", dict(comm_delay=1.0, comm_jitter=0.0)),
    "long delay, short jitter": ("flocking", dict(comm_delay=2.3, comm_jitter=0.25)),
    "lossy, range-limited, long jitter": ("flocking", dict(
        packet_loss=0.3, packet_loss_exponent=2.0, comm_jitter=0.3, comm_range=30.0,
        arena_size=120.0)),
    "no delay, arrivals at sending": ("flocking", dict(comm_delay=0.0, comm_jitter=0.3,
                                                       comm_rate=5.0, packet_loss=0.3)),
    "long delay, fast radio": ("flocking", dict(comm_delay=1.3, comm_jitter=0.7, comm_rate=20.0,
                                                gps_rate=10.0, dt_decision=0.1)),
    "faults and outages": ("flocking", dict(
        fault_rate_radio=0.05, fault_rate_gps=0.05, fault_rate_lost=0.005, outage_rate=0.2,
        packet_loss=0.1, max_seconds=30.0)),
    "leader": ("fig5", dict(packet_loss=0.2)),
    # 136 ring slots: the per-pair table's entries are int16, not int8
    "a ring of more than 127 slots": ("flocking", dict(comm_delay=6.0, comm_jitter=0.5,
                                                       comm_rate=20.0, gps_rate=10.0)),
}


@pytest.mark.parametrize("case", list(RADIO_CASES))
def test_radio_kept_per_pair_equals_the_lists(case, monkeypatch):
    """Small flocks keep their radio per receiver-sender pair (:func:`kernels.listen_pairs`),
    large ones in lists per broadcast (:func:`kernels.hear`): the same flock flies, hears
    and observes exactly the same either way, message for message."""
    from flockenv.engine import BatchedFlock
    from flockenv.config import make_config

    name, kw = RADIO_CASES[case]
    cfg = make_config(name, **kw)
    pairs = BatchedFlock(cfg, 3)
    monkeypatch.setattr(kernels, "PAIRS_MAX", 0)
    lists = BatchedFlock(cfg, 3)
    assert pairs.sim.pairwise and not lists.sim.pairwise
    pairs.reset([7, 8, 9])
    lists.reset([7, 8, 9])
    # the table's entries are ring slots (-1: none), in the smallest signed type holding them
    dtype = pairs.state.pair_due.dtype
    assert np.iinfo(dtype).max >= pairs.sim.ring_slots - 1
    assert dtype == (np.int8 if pairs.sim.ring_slots <= 128 else np.int16)
    g = np.random.default_rng(3)
    held = 0
    for step in range(120):
        a = g.uniform(-1, 1, (3, cfg.n_agents, 2))
        tp, tl = pairs.step(a), lists.step(a)
        np.testing.assert_array_equal(tp.obs, tl.obs)
        np.testing.assert_array_equal(tp.reward, tl.reward)
        if step % 10 == 0:  # every message held, receiver by receiver, sender by sender
            for b, i, j in np.ndindex(3, pairs.sim.M, pairs.sim.M):
                mp, ml = pairs.sim.message(pairs.state, b, i, j), lists.sim.message(lists.state, b, i, j)
                assert (mp is None) == (ml is None)
                if mp is not None:
                    held += 1
                    for x, y in zip(mp, ml):
                        np.testing.assert_array_equal(x, y)
    np.testing.assert_array_equal(pairs.state.pos, lists.state.pos)
    assert held > 0


def test_merge_per_pair_takes_the_newest_due_fix_once():
    """Receiver 0 of 3 holds sender 1's fix of t = 1.0 (column 0) and nothing of sender 2
    (column 1).  For the merge of decision 5 the ring's slot 0 (fixes of t = 0.8) is due from
    sender 1, slot 1 (t = 1.2) from sender 2; for decision 6, slot 1 from sender 1.  Nothing
    is sent in these decisions: :func:`kernels.listen_pairs` only merges."""
    L, B, M, C, D, Q = 2, 1, 3, 2, 2, 4  # ring slots, flocks, copters, capacity, dim, due slots
    ring_pos = np.arange(L * B * M * D, dtype=float).reshape(L, B, M, D)
    ring_vel, ring_time = -ring_pos, np.array([[0.8], [1.2]])
    msg_pos, msg_vel = np.zeros((B, M, C, D)), np.zeros((B, M, C, D))
    msg_time = np.full((B, M, C), -np.inf)
    msg_time[0, 0, 0] = 1.0
    due = np.full((B, Q, M, C), -1, np.int32)
    due[0, 5 % Q, 0, 0], due[0, 5 % Q, 0, 1], due[0, 6 % Q, 0, 0] = 0, 1, 1

    ring = kernels.Ring(pos=ring_pos, vel=ring_vel, time=ring_time, src=np.array([[0], [1]]),
                        head=np.zeros(B, np.int64))
    messages = kernels.Messages(senders=np.zeros((B, M, C), np.int32),
                                count=np.full((B, M), C, np.int32), pos=msg_pos, vel=msg_vel,
                                time=msg_time)
    # one physics step a decision
    clock = kernels.Clock(dt=1.0, ticks=1, gps_ticks=1, comm_ticks=1, tolerance=0.0)
    nothing_sent = kernels.Sent(count=np.zeros(B, np.int64), stream=np.zeros(B, np.uint64),
                                positions=np.zeros((1, B, M, D)), time=np.zeros((1, B)),
                                first_word=np.zeros((1, B), np.uint64),
                                slot=np.zeros((1, B), np.int64))
    radio = kernels.Radio(range=np.inf, delay=0.0, jitter=0.0, loss=0.0, loss_distance=1.0,
                          loss_exponent=0.0, grid_from=10**9)
    quiet = np.zeros((B, M), bool)

    def merge(k):  # the merge of decision k
        kernels.listen_pairs(np.array([0]), np.array([k]), kernels.packed(nothing_sent),
                             kernels.packed(ring), kernels.packed(messages), due, quiet,
                             np.full((B, M), -np.inf), kernels.packed(clock), kernels.packed(radio))
        return msg_time[0, 0].tolist()

    assert merge(5) == [1.0, 1.2]  # sender 1's older fix is not taken; sender 2's is
    np.testing.assert_array_equal(msg_pos[0, 0, 1], ring_pos[1, 0, 2])
    np.testing.assert_array_equal(msg_vel[0, 0, 1], ring_vel[1, 0, 2])
    assert np.all(due[:, 5 % Q] == -1)  # read once
    assert merge(6) == [1.2, 1.2]
    np.testing.assert_array_equal(msg_pos[0, 0, 0], ring_pos[1, 0, 1])
    assert np.all(due == -1) and merge(7) == [1.2, 1.2]


def test_the_state_shows_its_records_arrays_and_never_replaces_them():
    """The loops hold the state's records; its arrays by name are theirs, a copy's are the
    copy's, and replacing one (which the loops would never see) is refused."""
    from flockenv.engine import BatchedFlock
    from flockenv.config import make_config
    from flockenv.sim.state import HELD

    core = BatchedFlock(make_config("flocking"), 2)
    core.reset([0, 1])
    for st in (core.state, core.state.copy()):
        for name, (record, index) in HELD.items():
            assert getattr(st, name) is getattr(st, record)[index], name
    copy = core.state.copy()
    assert copy.pos is not core.state.pos and np.array_equal(copy.pos, core.state.pos)
    for name in ("pos", "msg_time", "ring_from", "flight"):
        with pytest.raises(AttributeError, match=name):
            setattr(core.state, name, getattr(core.state, name).copy() if name != "flight" else ())
    core.state.colliding = core.state.colliding  # (not held: the state's own)


def test_every_compiled_function_of_the_package_is_cached_under_the_package_stamp():
    """An edit to one kernel module recompiles the loops of the others that compile it in."""
    import importlib
    import pkgutil

    from numba.core.registry import CPUDispatcher

    from flockenv.sim.kernels import cache

    seen = 0
    for info in pkgutil.iter_modules(kernels.__path__):
        module = importlib.import_module(f"flockenv.sim.kernels.{info.name}")
        for f in vars(module).values():
            if isinstance(f, CPUDispatcher) and f.__module__ == module.__name__:
                assert f._cache._impl.locator.get_source_stamp() == cache.package_stamp(), f
                seen += 1
    for build in kernels.BUILDS:
        for f in build:
            assert f._cache._impl.locator.get_source_stamp() == cache.package_stamp(), f
            seen += 1
    assert seen > 40


def test_a_command_is_the_action_within_the_unit_ball_times_v_max_to_the_bit():
    rng = np.random.default_rng(4)
    a = np.concatenate([rng.normal(size=(3000, 2)) * s for s in (0.3, 1.0, 5.0, 1e-300)])
    a[:4] = [[1.0, 0.0], [0.6, 0.8], [0.0, 0.0], [np.nextafter(1.0, 2.0), 0.0]]
    for v_max in (6.0, 2.5, 0.1):
        want = kernels.clip_norm(kernels.within_unit(a) * v_max, v_max)
        for par in (0, 1):
            got = kernels.command(a.reshape(-1, 10, 2), v_max, par).reshape(-1, 2)
            assert np.array_equal(got.view(np.int64), want.view(np.int64))
        norm = np.sqrt(want[:, 0] * want[:, 0] + want[:, 1] * want[:, 1])
        assert (norm <= v_max * (1 + 2 * np.finfo(float).eps)).all()  # (one rounding)


def test_the_state_is_finite_only_when_every_element_is():
    x, v = np.zeros((2, 3, 2)), np.full((2, 3, 2), 1e308)
    assert kernels.all_finite(x, v)  # large, and a sum of them would overflow: still finite
    for bad in (np.nan, np.inf, -np.inf):
        for arr in (x, v):
            saved = arr[1, 2, 1]
            arr[1, 2, 1] = bad
            assert not kernels.all_finite(x, v)
            arr[1, 2, 1] = saved


def test_a_batch_runs_the_build_that_is_faster_now():
    choice = kernels.BuildChoice(1)
    P, E = choice.PROBES, choice.EVERY
    order = []

    def fly(steps, serial, parallel):  # seconds a step takes with each build
        for _ in range(steps):
            par = choice.step()
            order.append(par)
            choice.took(par, parallel if par else serial)

    fly(2 * P, serial=1.0, parallel=0.5)  # an idle machine: across cores is faster
    assert order == [0, 1] * P and choice.par == 1
    fly(E, serial=1.0, parallel=0.5)
    assert set(order[2 * P:]) == {1}
    fly(2 * P, serial=1.0, parallel=3.0)  # a busy neighbour now: one thread is faster
    assert order[-2 * P:] == [0, 1] * P and choice.par == 0
    fly(E, serial=1.0, parallel=3.0)
    assert set(order[-E:]) == {0}
    fly(2 * P, serial=1.0, parallel=0.9)  # the neighbour has gone
    assert choice.par == 1
    serial = kernels.BuildChoice(0)  # a batch that runs serially never probes
    for _ in range(3 * (E + 2 * P)):
        assert serial.step() == 0
        serial.took(0, 1.0)


def test_switching_builds_mid_episode_changes_no_bit(monkeypatch):
    from flockenv.engine import BatchedFlock
    from flockenv.config import make_config

    if numba.config.NUMBA_NUM_THREADS < 2:
        pytest.skip("one thread: every batch runs serially")
    monkeypatch.setattr(kernels.BuildChoice, "EVERY", 3)  # probe all the time
    B = kernels.PARALLEL_BATCH
    cfg = make_config("flocking", packet_loss=0.2)
    switching, serial = BatchedFlock(cfg, B), BatchedFlock(cfg, B)
    serial._choice = kernels.BuildChoice(0)
    serial._use_build(0)
    switching.reset(range(B))
    serial.reset(range(B))
    g = np.random.default_rng(3)
    seen = set()
    for _ in range(20):
        a = g.uniform(-1.2, 1.2, (B, cfg.n_agents, 2))
        par = switching._choice.step()
        ts, tr = switching.step(a), serial.step(a)
        seen.add(par)
        # one build object, shared: what the simulator runs, the observer and the rewarder run
        assert switching.sim.build is switching.observer.build is switching.rewarder.build
        assert switching.sim.loops is kernels.BUILDS[par] is switching.build.loops
        assert switching.par == switching.sim.par == par
        np.testing.assert_array_equal(ts.obs, tr.obs)
        np.testing.assert_array_equal(ts.reward, tr.reward)
        np.testing.assert_array_equal(ts.table, tr.table)
    assert seen == {0, 1}
    np.testing.assert_array_equal(switching.state.pos, serial.state.pos)
