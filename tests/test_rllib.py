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
        return p.module.state_dict(), (p.filter.mean.tolist(), p.filter.var.tolist(), p.filter.count)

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


def test_an_rllib_run_without_rllib_says_what_to_install(run, monkeypatch):
    monkeypatch.setitem(sys.modules, "flockenv.training.rllib", None)
    with pytest.raises(ValueError, match=r'loading it needs RLlib: pip install "flockenv\[rllib\]"'):
        load_policy(str(run), _cfg())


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
