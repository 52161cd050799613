"""The set architectures (training/extractors.py): one network for any flock size, blind to
the order of the neighbour slots and to the content of empty ones; the mixture VecEnv."""

import gymnasium
import numpy as np
import pytest

pytest.importorskip("stable_baselines3")

import torch  # noqa: E402

import flockenv  # noqa: E402
from flockenv.baselines import make_policy  # noqa: E402
from flockenv.observation import obs_layout  # noqa: E402
from flockenv.training.extractors import SET_ARCHS, SetLayout  # noqa: E402
from flockenv.training.sb3_files import build_policy  # noqa: E402
from flockenv.vector import FlockVecEnv, MixtureVecEnv  # noqa: E402

CONTRACT = {"obs_contract": True, "obs_frame": "agent"}


def _config(n=10, **kw):
    return flockenv.make_config("flocking", n_agents=n, **CONTRACT, **kw)


def _arch(kind, cfg, **kw):
    layout = SetLayout.of(obs_layout(cfg), cfg.physics.dim)
    width = next(reversed(obs_layout(cfg).values())).stop
    return {"library": "stable-baselines3", "class": "ActorCriticPolicy",
            "observation_shape": [width], "action_low": [-1.0, -1.0], "action_high": [1.0, 1.0],
            "net_arch": [32, 32], "activation_fn": "Tanh", "ortho_init": True,
            "log_std_init": -0.5, "share_features_extractor": True,
            "features_extractor": {"kind": kind, "layout": layout.to_json(), "hidden": 16, **kw}}


def _policy(kind, cfg, width=None, seed=0):
    torch.manual_seed(seed)
    policy = build_policy(_arch(kind, cfg), width=width)
    # the output layer starts near 0 (SB3's gain 0.01): give it weights that show differences
    with torch.no_grad():
        for p in policy.parameters():
            p.add_(0.3 * torch.randn_like(p))
    policy.set_training_mode(False)
    return policy


def _observations(cfg, seed=3, steps=15):
    """Real observations of a flying flock (some slots empty, ages and noise as flown)."""
    env = flockenv.parallel_env(config=cfg.replace(comm_range=30.0))
    obs, _ = env.reset(seed=seed)
    law = make_policy("vasarhelyi", env.config)
    for _ in range(steps):
        obs, *_ = env.step(law.act(obs))
    return np.stack([obs[a] for a in env.possible_agents]).astype(np.float32)


def _out(policy, obs):
    with torch.no_grad():
        x = torch.as_tensor(obs)
        actions = policy.get_distribution(x).distribution.mean.numpy()
        return actions, policy.predict_values(x).numpy()


def _slots(cfg, obs):
    """The four neighbour fields of ``obs`` as (M, K, width) arrays."""
    lay, K, D = obs_layout(cfg), cfg.n_neighbors, cfg.physics.dim
    return {n: obs[:, lay[n]].reshape(len(obs), K, -1) for n in
            ("neighbor_rel_pos", "neighbor_rel_vel", "neighbor_age", "neighbor_mask")}, lay, K, D


def _write(cfg, obs, slots):
    lay = obs_layout(cfg)
    out = obs.copy()
    for n, v in slots.items():
        out[:, lay[n]] = v.reshape(len(obs), -1)
    return out


@pytest.mark.parametrize("kind", SET_ARCHS)
def test_permuting_the_neighbour_slots_leaves_action_and_value_unchanged(kind):
    cfg = _config()
    obs = _observations(cfg)
    slots, *_ = _slots(cfg, obs)
    assert 0 < slots["neighbor_mask"].mean() < 1          # some slots heard, some empty
    policy = _policy(kind, cfg)
    base = _out(policy, obs)
    rng = np.random.default_rng(0)
    for _ in range(3):
        perm = rng.permutation(cfg.n_neighbors)
        shuffled = _write(cfg, obs, {n: v[:, perm] for n, v in slots.items()})
        assert not np.array_equal(shuffled, obs)
        for a, b in zip(base, _out(policy, shuffled)):
            np.testing.assert_allclose(a, b, rtol=1e-5, atol=1e-6)
    # a permutation of the slot fields that does not keep a slot together changes it
    broken = dict(slots, neighbor_rel_pos=slots["neighbor_rel_pos"][:, ::-1])
    assert not np.allclose(base[0], _out(policy, _write(cfg, obs, broken))[0], atol=1e-4)


@pytest.mark.parametrize("kind", SET_ARCHS)
def test_the_content_of_a_masked_slot_changes_nothing(kind):
    cfg = _config()
    obs = _observations(cfg)
    slots, *_ = _slots(cfg, obs)
    empty = slots["neighbor_mask"] < 0.5      # (M, K, 1)
    policy = _policy(kind, cfg)
    base = _out(policy, obs)
    rng = np.random.default_rng(1)
    junk = {n: np.where(empty, rng.normal(0, 5, v.shape), v).astype(np.float32)
            for n, v in slots.items() if n != "neighbor_mask"}
    junk["neighbor_mask"] = slots["neighbor_mask"]
    changed = _write(cfg, obs, junk)
    assert not np.array_equal(changed, obs)
    for a, b in zip(base, _out(policy, changed)):
        np.testing.assert_array_equal(a, b)
    # the same junk in a heard slot does change the action
    heard = dict(junk, neighbor_mask=np.ones_like(slots["neighbor_mask"]))
    assert not np.allclose(base[0], _out(policy, _write(cfg, obs, heard))[0], atol=1e-4)


@pytest.mark.parametrize("kind", SET_ARCHS)
def test_one_network_reads_any_number_of_slots(kind):
    """The weights do not depend on K: the network built for 9 slots and for 99 is the same
    network, and 90 more empty slots change nothing."""
    small, big = _config(10), _config(100)
    a, b = _policy(kind, small), _policy(kind, small, width=obs_layout(big)["neighbor_mask"].stop)
    assert a.observation_space.shape != b.observation_space.shape
    b.load_state_dict(a.state_dict())
    obs = _observations(small)
    slots, lay, K, D = _slots(small, obs)
    wide = {n: np.concatenate([v, np.zeros((len(obs), 99 - K, v.shape[2]), np.float32)], 1)
            for n, v in slots.items()}
    own = [obs[:, s] for n, s in lay.items() if not n.startswith("neighbor_")]
    padded = np.concatenate(own + [wide[n].reshape(len(obs), -1) for n in
                                   ("neighbor_rel_pos", "neighbor_rel_vel", "neighbor_age",
                                    "neighbor_mask")], 1)
    assert padded.shape[1] == obs_layout(big)["neighbor_mask"].stop
    for x, y in zip(_out(a, obs), _out(b, padded)):
        np.testing.assert_allclose(x, y, rtol=1e-5, atol=1e-6)


@pytest.mark.parametrize("kind", SET_ARCHS)
def test_a_copter_that_hears_nobody_gets_a_finite_action(kind):
    cfg = _config()
    obs = _observations(cfg)
    slots, *_ = _slots(cfg, obs)
    deaf = _write(cfg, obs, {n: np.zeros_like(v) for n, v in slots.items()})
    actions, values = _out(_policy(kind, cfg), deaf)
    assert np.isfinite(actions).all() and np.isfinite(values).all()
    # and what it does then depends on its own state, not on the (empty) slots
    assert not np.allclose(actions[0], actions[1])


def test_set_layout_finds_k_from_the_width_and_refuses_widths_that_fit_no_k():
    for n in (2, 10, 31):
        cfg = _config(n)
        lay = SetLayout.of(obs_layout(cfg), 2)
        width = obs_layout(cfg)["neighbor_mask"].stop
        assert lay.k_of(width) == n - 1 and lay.layout(n - 1) == obs_layout(cfg)
    with pytest.raises(ValueError, match="does not fit this network"):
        lay.k_of(width + 1)
    with pytest.raises(ValueError, match="invalid set layout"):
        SetLayout.from_json({"own": [["x", 2]]})
    with pytest.raises(ValueError, match="needs the neighbour fields"):
        SetLayout.of({"own_velocity": slice(0, 2)}, 2)
    arch = _arch("deepsets", _config())
    with pytest.raises(ValueError, match="not .*a flat"):
        build_policy({k: v for k, v in arch.items() if k != "features_extractor"}, width=50)
    with pytest.raises(ValueError, match="features_extractor"):
        build_policy({**arch, "features_extractor": {**arch["features_extractor"], "kind": "gnn"}})


# ----------------------------------------------------------------- the mixture VecEnv
def _members():
    return [FlockVecEnv(_config(3, max_seconds=1.0), 2),
            FlockVecEnv(_config(10, max_seconds=1.0, comm_delay=0.0), 3)]


def test_mixture_concatenates_the_members_slots_padded_to_one_layout():
    mix = MixtureVecEnv(_members())
    assert mix.num_envs == 2 * 3 + 3 * 10 and mix.n_flocks == 5
    assert mix.obs_layout == obs_layout(_config(10))
    assert mix.seed(7) == [7] * 3 + [8] * 3 + [9] * 10 + [10] * 10 + [11] * 10
    obs = mix.reset()
    alone = [FlockVecEnv(_config(3, max_seconds=1.0), 2), FlockVecEnv(_config(10, max_seconds=1.0,
                                                                           comm_delay=0.0), 3)]
    alone[0].seed(7)
    alone[1].seed(9)
    small, big = alone[0].reset(), alone[1].reset()
    np.testing.assert_array_equal(obs[6:], big)
    rng = np.random.default_rng(0)
    lay3 = obs_layout(_config(3))
    for step in range(5):
        a = rng.uniform(-1, 1, (mix.num_envs, 2))
        obs, rew, done, infos = mix.step(a)
        s_obs, s_rew, s_done, s_infos = alone[0].step(a[:6])
        b_obs, b_rew, *_ = alone[1].step(a[6:])
        np.testing.assert_array_equal(obs[6:], b_obs)
        np.testing.assert_array_equal(rew, np.concatenate([s_rew, b_rew]))
        for name, s in mix.obs_layout.items():          # the 3-copter flocks, padded
            src = s_obs[:, lay3[name]]
            np.testing.assert_array_equal(obs[:6, s][:, :src.shape[1]], src)
            assert not obs[:6, s][:, src.shape[1]:].any()
        if step == 4:   # the end of the 1 s episodes: terminal observations padded too
            assert done.all()
            assert infos[0]["terminal_observation"].shape == (mix.observation_space.shape[0],)
            np.testing.assert_array_equal(infos[0]["terminal_observation"][:2],
                                          s_infos[0]["terminal_observation"][:2])
    assert mix.get_attr("n_agents", [0, 6]) == [3, 10]


def test_mixture_refuses_members_with_other_fields_or_too_few_slots():
    with pytest.raises(ValueError, match="same fields besides the neighbour slots"):
        MixtureVecEnv([FlockVecEnv(_config(3), 1), FlockVecEnv(flockenv.make_config("flocking"), 1)])
    with pytest.raises(ValueError, match="n_neighbors must be an integer >= "):
        MixtureVecEnv(_members(), n_neighbors=4)
    with pytest.raises(ValueError, match="non-empty list of FlockVecEnv"):
        MixtureVecEnv([])


# ----------------------------------------------------------------- the grouped forward pass
def _attention_as_written(ex, obs):
    """The attention extractor's features computed as its docstring defines them: every
    token (the null token and each heard neighbour's phi) projected to a key and a value,
    all K slots at once, masked softmax of the query's scores; no grouping, no algebra."""
    from flockenv.training.extractors import AttentionExtractor

    assert isinstance(ex, AttentionExtractor)
    x = torch.as_tensor(obs)
    own, rel, vel, age, mask = ex.read(x)
    own_h = ex.own_net(own)
    B, K, h, H = len(x), mask.shape[1], ex.hidden, ex.heads
    dh = h // H
    phi = ex.phi(ex.slot_features(own, rel, vel, age, mask))                    # (B, K, h)
    tokens = torch.cat([ex.null.expand(B, 1, h), phi], 1)
    present = torch.cat([torch.ones(B, 1, dtype=torch.bool), mask], 1)
    q = ex.query(own_h).reshape(B, H, 1, dh)
    k = ex.key(tokens).reshape(B, 1 + K, H, dh).transpose(1, 2)
    v = ex.value(tokens).reshape(B, 1 + K, H, dh).transpose(1, 2)
    scores = (q @ k.transpose(-1, -2)) / dh ** 0.5
    att = torch.softmax(scores.masked_fill(~present[:, None, None, :], -torch.inf), -1)
    return torch.cat([own_h, ex.out((att @ v).reshape(B, h))], 1)


def _extractor(kind, cfg, seed=0, **kw):
    from flockenv.training.extractors import extractor_class

    torch.manual_seed(seed)
    layout = SetLayout.of(obs_layout(cfg), cfg.physics.dim)
    width = obs_layout(cfg)["neighbor_mask"].stop
    space = gymnasium.spaces.Box(-np.inf, np.inf, (width,), np.float32)
    ex = extractor_class(kind)(space, layout, hidden=16, **kw)
    with torch.no_grad():
        for p in ex.parameters():
            p.add_(0.3 * torch.randn_like(p))
    return ex


def _mixed_observations():
    """Observations of copters that hear from 0 to 29 neighbours: a 30-copter flock in
    range of some, some slots emptied, a few copters deaf."""
    cfg = _config(30)
    obs = _observations(cfg, steps=20)
    slots, *_ = _slots(cfg, obs)
    heard = np.arange(len(obs)) % 31                     # copter m hears its nearest m % 31
    keep = (np.arange(cfg.n_neighbors)[None, :] < heard[:, None])[..., None]
    return cfg, _write(cfg, obs, {n: np.where(keep, v, 0.0).astype(np.float32)
                                  for n, v in slots.items()})


def test_the_grouped_attention_is_the_attention_as_written():
    cfg, obs = _mixed_observations()
    ex = _extractor("attention", cfg, heads=4)
    with torch.no_grad():
        got, want = ex(torch.as_tensor(obs)), _attention_as_written(ex, obs)
    np.testing.assert_allclose(got.numpy(), want.numpy(), rtol=1e-4, atol=1e-5)
    # and the gradients the learner follows are those of the attention as written
    g1 = torch.autograd.grad(ex(torch.as_tensor(obs)).square().mean(), list(ex.parameters()))
    g2 = torch.autograd.grad(_attention_as_written(ex, obs).square().mean(),
                             list(ex.parameters()))
    for a, b in zip(g1, g2):
        np.testing.assert_allclose(a.numpy(), b.numpy(), rtol=1e-3, atol=1e-5)


@pytest.mark.parametrize("kind", SET_ARCHS)
@pytest.mark.parametrize("cost", [0, 10**9])
def test_how_the_copters_are_grouped_changes_no_feature(kind, cost, monkeypatch):
    """One group per count or all copters in one: the same features (the grouping is
    work, not arithmetic that reaches a copter from another)."""
    from flockenv.training import extractors

    cfg, obs = _mixed_observations()
    ex = _extractor(kind, cfg)
    with torch.no_grad():
        base = ex(torch.as_tensor(obs)).numpy()
        monkeypatch.setattr(extractors, "GROUP_COST", cost)
        np.testing.assert_allclose(ex(torch.as_tensor(obs)).numpy(), base, rtol=1e-5, atol=1e-6)
        # each copter alone: the same features as among the others
        alone = np.concatenate([ex(torch.as_tensor(obs[i:i + 1])).numpy() for i in range(6)])
    np.testing.assert_allclose(alone, base[:6], rtol=1e-5, atol=1e-6)


def test_groups_cover_every_copter_once_each_read_to_its_count(monkeypatch):
    from flockenv.training import extractors

    counts = torch.tensor([0, 0, 1, 2, 2, 5, 9, 9, 9, 17, 40, 99])
    order = torch.arange(len(counts))
    for cost, n_groups in ((0, 8), (10**9, 1)):
        monkeypatch.setattr(extractors, "GROUP_COST", cost)
        groups = extractors._groups(counts, order)
        rows = torch.cat([g for g, _ in groups])
        assert torch.equal(rows, order)                           # every copter, once, in order
        assert all(k == int(counts[g].max()) for g, k in groups)  # read to the group's most
        assert len(groups) == n_groups
    # the least slots read where a group costs nothing: one group per bound of GROUPS
    monkeypatch.setattr(extractors, "GROUP_COST", 0)
    assert [k for _, k in extractors._groups(counts, order)] == [0, 1, 2, 5, 9, 17, 40, 99]


@pytest.mark.parametrize("kind", SET_ARCHS)
def test_nearest_reads_the_nearest_heard_neighbours_only(kind):
    cfg, obs = _mixed_observations()
    capped, every = _extractor(kind, cfg, nearest=5), _extractor(kind, cfg)
    every.load_state_dict(capped.state_dict())
    slots, *_ = _slots(cfg, obs)
    first5 = (np.arange(cfg.n_neighbors) < 5)[None, :, None]
    cut = _write(cfg, obs, {n: np.where(first5, v, 0.0).astype(np.float32) for n, v in slots.items()})
    with torch.no_grad():
        got = capped(torch.as_tensor(obs)).numpy()
        np.testing.assert_allclose(got, every(torch.as_tensor(cut)).numpy(), rtol=1e-5, atol=1e-6)
        assert not np.allclose(got, every(torch.as_tensor(obs)).numpy(), atol=1e-4)
        wide = _extractor(kind, cfg, nearest=cfg.n_neighbors)   # as many as the slots: all
        wide.load_state_dict(capped.state_dict())
        np.testing.assert_array_equal(wide(torch.as_tensor(obs)).numpy(),
                                      every(torch.as_tensor(obs)).numpy())
    assert capped.config()["nearest"] == 5 and "nearest" not in every.config()


def test_nearest_is_checked_and_recorded():
    from flockenv.training.common import TrainArgs
    from flockenv.training.extractors import check_config

    cfg = _config()
    for bad in (0, -3, 2.5, "8", True):
        with pytest.raises(ValueError, match="nearest"):
            _extractor("deepsets", cfg, nearest=bad)
        with pytest.raises(ValueError, match="nearest"):
            TrainArgs(arch="attention", nearest=bad)
        with pytest.raises(ValueError, match="nearest must be"):
            check_config({**_arch("attention", cfg)["features_extractor"], "nearest": bad})
    with pytest.raises(ValueError, match="nearest applies to the set architectures"):
        TrainArgs(arch="mlp", nearest=8)
    arch = _arch("attention", cfg)
    arch["features_extractor"]["nearest"] = 4
    policy = build_policy(arch)
    assert policy.features_extractor.nearest == 4
