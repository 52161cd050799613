"""The SB3 VecEnv, training, and evaluation / comparison of policies."""

import json

import numpy as np
import pytest

pytest.importorskip("stable_baselines3")

import flockenv  # noqa: E402
from flockenv.app.cli import main  # noqa: E402
from flockenv.evaluation.compare import compare, format_table  # noqa: E402
from flockenv.training.policy import PRETRAINED, LearnedPolicy, load_policy  # noqa: E402
from flockenv.training.train import TrainArgs, train  # noqa: E402


def test_vec_env_slots_are_flocks_times_agents():
    venv = flockenv.make_vec_env(num_envs=3, max_seconds=2)
    obs = venv.reset()
    assert venv.num_envs == 30 and obs.shape == (30, venv.observation_space.shape[0])
    assert obs.dtype == np.float32 and venv.action_space.shape == (2,)


def test_vec_env_flock_b_is_the_pettingzoo_env_seeded_s_plus_b():
    venv = flockenv.make_vec_env(num_envs=3, max_seconds=2)
    venv.seed(7)
    obs = venv.reset()
    env = flockenv.parallel_env(max_seconds=2)
    eobs, _ = env.reset(seed=9)                           # flock 2
    np.testing.assert_array_equal(obs[20:30], np.stack([eobs[a] for a in env.possible_agents]))
    rng = np.random.default_rng(0)
    for k in range(10):                                   # the whole episode, 10 decisions
        a = rng.uniform(-1, 1, (30, 2))
        obs, rew, done, infos = venv.step(a)
        eobs, erew, eterm, etrunc, einfos = env.step({x: a[20 + i] for i, x in enumerate(env.possible_agents)})
        seen = np.stack([infos[20 + i].get("terminal_observation", obs[20 + i]) for i in range(10)])
        np.testing.assert_array_equal(seen, np.stack([eobs[x] for x in env.possible_agents]))
        np.testing.assert_allclose(rew[20:30], [erew[x] for x in env.possible_agents], rtol=1e-6)
        assert done[20:30].tolist() == [etrunc[x] for x in env.possible_agents]
    # truncation is flagged as such, and the flock starts its next episode at once
    assert all(i["TimeLimit.truncated"] for i in infos) and done.all()
    assert infos[20]["flock"] == einfos["drone_0"]["episode"]
    eobs, _ = env.reset()
    np.testing.assert_array_equal(obs[20:30], np.stack([eobs[x] for x in env.possible_agents]))


def test_vec_env_rejects_bad_actions_and_stays_usable():
    venv = flockenv.make_vec_env(num_envs=2, max_seconds=2)
    venv.reset()
    with pytest.raises(ValueError, match=r"actions must have shape \(20, 2\)"):
        venv.step(np.zeros((19, 2)))
    bad = np.zeros((20, 2))
    bad[3] = np.nan
    with pytest.raises(ValueError, match=r"finite \(slots \[3\]"):
        venv.step(bad)
    obs, *_ = venv.step(np.zeros((20, 2)))
    assert np.isfinite(obs).all()


def test_vec_env_slots_with_nothing_to_report_share_a_read_only_empty_info():
    import copy
    import pickle

    from stable_baselines3.common.vec_env import VecMonitor

    from flockenv.vector import NO_INFO

    venv = VecMonitor(flockenv.make_vec_env(num_envs=2, max_seconds=0.4))
    venv.reset()
    _, _, done, infos = venv.step(np.zeros((20, 2)))
    assert not done.any() and all(i is NO_INFO for i in infos) and NO_INFO == {}
    assert isinstance(NO_INFO, dict) and infos[0].get("episode") is None
    for write in (lambda i: i.__setitem__("x", 1), lambda i: i.update(x=1),
                  lambda i: i.setdefault("x", 1), lambda i: i.pop("x"), lambda i: i.clear()):
        with pytest.raises(TypeError, match=r"read-only: copy it first \(dict\(info\)\)"):
            write(infos[0])
    assert NO_INFO == {}  # untouched
    for c in (dict(infos[0]), infos[0].copy(), copy.copy(infos[0]), copy.deepcopy(infos[0]),
              pickle.loads(pickle.dumps(infos[0]))):
        assert type(c) is dict and c == {}
        c["x"] = 1
    _, _, done, infos = venv.step(np.zeros((20, 2)))  # the episode's end: each slot its own
    assert done.all() and len({id(i) for i in infos}) == 20
    assert all(i["TimeLimit.truncated"] and "episode" in i for i in infos)


def _tiny(tmp_path, **kw):
    args = dict(timesteps=2560, num_envs=2, n_steps=64, batch_size=640, n_epochs=1,
                out=str(tmp_path / "run"), overrides={"max_seconds": 10.0}, progress=False,
                checkpoint_every=1280)
    return TrainArgs(**{**args, **kw})


def test_training_smoke_saves_a_model_that_loads_and_acts(tmp_path):
    out = train(_tiny(tmp_path))
    run = json.loads((out / "run.json").read_text())
    assert run["seed"] == 0 and run["timesteps"] >= 2560 and "stable-baselines3" in run["versions"]
    assert run["config"]["max_seconds"] == 10.0
    assert (out / "policy.npz").exists() and (out / "progress.csv").exists()
    assert not list(out.rglob("*.pkl")) and not list(out.rglob("*.zip"))   # no pickles
    assert run["policy"]["net_arch"] == [64, 64] and run["status"] == "complete"
    assert list((out / "checkpoints").glob("policy_*_steps.npz"))
    cfg = flockenv.make_config("flocking", max_seconds=10.0)
    pol = load_policy(str(out), cfg)
    env = flockenv.parallel_env(config=cfg)
    obs, _ = env.reset(seed=0)
    acts = pol.act(obs)
    assert all(env.action_space(a).contains(acts[a].astype(np.float32)) for a in env.agents)
    # resume continues the same run
    more = train(_tiny(tmp_path, timesteps=5120, resume=True))
    assert json.loads((more / "run.json").read_text())["timesteps"] >= 5120


def test_same_seed_trains_the_same_model(tmp_path):
    import torch

    a = train(_tiny(tmp_path / "a"))
    b = train(_tiny(tmp_path / "b"))
    pa = LearnedPolicy(a, flockenv.make_config("flocking")).policy.state_dict()
    pb = LearnedPolicy(b, flockenv.make_config("flocking")).policy.state_dict()
    assert all(torch.equal(pa[k], pb[k]) for k in pa)


#: the first shipped policy (an MLP without the observation contract), kept as the example
#: of a shortcut
SHORTCUT = PRETRAINED.parent / "shortcut-ppo-flocking"


def test_trained_policy_flies_other_flock_sizes():
    for n in (4, 25):
        cfg = flockenv.make_config("flocking", n_agents=n, obs_contract=True)
        pol = load_policy("pretrained", cfg)
        obs, _ = flockenv.parallel_env(config=cfg).reset(seed=1)
        assert pol.act_batch(np.stack(list(obs.values()))).shape == (n, 2)


def test_trained_policy_refuses_a_scenario_it_cannot_read():
    with pytest.raises(ValueError, match="observation field 'wall'"):
        load_policy(str(SHORTCUT), flockenv.make_config("tracking"))


def test_corrupted_or_mismatched_model_files_get_clear_errors(tmp_path):
    run = tmp_path / "broken"
    run.mkdir()
    (run / "policy.npz").write_bytes(b"not an archive")
    with pytest.raises(ValueError, match="run.json is missing"):
        LearnedPolicy(run, flockenv.make_config("flocking"))
    (run / "run.json").write_text((SHORTCUT / "run.json").read_text())
    with pytest.raises(ValueError, match="policy.npz is not a readable policy.npz"):
        LearnedPolicy(run, flockenv.make_config("flocking"))
    (run / "policy.npz").write_bytes((SHORTCUT / "policy.npz").read_bytes())
    record = json.loads((SHORTCUT / "run.json").read_text())
    record["config"]["n_agents"] = 5
    (run / "run.json").write_text(json.dumps(record))
    with pytest.raises(ValueError, match="do not belong together"):
        LearnedPolicy(run, flockenv.make_config("flocking"))
    with pytest.raises(ValueError, match="neither one of"):
        load_policy(str(tmp_path / "nothing"), flockenv.make_config("flocking"))


def test_compare_flies_identical_seeds_and_reports_intervals():
    cfg = flockenv.make_config("flocking", max_seconds=10.0)
    doc = compare(["vasarhelyi", "vasarhelyi", "random"], cfg, episodes=3, seed=5)
    a, b, r = doc["results"]
    assert a["per_episode"] == b["per_episode"]            # same seeds, same flights
    phi = a["metrics"]["phi_mean"]
    assert phi["lo"] < phi["mean"] < phi["hi"]
    # the interval is the benchmark's stratified bootstrap of the per-episode values
    from flockenv.evaluation import stats
    assert (phi["mean"], phi["lo"], phi["hi"]) == stats.mean_intervals(
        np.array(a["per_episode"]["phi_mean"])[:, None])[0]
    assert r["metrics"]["phi_mean"]["mean"] < a["metrics"]["phi_mean"]["mean"]
    table = format_table(doc["results"])
    assert table.count("\n") == 4 and "| random |" in table


def test_the_shipped_policy_flocks_and_is_no_shortcut():
    cfg = flockenv.make_config("flocking", obs_contract=True, obs_frame="agent", max_seconds=40.0)
    doc = compare(["pretrained", "random"], cfg, episodes=4, seed=9000)
    ppo, rnd = (r["metrics"] for r in doc["results"])
    assert ppo["phi_mean"]["mean"] > 0.8 > rnd["phi_mean"]["mean"] + 0.5   # 0.83 here
    assert ppo["collision_events"]["mean"] < rnd["collision_events"]["mean"]
    # with the radio off it hears no one, and its order collapses
    deaf = compare(["pretrained"], cfg.replace(comm_range=0.001), episodes=4, seed=9000)
    assert deaf["results"][0]["metrics"]["phi_mean"]["mean"] < 0.3


def test_the_shipped_policy_comes_from_its_recipe():
    from flockenv.training.recipe import load_recipe

    run = json.loads((PRETRAINED / "run.json").read_text())
    recipe = load_recipe(run["args"]["recipe"])
    program, _, command = run["command"].partition(" ")
    assert program in ("flockenv", "flock")   # runs recorded before the rename say flock
    assert command.startswith(f"train --recipe {recipe['name']} ")
    for key, value in recipe["args"].items():
        assert json.loads(json.dumps(run["args"][key])) == value, key
    assert run["status"] == "complete" and run["timesteps"] >= recipe["args"]["timesteps"]


def test_cli_compare_and_sweep_write_tables_json_and_plots(tmp_path, capsys):
    js, png = tmp_path / "c.json", tmp_path / "c.png"
    assert main(["compare", "vasarhelyi", "random", "--episodes", "2", "--set", "max_seconds=6",
                 "--json", str(js), "--plot", str(png)]) == 0
    out = capsys.readouterr().out
    assert "| vasarhelyi |" in out and png.exists()
    saved = json.loads(js.read_text())
    assert saved["config"]["max_seconds"] == 6.0 and saved["seed"] == 0
    assert saved["command"].startswith("flockenv compare vasarhelyi random") and "numpy" in saved["versions"]
    js, png = tmp_path / "s.json", tmp_path / "s.png"
    assert main(["sweep", "vasarhelyi", "zero", "--param", "comm_delay=0,1", "--episodes", "2",
                 "--set", "max_seconds=6", "--json", str(js), "--plot", str(png)]) == 0
    rows = json.loads(js.read_text())["rows"]
    assert [(r["comm_delay"], r["policy"]) for r in rows] == [
        (0, "vasarhelyi"), (0, "zero"), (1, "vasarhelyi"), (1, "zero")]
    assert png.exists()
    assert main(["sweep", "vasarhelyi", "--param", "comm_delay", "--episodes", "1"]) == 2
    assert main(["evaluate", "nonsense"]) == 2


# ------------------------------------------------- set architectures, mixtures, recipes
CONTRACT = {"obs_contract": True, "obs_frame": "agent", "max_seconds": 4.0}


def _set_run(tmp_path, arch="attention", frame="heading", **kw):
    args = dict(arch=arch, policy_frame=frame, timesteps=320, num_envs=1, n_steps=32,
                batch_size=160, n_epochs=1, hidden=16, net_arch=(16,), overrides=dict(CONTRACT),
                out=str(tmp_path / f"{arch}-{frame}"), progress=False, checkpoint_every=10_000)
    return train(TrainArgs(**{**args, **kw}))


@pytest.mark.parametrize("arch", ["deepsets", "attention"])
def test_a_set_network_trained_on_10_copters_flies_3_and_100(tmp_path, arch):
    out = _set_run(tmp_path, arch)
    record = json.loads((out / "run.json").read_text())["policy"]
    assert record["features_extractor"]["kind"] == arch
    assert record["features_extractor"]["layout"]["dim"] == 2 and record["frame"]["kind"] == "heading"
    for n in (3, 100):
        cfg = flockenv.make_config("flocking", n_agents=n, **CONTRACT)
        pol = load_policy(str(out), cfg)
        width = next(reversed(flockenv.observation.obs_layout(cfg).values())).stop
        # every slot of the flock goes in: the network reads K = n - 1 slots, nothing remapped
        assert pol.policy.observation_space.shape == (width,)
        assert (pol.index == np.arange(width)).all()
        env = flockenv.parallel_env(config=cfg)
        obs, _ = env.reset(seed=3)
        for _ in range(5):
            acts = pol.act(obs)
            assert all(np.isfinite(a).all() and np.linalg.norm(a) <= 1 + 1e-6 for a in acts.values())
            obs, *_ = env.step(acts)


def _turn(cfg, obs, angle):
    """Every vector field of ``obs`` turned by ``angle`` (the frame turned by -angle)."""
    from flockenv.training.heading import vector_fields

    c, s = np.cos(angle), np.sin(angle)
    R = np.array([[c, -s], [s, c]])
    lay = flockenv.observation.obs_layout(cfg)
    out = obs.copy()
    for name in vector_fields(cfg):
        v = obs[:, lay[name]].reshape(len(obs), -1, 2)
        out[:, lay[name]] = (v @ R.T).reshape(len(obs), -1)
    return out, R


def test_a_heading_frame_policy_turns_its_action_with_the_frame(tmp_path):
    cfg = flockenv.make_config("flocking", **CONTRACT)
    env = flockenv.parallel_env(config=cfg)
    obs, _ = env.reset(seed=4)
    for _ in range(8):
        obs, *_ = env.step({a: np.array([0.3, 0.1]) for a in env.agents})
    x = np.stack([obs[a] for a in env.possible_agents])
    heading = load_policy(str(_set_run(tmp_path, "deepsets")), cfg)
    observed = load_policy(str(_set_run(tmp_path, "deepsets", frame="observed")), cfg)
    base, base_obs = heading.act_batch(x), observed.act_batch(x)
    for angle in (0.7, 2.0, -2.9):
        turned, R = _turn(cfg, x, angle)
        np.testing.assert_allclose(heading.act_batch(turned), base @ R.T, atol=1e-5)
        # a network that acts in the observed frame has no such symmetry
        assert not np.allclose(observed.act_batch(turned), base_obs @ R.T, atol=1e-3)


def test_a_mixture_trains_one_policy_on_flocks_of_several_configs(tmp_path):
    mixture = ({"name": "three", "flocks": 1, "set": {"n_agents": 3}},
               {"name": "slow-radio", "flocks": 1, "set": {"comm_delay": 1.5}})
    out = _set_run(tmp_path, mixture=mixture, num_envs=2, n_steps=24, batch_size=156, timesteps=312)
    run = json.loads((out / "run.json").read_text())
    assert [m["name"] for m in run["mixture"]] == ["three", "slow-radio"]
    assert run["mixture"][0]["config"]["n_agents"] == 3
    assert run["mixture"][1]["config"]["radio"]["comm_delay"] == 1.5
    assert run["args"]["num_envs"] == 2 and run["timesteps"] >= 312
    # the slots of the 3-copter flock are padded to the 10-copter flock's 9
    assert run["policy"]["observation_shape"] == [21 + 9 * 6]   # 21 own fields (contract)
    # resume: the second segment's flocks fly root seeds after the first's
    train(TrainArgs(**{**json.loads((out / "run.json").read_text())["args"], "mixture": mixture,
                       "overrides": dict(CONTRACT), "net_arch": (16,), "timesteps": 624,
                       "resume": True}))
    assert json.loads((out / "run.json").read_text())["timesteps"] >= 624


def test_a_mixture_with_a_set_network_trains_the_same_bits_with_the_same_seed(tmp_path):
    """The recipes' route (attention over at most the nearest few heard neighbours, heading
    frame, a mixture of flock sizes): the same seed, the same weights and optimiser state
    to the bit; another seed, others."""
    mixture = ({"name": "three", "flocks": 1, "set": {"n_agents": 3}},
               {"name": "twenty", "flocks": 1, "set": {"n_agents": 20}})
    kw = dict(mixture=mixture, num_envs=2, n_steps=16, batch_size=92, n_epochs=2,
              timesteps=368, nearest=6)
    runs = [_set_run(tmp_path / name, seed=seed, **kw)
            for name, seed in (("a", 0), ("b", 0), ("c", 1))]
    arrays = [np.load(r / "policy.npz") for r in runs]
    assert json.loads((runs[0] / "run.json").read_text())["policy"]["features_extractor"][
        "nearest"] == 6
    assert arrays[0].files == arrays[1].files
    assert all(np.array_equal(arrays[0][k], arrays[1][k]) for k in arrays[0].files)
    assert not all(np.array_equal(arrays[0][k], arrays[2][k]) for k in arrays[0].files)


def test_training_seeds_stay_below_the_benchmarks():
    from flockenv.benchmark.suite import EVAL_SEED_BASE
    from flockenv.training.domains import EVAL_SEED_BASE as TRAINING_LIMIT, root_seed

    assert TRAINING_LIMIT == EVAL_SEED_BASE
    assert root_seed(0, 16, 0) == 0 and root_seed(100, 16, 2) == 132
    assert root_seed(EVAL_SEED_BASE - 16, 16, 0) == EVAL_SEED_BASE - 16
    with pytest.raises(ValueError, match="training seeds must stay below 10000"):
        root_seed(EVAL_SEED_BASE - 15, 16, 0)
    with pytest.raises(ValueError, match="training seeds must stay below"):
        root_seed(9000, 100, 10)


def test_bad_architecture_mixture_or_frame_arguments_are_refused():
    for kw, match in [({"arch": "gnn"}, "arch must be one of"),
                      ({"arch": "attention", "hidden": 30, "heads": 4}, "heads must divide"),
                      ({"policy_frame": "north"}, "policy_frame must be one of"),
                      ({"mixture": {"flocks": 2}}, "mixture must be a list"),
                      ({"mixture": [{"flocks": 0}]}, r"mixture\[0\] flocks must be"),
                      ({"mixture": [{"flocks": 1, "sett": {}}]}, r"mixture\[0\] must be"),
                      ({"mixture": [{"flocks": 1}, {"flocks": 2}], "num_envs": 5},
                       "num_envs must be the mixture's flocks in all, 3"),
                      ({"algo": "rllib-ppo", "arch": "deepsets"}, "apply to algo='ppo' only")]:
        with pytest.raises(ValueError, match=match):
            TrainArgs(**kw)
    assert TrainArgs(mixture=[{"flocks": 1}, {"flocks": 2, "set": {"n_agents": 4}}]).num_envs == 3


def test_a_mixture_member_with_a_bad_value_is_named(tmp_path):
    mixture = ({"flocks": 1}, {"name": "far", "flocks": 1, "set": {"comm_delay": -1}})
    with pytest.raises(ValueError, match=r"mixture\[1\] \(far\): comm_delay must be"):
        _set_run(tmp_path, mixture=mixture, num_envs=2)


def test_a_recipe_gives_the_arguments_it_writes_down(tmp_path):
    from flockenv.training.common import command_line, recipe_args
    from flockenv.training.recipe import load_recipe, recipe_names

    assert "flocking-v1" in recipe_names()
    written = load_recipe("flocking-v1")["args"]
    args = recipe_args("flocking-v1", overrides={"gps_sigma": 2.0}, seed=3, out=str(tmp_path))
    assert args.recipe == "flocking-v1" and args.seed == 3 and args.arch == written["arch"]
    assert args.timesteps == written["timesteps"] and len(args.mixture) == len(written["mixture"])
    assert args.overrides == {**{k: tuple(v) if isinstance(v, list) else v
                                 for k, v in written["overrides"].items()}, "gps_sigma": 2.0}
    assert command_line(args) == (f"flockenv train --recipe flocking-v1 --timesteps "
                                  f"{written['timesteps']} --seed 3 --out {tmp_path} "
                                  "--set gps_sigma=2.0")
    # a recipe of one's own: a file; an unknown argument in it is named
    own = tmp_path / "mine.json"
    own.write_text(json.dumps({"name": "mine", "args": {"arch": "deepsets", "timesteps": 10}}))
    assert recipe_args(str(own)).recipe == str(own)
    own.write_text(json.dumps({"args": {"arch": "deepsets", "timestep": 10}}))
    with pytest.raises(ValueError, match=r"unknown argument\(s\) \['timestep'\]"):
        recipe_args(str(own))
    with pytest.raises(ValueError, match="--recipe must be a recipe file"):
        recipe_args("flocking-v9")
    own.write_text("{not json")
    with pytest.raises(ValueError, match="not readable JSON"):
        recipe_args(str(own))


def test_a_policy_trained_under_the_contract_is_flown_with_it(tmp_path, capsys):
    out = _set_run(tmp_path, "deepsets")
    with pytest.raises(ValueError, match="flies with obs_contract=True"):
        load_policy(str(out), flockenv.make_config("flocking"))
    assert main(["evaluate", str(out), "--episodes", "1", "--set", "max_seconds=2"]) == 0
    err = capsys.readouterr().err
    assert "flying with obs_contract=True" in err
    # said otherwise on the command line, it is refused with the reason
    assert main(["evaluate", str(out), "--episodes", "1", "--set", "obs_contract=False"]) == 2
    assert "flies with obs_contract=True" in capsys.readouterr().err
