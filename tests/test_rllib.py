"""RLlib training (flockenv train --algo rllib-ppo) and its evaluation beside the other policies."""

import csv
import json
import math
import os
import shutil
import subprocess
import sys

import numpy as np
import pytest

ray = pytest.importorskip("ray")
pytest.importorskip("ray.rllib")

import flockenv  # noqa: E402
from flockenv.app.cli import main  # noqa: E402
from flockenv.training.policy import PRETRAINED, RLlibPolicy, load_policy, policy_label  # noqa: E402
from flockenv.training.rllib import FlockRLlibEnv, module_path  # noqa: E402
from flockenv.training.train import TrainArgs, train  # noqa: E402

# 3 iterations of 2 flocks x 128 decisions x 4 copters; 200-decision episodes end in the second only
N, SECONDS, FLOCKS = 4, 40.0, 2
ITERATION = FLOCKS * 128 * N
STEPS = 3 * ITERATION
SETS = ["--set", f"n_agents={N}", "--set", f"max_seconds={SECONDS:g}"]


@pytest.fixture(scope="module")
def local_ray():
    ray.init(num_cpus=2, include_dashboard=False, log_to_driver=False, configure_logging=False)
    yield
    ray.shutdown()


@pytest.fixture(scope="module")
def run(local_ray, tmp_path_factory):
    """One real training run through the CLI, with one remote env runner."""
    out = tmp_path_factory.mktemp("rllib") / "run"
    assert main(["train", "--algo", "rllib-ppo", "--timesteps", str(STEPS), "--num-envs",
                 str(FLOCKS), "--num-env-runners", "1", "--out", str(out), *SETS]) == 0
    return out


def _cfg(**kw):
    return flockenv.make_config("flocking", **{"n_agents": N, "max_seconds": SECONDS, **kw})


def _tiny_kwargs(out, **kw):
    args = dict(algo="rllib-ppo", timesteps=512, num_envs=2, n_steps=32, batch_size=128,
                n_epochs=2, overrides={"n_agents": N, "max_seconds": 6.0}, out=str(out),
                num_env_runners=0, progress=False)
    return {**args, **kw}


def _tiny(out, **kw):
    return TrainArgs(**_tiny_kwargs(out, **kw))


def test_run_folder_holds_checkpoint_record_and_progress(run):
    record = json.loads((run / "run.json").read_text())
    sb3_keys = {"args", "config", "scenario", "seed", "timesteps", "wall_seconds", "versions",
                "command", "status", "policy", "segments"}
    assert set(record) == sb3_keys and record["status"] == "complete"
    assert record["policy"]["fcnet_hiddens"] == [64, 64] and (run / "policy.npz").exists()
    assert record["args"]["algo"] == "rllib-ppo" and record["args"]["num_env_runners"] == 1
    assert record["timesteps"] == STEPS and record["seed"] == 0 and record["wall_seconds"] > 0
    assert record["config"]["n_agents"] == N and record["config"]["max_seconds"] == SECONDS
    assert record["versions"]["ray"] == ray.__version__ and "gymnasium" in record["versions"]
    assert record["command"].startswith("flockenv train --scenario flocking --algo rllib-ppo "
                                        f"--timesteps {STEPS}")
    assert "--num-env-runners 1" in record["command"]
    assert module_path(run / "checkpoint").is_dir() and (run / "curve.png").exists()
    with open(run / "progress.csv") as f:
        rows = list(csv.DictReader(f))
    assert [int(r["time/total_timesteps"]) for r in rows] == [ITERATION, 2 * ITERATION, STEPS]
    first, second, third = rows
    for r in (first, third):
        assert int(r["flock/episodes"]) == 0 and r["flock/phi_mean"] == ""
        assert r["rollout/ep_rew_mean"] == ""                 # empty, as before any episode ended
    assert int(second["flock/episodes"]) == FLOCKS
    assert -1 <= float(second["flock/phi_mean"]) <= 1 and float(second["flock/collision_events"]) >= 0
    assert math.isfinite(float(second["rollout/ep_rew_mean"]))


def test_observation_filter_saw_every_observation_exactly_once(run):
    # Every agent-step brings one new observation, every episode start one per copter: the
    # statistics the evaluated policy normalises with are those of all training samples,
    # merged from the remote env runner.
    pol = load_policy(str(run), _cfg())
    steps_per_flock = STEPS // N // FLOCKS
    starts = FLOCKS * math.ceil(steps_per_flock / (SECONDS / 0.2))
    assert pol.filter.count == STEPS + N * starts
    assert np.isfinite(pol.filter.var).all() and pol.filter.var.max() > 0


def test_rllib_policy_acts_deterministically_in_range(run):
    cfg = _cfg()
    pol = load_policy(str(run), cfg)
    assert isinstance(pol, RLlibPolicy) and policy_label(str(run)) == f"rllib:{run.name}"
    env = flockenv.parallel_env(config=cfg)
    obs, _ = env.reset(seed=3)
    x = np.stack([obs[a] for a in env.agents])
    a, b = pol.act_batch(x), pol.act_batch(x.copy())
    assert a.shape == (N, 2) and np.all(np.abs(a) <= 1) and np.array_equal(a, b)
    acts = pol.act(obs)
    assert all(env.action_space(k).contains(acts[k].astype(np.float32)) for k in env.agents)
    filter_, pol.filter = pol.filter, None                   # the filter is part of acting
    assert not np.allclose(pol.act_batch(x), a)
    pol.filter = filter_
    for n in (3, 7):                                          # other flock sizes, same slots
        other = _cfg(n_agents=n)
        obs, _ = flockenv.parallel_env(config=other).reset(seed=1)
        assert load_policy(str(run), other).act_batch(np.stack(list(obs.values()))).shape == (n, 2)


def test_cli_evaluates_and_compares_it_beside_the_law(run, tmp_path, capsys):
    assert main(["evaluate", str(run), "--episodes", "2", *SETS]) == 0
    assert f"| rllib:{run.name} |" in capsys.readouterr().out
    js = tmp_path / "c.json"
    assert main(["compare", str(run), "vasarhelyi", "--episodes", "2", *SETS,
                 "--json", str(js)]) == 0
    out = capsys.readouterr().out
    assert f"| rllib:{run.name} |" in out and "| vasarhelyi |" in out
    results = json.loads(js.read_text())["results"]
    assert [r["policy"] for r in results] == [f"rllib:{run.name}", "vasarhelyi"]
    assert all(len(r["per_episode"]["phi_mean"]) == 2 for r in results)


def test_same_seed_trains_the_same_policy_in_any_process(local_ray, tmp_path):
    import torch

    def weights(out):
        p = load_policy(str(out), _cfg(max_seconds=6.0))
        return p.actor.net.state_dict(), (p.filter.mean.tolist(), p.filter.var.tolist(), p.filter.count)

    # a saves a checkpoint after its first iteration, b does not: saving changes nothing
    a, fa = weights(train(_tiny(tmp_path / "a", checkpoint_every=256)))
    b, fb = weights(train(_tiny(tmp_path / "b")))
    assert all(torch.equal(a[k], b[k]) for k in a) and fa == fb
    c, _ = weights(train(_tiny(tmp_path / "c", seed=1)))
    assert not all(torch.equal(a[k], c[k]) for k in a)
    # another process with another string hash seed (RLlib orders agents through sets)
    seed = str(int(os.environ.get("PYTHONHASHSEED", "0") or 0) + 1)
    code = ("from flockenv.training.train import TrainArgs, train; "
            f"train(TrainArgs(**{_tiny_kwargs(tmp_path / 'd')!r})); print(hash('drone_0'))")
    done = subprocess.run([sys.executable, "-c", code], env={**os.environ, "PYTHONHASHSEED": seed},
                          capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, done.stderr[-2000:]
    assert int(done.stdout.split()[-1]) != hash("drone_0")
    d, fd = weights(tmp_path / "d")
    assert all(torch.equal(a[k], d[k]) for k in a) and fa == fd


def test_resume_continues_the_run(run, tmp_path):
    out = tmp_path / "more"
    shutil.copytree(run, out)
    more = train(TrainArgs(algo="rllib-ppo", timesteps=STEPS + ITERATION, num_envs=FLOCKS,
                           overrides={"n_agents": N, "max_seconds": SECONDS}, out=str(out),
                           num_env_runners=1, resume=True, progress=False, trust=True))
    record = json.loads((more / "run.json").read_text())
    assert record["timesteps"] == STEPS + ITERATION
    with open(more / "progress.csv") as f:   # appended: the first run's rows, then one more
        assert [int(r["time/total_timesteps"]) for r in csv.DictReader(f)] == [
            ITERATION, 2 * ITERATION, STEPS, STEPS + ITERATION]
    # the checkpoint is pickles: resuming needs trust
    with pytest.raises(ValueError, match="--trust-pickles"):
        train(TrainArgs(algo="rllib-ppo", timesteps=STEPS + 2 * ITERATION, num_envs=FLOCKS,
                        overrides={"n_agents": N, "max_seconds": SECONDS}, out=str(out),
                        num_env_runners=1, resume=True, progress=False))


def test_flocks_fly_distinct_seeds_across_env_runners():
    class Context(dict):
        worker_index = 2

    env = FlockRLlibEnv(Context(scenario="flocking", overrides={"n_agents": N}, seed=10,
                                flocks_per_runner=3))
    obs, _ = env.reset(seed=10 + 2 + 1)                       # RLlib's seed for flock 1 of runner 2
    ref, _ = flockenv.parallel_env(n_agents=N).reset(seed=10 + 2 * 3 + 1)
    assert list(obs) == list(range(N))
    np.testing.assert_array_equal(np.stack(list(obs.values())), np.stack(list(ref.values())))


def test_bad_arguments_get_clear_errors(tmp_path, capsys, monkeypatch):
    with pytest.raises(ValueError, match=r"algo must be one of \['ppo', 'rllib-ppo'\] \(got 'sac'\)"):
        TrainArgs(algo="sac")
    with pytest.raises(ValueError, match="num_env_runners only apply to algo='rllib-ppo'"):
        TrainArgs(num_env_runners=2)
    with pytest.raises(ValueError, match="address only apply to algo='rllib-ppo'"):
        TrainArgs(address="auto")
    with pytest.raises(ValueError, match="num_env_runners must be an integer >= 0"):
        TrainArgs(algo="rllib-ppo", num_env_runners=-1)
    assert main(["train", "--num-env-runners", "1", "--out", str(tmp_path / "x")]) == 2
    assert "only apply to algo='rllib-ppo'" in capsys.readouterr().err
    with pytest.raises(SystemExit):
        main(["train", "--algo", "sac"])
    # a folder of the other algorithm is not overwritten
    sb3 = tmp_path / "sb3"
    sb3.mkdir()
    (sb3 / "run.json").write_text((PRETRAINED / "run.json").read_text())
    with pytest.raises(ValueError, match="holds a run of algo 'ppo'"):
        train(_tiny(sb3))
    # without RLlib installed
    monkeypatch.setitem(sys.modules, "flockenv.training.rllib", None)
    with pytest.raises(ValueError, match=r'pip install "flockenv\[rllib\]"'):
        train(_tiny(tmp_path / "y"))


def test_missing_corrupt_or_mismatched_checkpoints_get_clear_errors(run, tmp_path):
    cfg = _cfg()
    broken = tmp_path / "broken"
    shutil.copytree(run, broken)
    (broken / "policy.npz").write_bytes(b"not an archive")
    with pytest.raises(ValueError, match="policy.npz is not a readable policy.npz"):
        load_policy(str(broken), cfg)
    (broken / "policy.npz").unlink()                           # the pickled checkpoint is left
    with pytest.raises(ValueError, match="checkpoint is an RLlib checkpoint, stored with pickle"):
        load_policy(str(broken), cfg)
    state = next(module_path(broken / "checkpoint").glob("module_state.*"))
    state.write_bytes(b"not a checkpoint")
    with pytest.warns(UserWarning, match="unpickling"), \
            pytest.raises(ValueError, match="not a readable RLlib checkpoint"):
        load_policy(str(broken), cfg, trust=True)
    shutil.rmtree(broken / "checkpoint")
    with pytest.raises(ValueError, match="no RLlib checkpoint"):
        load_policy(str(broken), cfg)
    other = tmp_path / "other"
    shutil.copytree(run, other)
    record = json.loads((other / "run.json").read_text())
    record["config"]["n_agents"] = N + 2
    (other / "run.json").write_text(json.dumps(record))
    with pytest.raises(ValueError, match="do not belong together"):
        load_policy(str(other), cfg)
    (other / "run.json").write_text("{not json")
    with pytest.raises(ValueError, match="not a valid run record"):
        load_policy(str(other), cfg)


def _batch(cfg) -> np.ndarray:
    obs, _ = flockenv.parallel_env(config=cfg).reset(seed=5)
    x = np.stack(list(obs.values()))
    return np.concatenate([x, x * 3.0 + 1.0, -x]).astype(np.float32)


def _rllib_actions(run, cfg, x) -> np.ndarray:
    """The actions of RLlib's own module and filter, read from the run's checkpoint."""
    from ray.rllib.core.rl_module.rl_module import RLModule

    from flockenv.training.rllib import SharedObsFilter, filter_path, mean_action

    checkpoint = (run / "checkpoint").resolve()
    module = RLModule.from_checkpoint(module_path(checkpoint))
    obs_filter = SharedObsFilter.from_checkpoint(filter_path(checkpoint))
    pol = load_policy(str(run), cfg)                    # only for the model's input mapping
    return np.clip(mean_action(module)(obs_filter.normalize(pol.model_input(x))), -1, 1)


def test_policy_npz_gives_the_actions_of_rllibs_module(run):
    cfg = _cfg()
    x = _batch(cfg)
    pol = load_policy(str(run), cfg)
    assert pol.source.name == "policy.npz" and not hasattr(pol, "module")
    np.testing.assert_allclose(pol.act_batch(x), _rllib_actions(run, cfg, x), rtol=0, atol=1e-6)


@pytest.mark.parametrize("change", [{}, {"vf_share_layers": True}, {"free_log_std": False},
                                    {"fcnet_activation": "linear"},
                                    {"fcnet_activation": "relu", "fcnet_hiddens": [8]}])
def test_the_rebuilt_actor_is_rllibs_for_every_architecture(change):
    from flockenv.training.rllib import build_module, mean_action
    from flockenv.training.rllib_files import architecture, build_actor

    arch = {**architecture(_cfg(), [16, 16], True), **change}
    module = build_module(arch)                          # RLlib's initial (random) weights
    x = np.random.default_rng(0).normal(0.0, 3.0, (64, arch["observation_shape"][0]))
    x = x.astype(np.float32)
    actor = build_actor(arch, {k: np.asarray(v) for k, v in module.get_state().items()})
    np.testing.assert_allclose(actor(x), mean_action(module)(x), rtol=0, atol=1e-6)


def test_the_run_folder_flies_where_ray_cannot_be_imported(run, tmp_path):
    cfg = _cfg()
    x = _batch(cfg)
    np.save(tmp_path / "x.npy", x)
    code = f"""
import sys
sys.modules["ray"] = None                  # importing ray, and so RLlib, fails
import numpy as np
import flockenv
from flockenv.app.cli import main
from flockenv.training.policy import load_policy
config = flockenv.make_config("flocking", n_agents={N}, max_seconds={SECONDS})
pol = load_policy({str(run)!r}, config)
np.save({str(tmp_path / "a.npy")!r}, pol.act_batch(np.load({str(tmp_path / "x.npy")!r})))
code = main(["compare", {str(run)!r}, "--episodes", "1", *{SETS!r}])
print(sorted(m for m in sys.modules if m.startswith("ray.")))
sys.exit(code)
"""
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                          timeout=300, cwd=tmp_path)
    assert done.returncode == 0, done.stderr[-2000:]
    assert f"| rllib:{run.name} |" in done.stdout and done.stdout.strip().endswith("[]")
    np.testing.assert_allclose(np.load(tmp_path / "a.npy"), _rllib_actions(run, cfg, x),
                               rtol=0, atol=1e-6)


def test_the_checked_in_run_folder_acts_as_rllib_does():
    """tests/data/rllib-tiny (flown without RLlib by test_rllib_npz.py): its weights in
    RLlib's own module give the recorded actions."""
    import torch

    from flockenv.training.rllib import build_module, mean_action
    from flockenv.training.runfolder import ObsNormalization, read_snapshot

    data = os.path.join(os.path.dirname(__file__), "data")
    record = json.loads(open(os.path.join(data, "rllib-tiny", "run.json")).read())
    snapshot = read_snapshot(os.path.join(data, "rllib-tiny", "policy.npz"))
    module = build_module(record["policy"])
    module.load_state_dict({k: torch.as_tensor(v) for k, v in snapshot.group("module").items()})
    norm = ObsNormalization.from_group(snapshot.group("normalize"), snapshot.path,
                                       record["policy"]["observation_shape"][0])
    ref = np.load(os.path.join(data, "rllib-tiny-actions.npz"))
    pol = load_policy(os.path.join(data, "rllib-tiny"), _cfg(max_seconds=6.0))
    expected = np.clip(mean_action(module)(norm.normalize(pol.model_input(ref["obs"]))), -1, 1)
    np.testing.assert_allclose(ref["actions"], expected, rtol=0, atol=1e-6)


def test_convert_turns_a_checkpoint_only_folder_into_the_safe_form(run, tmp_path, capsys):
    cfg = _cfg()
    old = tmp_path / "old"                              # as a run before policy.npz was written
    shutil.copytree(run, old)
    (old / "policy.npz").unlink()
    record = json.loads((old / "run.json").read_text())
    del record["policy"]
    (old / "run.json").write_text(json.dumps(record))
    assert main(["convert", str(old), "--out", str(tmp_path / "safe")]) == 2
    err = capsys.readouterr().err
    assert "checkpoint is an RLlib checkpoint" in err and "--trust-pickles" in err
    assert main(["convert", str(old), "--out", str(tmp_path / "safe"), "--trust-pickles"]) == 0
    assert "unpickling" in capsys.readouterr().err
    assert main(["convert", str(old), "--trust-pickles"]) == 0      # in place
    x = _batch(cfg)
    for folder in (tmp_path / "safe", old):
        assert (folder / "policy.npz").exists() and (folder / "progress.csv").exists()
        assert json.loads((folder / "run.json").read_text())["policy"] == \
            json.loads((run / "run.json").read_text())["policy"]
        pol = load_policy(str(folder), cfg)
        assert pol.source == folder / "policy.npz"
        np.testing.assert_allclose(pol.act_batch(x), _rllib_actions(run, cfg, x), rtol=0,
                                   atol=1e-6)


def test_policy_npz_flies_exactly_as_the_pickled_checkpoint(run, tmp_path):
    cfg = _cfg()
    safe = load_policy(str(run), cfg)
    pickled = tmp_path / "pickled"
    shutil.copytree(run, pickled)
    (pickled / "policy.npz").unlink()
    with pytest.warns(UserWarning, match="unpickling"):
        trusted = load_policy(str(pickled), cfg, trust=True)
    obs, _ = flockenv.parallel_env(config=cfg).reset(seed=5)
    x = np.stack(list(obs.values()))
    x = np.concatenate([x, x * 3.0 + 1.0, -x])
    assert np.array_equal(safe.act_batch(x), trusted.act_batch(x))
