"""Run folders are data: loading one never runs code planted in it, every defect is a
clear ValueError naming the file, and training writes, resumes and restarts folders
without losing or inventing history."""

import base64
import csv
import io
import json
import pickle
import shutil
import zipfile

import numpy as np
import pytest

pytest.importorskip("stable_baselines3")

import flockenv  # noqa: E402
from flockenv.app.cli import main  # noqa: E402
from flockenv.training import callbacks  # noqa: E402
from flockenv.training.policy import PRETRAINED, LearnedPolicy, load_policy  # noqa: E402

#: an MLP run folder of the safe format (the first shipped policy) as the template here
MLP_RUN = PRETRAINED.parent / "shortcut-ppo-flocking"
from flockenv.training.train import TrainArgs, train  # noqa: E402

CFG = flockenv.make_config("flocking")


class Payload:
    """Unpickling this creates ``marker``: the stand-in for any code an attacker wants run."""

    def __init__(self, marker):
        self.marker = str(marker)

    def __reduce__(self):
        return (open, (self.marker, "w"))


def _payload(marker) -> bytes:
    return pickle.dumps(Payload(marker))


def _sb3_zip(path, marker) -> None:
    """A model.zip in stable-baselines3's layout whose every serialized field is the payload."""
    blob = {":type:": "<class 'object'>", ":serialized:": base64.b64encode(_payload(marker)).decode()}
    data = {"policy_class": blob, "observation_space": blob, "action_space": blob,
            "lr_schedule": blob, "policy_kwargs": {}, "num_timesteps": 1}
    with zipfile.ZipFile(path, "w") as z:
        z.writestr("data", json.dumps(data))
        z.writestr("policy.pth", _payload(marker))
        z.writestr("pytorch_variables.pth", _payload(marker))
        z.writestr("_stable_baselines3_version", "2.9.2")


def _npz_with_pickle(path, marker) -> None:
    """A policy.npz whose arrays are objects: loading them would unpickle the payload."""
    buf = io.BytesIO()
    arrays = {"format": np.int64(1), "timesteps": np.int64(5),
              "policy/log_std": np.array([Payload(marker)], dtype=object)}
    np.savez(buf, **arrays)
    path.write_bytes(buf.getvalue())


def _folder(tmp_path, name="run"):
    out = tmp_path / name
    shutil.copytree(MLP_RUN, out)
    return out


def _expect_clean(call, marker, match=None):
    """``call`` either works or raises a ValueError (matching ``match``); the payload never ran."""
    if match is None:
        call()
    else:
        with pytest.raises(ValueError, match=match):
            call()
    assert not marker.exists(), "the planted payload ran"


def test_a_payload_in_any_file_of_a_run_folder_never_runs_without_trust(tmp_path):
    marker = tmp_path / "PWNED"
    # 1. pickles beside a safe policy.npz are ignored: the folder loads from data alone
    run = _folder(tmp_path, "beside")
    _sb3_zip(run / "model.zip", marker)
    (run / "vecnormalize.pkl").write_bytes(_payload(marker))
    (run / "checkpoint").mkdir()
    (run / "checkpoint" / "algorithm_state.pkl").write_bytes(_payload(marker))
    _expect_clean(lambda: load_policy(str(run), CFG).act_batch(np.zeros((3, 63))), marker)
    # 2. only pickles: refused, saying what to do
    only = _folder(tmp_path, "only")
    (only / "policy.npz").unlink()
    _sb3_zip(only / "model.zip", marker)
    (only / "vecnormalize.pkl").write_bytes(_payload(marker))
    for spec in (only, only / "model.zip"):
        _expect_clean(lambda: load_policy(str(spec), CFG), marker, "--trust-pickles")
    # 3. the weights file itself carries pickled objects
    bad = _folder(tmp_path, "npz")
    _npz_with_pickle(bad / "policy.npz", marker)
    _expect_clean(lambda: load_policy(str(bad), CFG), marker, "pickled data, which is never loaded")
    # 4. run.json: code where a name is expected
    rec = _folder(tmp_path, "json")
    record = json.loads((rec / "run.json").read_text())
    record["policy"]["activation_fn"] = f"__import__('os').system('touch {marker}')"
    (rec / "run.json").write_text(json.dumps(record))
    _expect_clean(lambda: load_policy(str(rec), CFG), marker, "activation_fn must be one of")
    # 5. an RLlib run folder of pickles only
    rl = _folder(tmp_path, "rllib")
    (rl / "policy.npz").unlink()
    record = json.loads((rl / "run.json").read_text())
    record["args"]["algo"] = "rllib-ppo"
    (rl / "run.json").write_text(json.dumps(record))
    module = rl / "checkpoint/learner_group/learner/rl_module/shared"
    module.mkdir(parents=True)
    for name in ("class_and_ctor_args.pkl", "module_state.pkl"):
        (module / name).write_bytes(_payload(marker))
    _expect_clean(lambda: load_policy(str(rl), CFG), marker, "pickle|RLlib")
    # 6. --resume from a checkpoint carrying the payload
    res = _folder(tmp_path, "resume")
    (res / "checkpoints").mkdir()
    _npz_with_pickle(res / "checkpoints" / "policy_20000000_steps.npz", marker)
    _expect_clean(lambda: train(TrainArgs(out=str(res), resume=True, timesteps=30_000_000,
                                          overrides={"max_seconds": 180}, progress=False)),
                  marker, "pickled data")
    # 7. the command line says so in one line, exit status 2
    assert main(["evaluate", str(only), "--episodes", "1"]) == 2
    assert not marker.exists()
    # and the test can see a payload run: trusting the folder runs it (then fails cleanly)
    with pytest.warns(UserWarning, match="unpickling"), pytest.raises(ValueError):
        load_policy(str(only), CFG, trust=True)
    assert marker.exists()


def test_corrupt_truncated_or_mismatched_files_get_clear_errors(tmp_path):
    run = _folder(tmp_path)
    good = (run / "policy.npz").read_bytes()
    policy = run / "policy.npz"

    def fails(match):
        with pytest.raises(ValueError, match=match):
            LearnedPolicy(run, CFG)

    policy.write_bytes(good[: len(good) // 2])
    fails(r"policy\.npz is not a readable policy\.npz")
    policy.write_bytes(b"")
    fails(r"policy\.npz is not a readable policy\.npz")
    np.save(policy.open("wb"), np.zeros(3))
    fails("a single array, not an archive")
    arrays = dict(np.load(io.BytesIO(good), allow_pickle=False))
    groups = {}
    for k, v in arrays.items():
        if "/" in k:
            g, _, key = k.partition("/")
            groups.setdefault(g, {})[key] = v

    def write(**changed):
        write_snapshot(policy, timesteps=int(arrays["timesteps"]), **{**groups, **changed})

    write(policy={k: v for k, v in groups["policy"].items() if k != "log_std"})
    fails("missing .'log_std'.")
    write(policy={**groups["policy"], "action_net.weight": np.zeros((2, 32), np.float32)})
    fails("action_net.weight has shape .* do not belong together")
    write(policy={**groups["policy"], "log_std": np.array([np.nan, 0], np.float32)})
    fails("NaN or infinite")
    write(normalize={**groups["normalize"], "obs_mean": np.zeros(40), "obs_var": np.ones(40)})
    fails(r"normalisation statistics have shapes \(40,\).*do not belong together")
    norm = dict(groups["normalize"])
    del norm["obs_var"]
    write(normalize=norm)
    fails("lacks .'obs_var'.")
    write(policy={})
    fails("has no policy/. arrays")
    write()
    LearnedPolicy(run, CFG)                                         # the intact file loads
    for record, match in ((b"{not json", "not a valid run record"),
                          (b'{"scenario": "flocking"}', "not a valid run record")):
        (run / "run.json").write_bytes(record)
        fails(match)
    record = json.loads((MLP_RUN / "run.json").read_text())
    record["config"]["faults"] = 5
    (run / "run.json").write_text(json.dumps(record))
    fails("not a valid run record")
    record = json.loads((MLP_RUN / "run.json").read_text())
    record["policy"]["net_arch"] = [64]
    (run / "run.json").write_text(json.dumps(record))
    fails("do not fit the architecture")
    del record["policy"]
    (run / "run.json").write_text(json.dumps(record))
    fails("no stable-baselines3 policy architecture")


def test_trusted_pickles_load_with_a_warning_and_fail_cleanly(tmp_path, capsys):
    from stable_baselines3 import PPO
    from stable_baselines3.common.vec_env import VecNormalize

    from flockenv.vector import FlockVecEnv

    run = _folder(tmp_path)
    (run / "policy.npz").unlink()
    env = VecNormalize(FlockVecEnv(CFG, 1))
    PPO("MlpPolicy", env, n_steps=16, batch_size=16, device="cpu").save(run / "model.zip")
    env.save(str(run / "vecnormalize.pkl"))
    with pytest.raises(ValueError, match=r"model\.zip and .*vecnormalize\.pkl are stable-baselines3"):
        LearnedPolicy(run, CFG)
    with pytest.warns(UserWarning, match="unpickling .*model.zip"):
        pol = LearnedPolicy(run, CFG, trust=True)
    assert pol.act_batch(np.zeros((4, 63))).shape == (4, 2)
    # convert turns it into data; then it loads without trust and acts the same
    assert main(["convert", str(run)]) == 2
    assert "--trust-pickles" in capsys.readouterr().err
    assert main(["convert", str(run), "--trust-pickles"]) == 0
    assert "flockenv: warning: unpickling" in capsys.readouterr().err
    x = np.random.default_rng(0).normal(size=(50, 63))
    assert np.array_equal(LearnedPolicy(run, CFG).act_batch(x), pol.act_batch(x))
    assert main(["convert", str(run), "--trust-pickles"]) == 2        # policy.npz exists now
    # defects of trusted files are ValueErrors too
    (run / "policy.npz").unlink()
    (run / "vecnormalize.pkl").write_bytes(pickle.dumps({"obs_rms": None}))
    with pytest.warns(UserWarning), pytest.raises(ValueError, match="holds a dict, not a VecNormalize"):
        LearnedPolicy(run, CFG, trust=True)
    other = VecNormalize(FlockVecEnv(flockenv.make_config("flocking", n_agents=3), 1))
    other.save(str(run / "vecnormalize.pkl"))
    with pytest.warns(UserWarning), pytest.raises(ValueError, match="do not belong together"):
        LearnedPolicy(run, CFG, trust=True)
    (run / "model.zip").write_bytes(b"PK\x03\x04 truncated")
    with pytest.warns(UserWarning), pytest.raises(ValueError, match="not a readable stable-baselines3"):
        LearnedPolicy(run, CFG, trust=True)


# ------------------------------------------------------------------ training folders
def _tiny(out, **kw):
    args = dict(timesteps=2560, num_envs=2, n_steps=64, batch_size=640, n_epochs=1, out=str(out),
                overrides={"max_seconds": 10.0}, progress=False, checkpoint_every=1280)
    return TrainArgs(**{**args, **kw})


def read_snapshot(path):
    from flockenv.training.runfolder import read_snapshot

    return read_snapshot(path)


def write_snapshot(path, **kw):
    from flockenv.training.runfolder import write_snapshot

    return write_snapshot(path, **kw)


def _steps(out):
    with open(out / "progress.csv") as f:
        return [int(float(r["time/total_timesteps"])) for r in csv.DictReader(f)]


def test_an_interrupted_run_keeps_its_work_and_resume_continues_it(tmp_path, monkeypatch):
    out = tmp_path / "run"
    original = callbacks.FlockMetricsCallback._on_step

    def interrupt(self):
        if self.num_timesteps >= 3000:
            raise KeyboardInterrupt
        return original(self)

    monkeypatch.setattr(callbacks.FlockMetricsCallback, "_on_step", interrupt)
    with pytest.raises(KeyboardInterrupt):
        train(_tiny(out, timesteps=6400))
    monkeypatch.setattr(callbacks.FlockMetricsCallback, "_on_step", original)
    record = json.loads((out / "run.json").read_text())
    saved = read_snapshot(out / "policy.npz").timesteps
    assert record["status"] == "interrupted" and record["timesteps"] == saved >= 3000
    assert max(_steps(out)) <= saved                        # the log is never ahead of the model
    first = _steps(out)
    # resume continues from the newest snapshot; the log is appended, the steps are true
    train(_tiny(out, timesteps=6400, resume=True))
    record = json.loads((out / "run.json").read_text())
    assert record["status"] == "complete" and record["segments"][-1]["from"] == saved
    assert record["timesteps"] == read_snapshot(out / "policy.npz").timesteps >= 6400
    steps = _steps(out)
    assert steps[:len(first)] == first and len(steps) > len(first) and steps == sorted(set(steps))


def test_resume_starts_from_the_newest_checkpoint_and_drops_the_log_beyond_it(tmp_path):
    out = train(_tiny(tmp_path / "run"))
    newest = read_snapshot(out / "policy.npz")
    # as after a hard kill: a newer checkpoint than policy.npz, and log rows beyond it
    snap = read_snapshot(out / "policy.npz")
    write_snapshot(out / "checkpoints" / "policy_3840_steps.npz", timesteps=3840, **snap.groups)
    with open(out / "progress.csv") as f:
        rows = list(csv.reader(f))
    col = rows[0].index("time/total_timesteps")
    ahead = list(rows[-1])
    ahead[col] = "9999"
    with open(out / "progress.csv", "a", newline="") as f:
        csv.writer(f).writerow(ahead)
        f.write("3,4")                                      # and a torn last line
    assert newest.timesteps < 3840
    train(_tiny(out, timesteps=5120, resume=True))
    record = json.loads((out / "run.json").read_text())
    assert record["segments"][-1]["from"] == 3840
    steps = _steps(out)
    assert 9999 not in steps and steps == sorted(set(steps)) and steps[-1] <= record["timesteps"]


def test_a_run_folder_is_refused_restarted_or_resumed_never_silently_mixed(tmp_path, capsys):
    out = tmp_path / "run"
    with pytest.raises(ValueError, match="nothing to resume"):
        train(_tiny(out, resume=True))
    train(_tiny(out))
    (out / "notes.txt").write_text("mine")
    with pytest.raises(ValueError, match="already holds a run .*--resume continues it, --force"):
        train(_tiny(out))
    with pytest.raises(ValueError, match="seed 0 .got 5."):
        train(_tiny(out, resume=True, seed=5))
    with pytest.raises(ValueError, match="give one of them"):
        train(_tiny(out, resume=True, force=True))
    (out / "checkpoints" / "policy_999999_steps.npz").write_bytes(b"old")
    train(_tiny(out, force=True, timesteps=1280))
    record = json.loads((out / "run.json").read_text())
    assert len(record["segments"]) == 1 and (out / "notes.txt").read_text() == "mine"
    assert not (out / "checkpoints" / "policy_999999_steps.npz").exists()
    assert len(list(out.glob("events.out.tfevents.*"))) == 1
    assert main(["train", "--timesteps", "1280", "--out", str(out)]) == 2
    assert "already holds a run" in capsys.readouterr().err
    only_zip = tmp_path / "zip"
    only_zip.mkdir()
    shutil.copy(out / "run.json", only_zip / "run.json")
    (only_zip / "model.zip").write_bytes(b"x")
    with pytest.raises(ValueError, match="flockenv convert"):
        train(_tiny(only_zip, resume=True))
    assert main(["train", "--out", str(out / "run.json")]) == 2
    assert "is a file" in capsys.readouterr().err


def test_train_names_only_the_files_it_wrote(tmp_path, capsys):
    out = tmp_path / "short"
    assert main(["train", "--timesteps", "640", "--num-envs", "1", "--set", "max_seconds=60",
                 "--out", str(out)]) == 0
    said = capsys.readouterr().out
    assert not (out / "curve.png").exists()
    assert "curve.png not drawn" in said and "wrote policy.npz, run.json, progress.csv" in said
