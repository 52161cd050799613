"""Outputs that neither a kill nor a neighbour can corrupt: a run's files appear together
or not at all, one run at a time writes a folder, files that others wrote meanwhile are
kept without --force, and what a killed run left is cleared by the next one."""

from __future__ import annotations

import json
import os
import pickle
import shutil
import subprocess
import sys
import textwrap
from pathlib import Path

import pytest

from flockenv.app.cli import main

ROOT = Path(__file__).resolve().parents[1]
OUTPUTS = ("results.json", "scorecard.md", "scorecard.png", "profile.png")


def _run_killed(script: str, *argv) -> subprocess.CompletedProcess:
    """Run ``script`` (which kills itself with SIGKILL at a point it chooses) in a fresh
    interpreter; it must end by that signal."""
    r = subprocess.run([sys.executable, "-c", textwrap.dedent(script), *map(str, argv)],
                       capture_output=True, text=True, cwd=ROOT,
                       env={**os.environ, "NUMBA_NUM_THREADS": "1", "OMP_NUM_THREADS": "1"})
    assert r.returncode == -9, r.stderr
    return r


# ------------------------------------------------------------------ benchmark
@pytest.fixture(scope="module")
def doc():
    """A small benchmark's results document (flown once for the tests here)."""
    pytest.importorskip("rliable")
    from flockenv.benchmark.run import run_benchmark

    return run_benchmark(["zero"], conditions="nominal", seeds=2, seconds=1.0, progress=False)


def _quick_profile(doc, path):
    """A stand-in for the performance profile, whose bootstrap takes seconds."""
    from flockenv.provenance import write_text

    write_text(path, "profile")


@pytest.fixture
def flown(doc, monkeypatch):
    """``flockenv benchmark`` flies nothing: it returns ``doc``, after calling the hooks
    appended to the list returned here (what happens while the run is working)."""
    import flockenv.benchmark.figure as figure
    import flockenv.benchmark.run as run

    monkeypatch.setattr(figure, "profile_figure", _quick_profile)
    hooks = []

    def fake(*args, **kwargs):
        for hook in hooks:
            hook()
        return doc

    monkeypatch.setattr(run, "run_benchmark", fake)
    return hooks


def _bench(out, *extra) -> list:
    return ["benchmark", "zero", "--conditions", "nominal", "--out", str(out), *extra]


KILL_IN_FIGURES = """
    import os, pickle, signal, sys
    import flockenv.benchmark.figure as figure
    import flockenv.benchmark.run as run
    from flockenv.app.cli import main

    with open(sys.argv[1], "rb") as f:
        doc = pickle.load(f)
    run.run_benchmark = lambda *a, **k: doc
    def killed(*a, **k):   # the last figure: the other outputs are written by now
        os.kill(os.getpid(), signal.SIGKILL)
    figure.profile_figure = killed
    main(sys.argv[2:])
"""

KILL_AT_FIRST_RENAME = """
    import os, pickle, signal, sys
    from pathlib import Path
    import flockenv.benchmark.figure as figure
    import flockenv.benchmark.run as run
    from flockenv.app.cli import main
    from flockenv.provenance import write_text

    with open(sys.argv[1], "rb") as f:
        doc = pickle.load(f)
    run.run_benchmark = lambda *a, **k: doc
    figure.profile_figure = lambda doc, path: write_text(path, "profile")
    out, rename = Path(sys.argv[-1]).resolve(), os.replace
    def replace(src, dst):   # killed right after the first output file lands in out
        rename(src, dst)
        if Path(dst).resolve().parent == out and not Path(dst).name.startswith("."):
            os.kill(os.getpid(), signal.SIGKILL)
    os.replace = replace
    main(sys.argv[2:])
"""


def test_a_benchmark_killed_while_writing_leaves_no_outputs_and_the_next_run_is_clean(
        doc, flown, tmp_path, capsys):
    saved = tmp_path / "doc.pkl"
    saved.write_bytes(pickle.dumps(doc))
    out = tmp_path / "out"
    _run_killed(KILL_IN_FIGURES, saved, *_bench(out))
    assert [n for n in OUTPUTS if (out / n).exists()] == []
    # the rerun is not refused, and clears what the killed run left
    assert main(_bench(out)) == 0
    assert sorted(os.listdir(out)) == sorted(OUTPUTS)


def test_a_benchmark_killed_between_its_renames_is_completed_by_the_next_run(
        doc, flown, tmp_path, capsys):
    saved = tmp_path / "doc.pkl"
    saved.write_bytes(pickle.dumps(doc))
    out = tmp_path / "out"
    _run_killed(KILL_AT_FIRST_RENAME, saved, *_bench(out))
    assert main(_bench(out)) == 2          # the killed run was complete: its files are there
    assert "already holds results.json, scorecard.md, scorecard.png, profile.png" in \
        capsys.readouterr().err
    assert sorted(os.listdir(out)) == sorted(OUTPUTS)
    assert json.loads((out / "results.json").read_text())["law"] == doc["law"]


def test_a_second_benchmark_into_the_same_folder_is_refused_naming_the_first(
        flown, tmp_path, capsys):
    out = tmp_path / "out"
    second = []

    def meanwhile():
        if not second:   # once: the second run's own flight would call this again
            second.append(None)
            second[0] = main(_bench(out))

    flown.append(meanwhile)
    assert main(_bench(out)) == 0
    err = capsys.readouterr().err
    assert second == [2]
    assert f"--out {out} is being written by another flockenv run (pid {os.getpid()})" in err
    assert sorted(os.listdir(out)) == sorted(OUTPUTS)


def test_the_scorecard_printed_is_the_runs_own_whatever_the_folder_holds(
        doc, flown, tmp_path, monkeypatch, capsys):
    from flockenv.benchmark import report

    out = tmp_path / "out"
    original = report.write_outputs

    def neighbour(doc, folder, command=None):   # someone writes out/scorecard.md meanwhile
        written = original(doc, folder, command)
        out.mkdir(exist_ok=True)
        (out / "scorecard.md").write_text("# Scorecard: someone else's run\n")
        return written

    monkeypatch.setattr(report, "write_outputs", neighbour)
    assert main(_bench(out, "--force")) == 0
    printed = capsys.readouterr().out
    assert "someone else's" not in printed
    assert printed.startswith(report.scorecard(doc).split("\n## Scores")[0].rstrip())
    assert (out / "scorecard.md").read_text() == report.scorecard(doc)


def test_files_written_into_the_folder_during_the_run_are_kept_without_force(
        flown, tmp_path, capsys):
    out = tmp_path / "out"
    out.mkdir()
    flown.append(lambda: (out / "results.json").write_text("theirs"))
    assert main(_bench(out)) == 2
    err = capsys.readouterr().err
    assert "holds results.json, written there while this run was working" in err
    assert (out / "results.json").read_text() == "theirs"
    assert os.listdir(out) == ["results.json"]


# ------------------------------------------------------------------ failed validation
def test_a_command_refused_before_its_work_leaves_no_folder(tmp_path, capsys):
    fresh = tmp_path / "a" / "b"
    assert main(["benchmark", "random", "--suite", "v9", "--out", str(fresh)]) == 2
    assert "--suite must be one of" in capsys.readouterr().err
    assert main(["train", "--resume", "--out", str(fresh)]) == 2
    assert "nothing to resume" in capsys.readouterr().err
    assert main(["convert", str(tmp_path / "no-run"), "--trust-pickles", "--out", str(fresh)]) == 2
    assert "run.json is missing" in capsys.readouterr().err
    assert os.listdir(tmp_path) == []


# ------------------------------------------------------------------ simulate
KILL_IN_TRACE = """
    import os, signal, sys
    import flockenv.render as render
    from flockenv.app.cli import main

    add = render.TraceWriter.add
    def killed(self, b=0):   # some rows into the trace
        add(self, b)
        if self.rows > 50:
            os.kill(os.getpid(), signal.SIGKILL)
    render.TraceWriter.add = killed
    main(sys.argv[1:])
"""


def test_what_a_killed_simulate_left_is_removed_by_the_next_run(tmp_path, capsys):
    _run_killed(KILL_IN_TRACE, "simulate", "--seconds", "2", "--trace", tmp_path / "t.csv")
    assert not (tmp_path / "t.csv").exists()
    assert main(["simulate", "--seconds", "0.4", "--trace", str(tmp_path / "u.csv")]) == 0
    assert os.listdir(tmp_path) == ["u.csv"]


TERMINATE_IN_TRACE = """
    import os, signal, sys
    import flockenv.render as render
    from flockenv.app.cli import main

    add = render.TraceWriter.add
    def terminated(self, b=0):   # some rows into the trace, as `kill` or `timeout` would
        add(self, b)
        if self.rows > 50:
            os.kill(os.getpid(), signal.SIGTERM)
    render.TraceWriter.add = terminated
    sys.exit(main(sys.argv[1:]))
"""


def test_a_terminated_command_cleans_up_at_once_and_says_so(tmp_path):
    """SIGTERM ends a command as Ctrl-C does: its temporary files are removed on the way
    out (no later run needed), one line says why, and the status is 128 + 15."""
    r = subprocess.run([sys.executable, "-c", textwrap.dedent(TERMINATE_IN_TRACE), "simulate",
                        "--seconds", "2", "--trace", str(tmp_path / "t.csv")],
                       capture_output=True, text=True, cwd=ROOT,
                       env={**os.environ, "NUMBA_NUM_THREADS": "1", "OMP_NUM_THREADS": "1"})
    assert r.returncode == 143, r.stderr
    assert r.stderr.strip().endswith("flockenv: terminated")
    assert os.listdir(tmp_path) == []


def test_a_trace_written_there_during_the_run_is_kept_without_force(tmp_path, monkeypatch,
                                                                     capsys):
    import flockenv.render as render

    trace = tmp_path / "t.csv"
    add = render.TraceWriter.add

    def neighbour(self, b=0):
        add(self, b)
        trace.write_text("theirs")

    monkeypatch.setattr(render.TraceWriter, "add", neighbour)
    assert main(["simulate", "--seconds", "0.4", "--trace", str(trace)]) == 2
    assert "t.csv appeared while this run was writing it" in capsys.readouterr().err
    assert trace.read_text() == "theirs" and os.listdir(tmp_path) == ["t.csv"]
    assert main(["simulate", "--seconds", "0.4", "--trace", str(trace), "--force"]) == 0
    assert trace.read_text().startswith("time,agent,")


# ------------------------------------------------------------------ training and convert
def _tiny(out, **kw):
    from flockenv.training.train import TrainArgs

    args = dict(timesteps=1280, num_envs=2, n_steps=64, batch_size=640, n_epochs=1, out=str(out),
                overrides={"max_seconds": 10.0}, progress=False, checkpoint_every=1280)
    return TrainArgs(**{**args, **kw})


def test_a_second_training_into_the_same_folder_is_refused_naming_the_first(tmp_path,
                                                                           monkeypatch):
    pytest.importorskip("stable_baselines3")
    from flockenv.training import callbacks
    from flockenv.training.train import train

    out = tmp_path / "run"
    step, second = callbacks.FlockMetricsCallback._on_step, []

    def meanwhile(self):
        if not second:   # once: the second run's own steps would call this again
            second.append(None)
            try:
                second[0] = train(_tiny(out, force=True))
            except ValueError as e:
                second[0] = str(e)
        return step(self)

    monkeypatch.setattr(callbacks.FlockMetricsCallback, "_on_step", meanwhile)
    train(_tiny(out))
    assert second == [f"--out {out} is being written by another flockenv run "
                      f"(pid {os.getpid()}): wait for it to end, or choose another folder"]
    assert not (out / ".flockenv.lock").exists()


def test_convert_into_a_folder_that_holds_a_run_is_refused_without_force(tmp_path, capsys):
    pytest.importorskip("stable_baselines3")
    from stable_baselines3 import PPO

    import flockenv
    from flockenv.training.policy import PRETRAINED
    from flockenv.vector import FlockVecEnv

    run = tmp_path / "run"
    shutil.copytree(PRETRAINED.parent / "shortcut-ppo-flocking", run)
    (run / "policy.npz").unlink()
    (run / "progress.csv").write_text("time/total_timesteps\n1\n")
    PPO("MlpPolicy", FlockVecEnv(flockenv.make_config("flocking"), 1), n_steps=16,
        batch_size=16, device="cpu").save(run / "model.zip")
    other = tmp_path / "other"
    other.mkdir()
    (other / "run.json").write_text("mine")
    (other / "progress.csv").write_text("mine")
    convert = ["convert", str(run), "--trust-pickles", "--out", str(other)]
    assert main(convert) == 2
    assert f"--out {other} already holds run.json, progress.csv" in capsys.readouterr().err
    assert (other / "run.json").read_text() == (other / "progress.csv").read_text() == "mine"
    assert sorted(os.listdir(other)) == ["progress.csv", "run.json"]
    assert main(convert + ["--force"]) == 0
    assert sorted(os.listdir(other)) == ["curve.png", "policy.npz", "progress.csv", "run.json"]
    assert json.loads((other / "run.json").read_text())["policy"]


def test_the_lock_is_the_folders_alone_and_released_at_the_end(tmp_path):
    from flockenv.provenance import locked_folder

    with locked_folder(tmp_path / "a"):
        with pytest.raises(ValueError, match="being written by another flockenv run"):
            with locked_folder(tmp_path / "a"):
                pass
        with locked_folder(tmp_path / "b"):
            pass
    with locked_folder(tmp_path / "a"):
        pass
    assert sorted(os.listdir(tmp_path)) == ["a", "b"] and not os.listdir(tmp_path / "a")


KILL_AFTER_A_CHECKPOINT = """
    import os, signal, sys
    import flockenv.training.runfolder as runfolder
    from flockenv.training.train import TrainArgs, train

    write = runfolder.write_snapshot
    def killed(path, **kw):   # the first checkpoint is written: the run is killed there
        write(path, **kw)
        if os.path.basename(os.path.dirname(path)) == "checkpoints":
            os.kill(os.getpid(), signal.SIGKILL)
    runfolder.write_snapshot = killed
    train(TrainArgs(timesteps=2560, num_envs=2, n_steps=64, batch_size=640, n_epochs=1,
                    out=sys.argv[1], overrides={"max_seconds": 10.0}, progress=False,
                    checkpoint_every=1280))
"""


def test_a_training_killed_hard_resumes_from_its_checkpoint(tmp_path):
    pytest.importorskip("stable_baselines3")
    from flockenv.training.train import train

    out = tmp_path / "run"
    _run_killed(KILL_AFTER_A_CHECKPOINT, out)
    assert (out / ".flockenv.lock").exists()    # a killed run's lock file; its lock is gone
    train(_tiny(out, timesteps=2560, resume=True))
    record = json.loads((out / "run.json").read_text())
    assert record["status"] == "complete" and record["segments"][-1]["from"] == 1280
    assert not [n for n in os.listdir(out) if n.startswith(".")]
    assert not [n for n in os.listdir(out / "checkpoints") if n.startswith(".")]


def test_main_leaves_the_callers_sigterm_as_it_was(capsys):
    """Called from a program, main turns SIGTERM into its clean exit only while it runs,
    and only where the program left SIGTERM's default (a handler of its own is kept)."""
    import signal

    before = signal.getsignal(signal.SIGTERM)

    def own(signum, frame):
        pass

    try:
        for handler in (signal.SIG_DFL, own):
            signal.signal(signal.SIGTERM, handler)
            assert main(["scenarios"]) == 0
            assert signal.getsignal(signal.SIGTERM) is handler
    finally:
        signal.signal(signal.SIGTERM, before)
