"""The command line never surprises: outputs are checked before any work, files appear
whole or not at all, bad input is one line and exit status 2, help and README agree."""

import json
import os
import re
import subprocess
import sys
from pathlib import Path

import pytest

from flockenv.app import cli, reproduce as rp
from flockenv.app.cli import main

README = Path(__file__).resolve().parents[1] / "README.md"


@pytest.fixture
def no_work(monkeypatch):
    """Any simulation started by a command fails the test: checks must come first."""
    def work(*a, **k):
        raise AssertionError("the work started before the outputs were checked")

    import flockenv.evaluation.compare as ev
    import flockenv.training.policy as pol

    for module, name in ((ev, "compare"), (ev, "sweep"), (pol, "load_policy"), (rp, "reproduce")):
        monkeypatch.setattr(module, name, work)


def _fails(argv, capsys, match):
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and err.startswith("flockenv: error: "), err
    assert re.search(match, err), err


OUTPUTS = [  # (command, option) for every file output of the command line
    (["compare", "zero", "--episodes", "1"], "--json"),
    (["compare", "zero", "--episodes", "1"], "--plot"),
    (["evaluate", "zero", "--episodes", "1"], "--json"),
    (["sweep", "zero", "--param", "comm_delay=0", "--episodes", "1"], "--json"),
    (["sweep", "zero", "--param", "comm_delay=0", "--episodes", "1"], "--plot"),
    (["simulate", "--seconds", "1"], "--gif"),
    (["simulate", "--seconds", "1"], "--mp4"),
    (["simulate", "--seconds", "1"], "--trace"),
]


@pytest.mark.parametrize("argv,option", OUTPUTS)
def test_every_file_output_is_checked_before_the_work(argv, option, tmp_path, capsys, no_work):
    suffix = {"--gif": ".gif", "--mp4": ".mp4", "--plot": ".png"}.get(option, ".json")
    existing = tmp_path / f"old{suffix}"
    existing.write_text("keep me")
    _fails([*argv, option, str(existing)], capsys, r"exists \(use --force to overwrite\)")
    assert existing.read_text() == "keep me"
    _fails([*argv, option, str(tmp_path)], capsys, "is a folder")
    _fails([*argv, option, str(existing / f"x{suffix}")], capsys, "is a file, not a folder")
    _fails([*argv, option, str(tmp_path / "no" / "such" / f"x{suffix}")], capsys,
           "the folder .* does not exist")
    _fails([*argv, option, f"/proc/flock{suffix}"], capsys, "cannot write in /proc")
    with pytest.raises(AssertionError, match="the work started"):       # --force lets it run
        main([*argv, option, str(existing), "--force"])


def test_reproduce_out_is_checked_before_the_work(tmp_path, capsys, no_work):
    (tmp_path / "file").write_text("")
    _fails(["reproduce", "fig7", "--out", str(tmp_path / "file")], capsys, "is a file, not a folder")
    _fails(["reproduce", "fig7", "--out", str(tmp_path / "file" / "x")], capsys, "is a file")
    (tmp_path / "done").mkdir()
    (tmp_path / "done" / "results.json").write_text("{}")
    _fails(["reproduce", "fig7", "--out", str(tmp_path / "done")], capsys,
           r"already holds results.json \(use --force")
    _fails(["reproduce", "fig9", "--out", str(tmp_path / "new")], capsys, "unknown experiment")
    _fails(["reproduce", "--seeds", "0", "--out", str(tmp_path / "new")], capsys, "--seeds must be")
    _fails(["simulate", "--gif", str(tmp_path / "a.gif"), "--trace", str(tmp_path / "a.gif")],
           capsys, "name the same file")
    _fails(["simulate", "--gif", str(tmp_path / "a.png")], capsys, r"must end in \.gif")


@pytest.mark.parametrize("setting", ["faults=5", "obstacle_polygons=5", "n_agents=ten", "dim"])
def test_bad_settings_are_one_line_errors(setting, capsys):
    _fails(["evaluate", "zero", "--episodes", "1", "--set", setting], capsys, "error: ")
    _fails(["config", "--set", setting], capsys, "error: ")


def test_a_file_written_by_the_cli_appears_whole(tmp_path):
    from flockenv.provenance import atomic_write

    target = tmp_path / "doc.json"
    target.write_text("old")
    with pytest.raises(KeyboardInterrupt):
        with atomic_write(target) as f:
            f.write("half of a new")
            raise KeyboardInterrupt
    assert target.read_text() == "old" and os.listdir(tmp_path) == ["doc.json"]
    assert main(["evaluate", "zero", "--episodes", "1", "--set", "max_seconds=1",
                 "--json", str(target), "--force"]) == 0
    assert json.loads(target.read_text())["results"][0]["policy"] == "zero"
    assert sorted(os.listdir(tmp_path)) == ["doc.json"]


def test_simulate_writes_its_files_only_when_the_flight_is_complete(tmp_path, monkeypatch):
    import flockenv.flock_env as fe

    gif, trace = tmp_path / "a.gif", tmp_path / "a.csv"
    steps = {"n": 0}
    original = fe.FlockEnv.step if hasattr(fe, "FlockEnv") else None

    def step(self, actions):
        steps["n"] += 1
        if steps["n"] == 3:
            raise KeyboardInterrupt
        return original(self, actions)

    monkeypatch.setattr(fe.FlockEnv, "step", step)
    assert main(["simulate", "--seconds", "2", "--gif", str(gif), "--trace", str(trace)]) == 130
    assert os.listdir(tmp_path) == []                           # nothing half-written
    monkeypatch.setattr(fe.FlockEnv, "step", original)
    assert main(["simulate", "--seconds", "1", "--gif", str(gif), "--trace", str(trace)]) == 0
    assert gif.read_bytes()[:3] == b"GIF" and trace.read_text().startswith("time,agent")
    assert sorted(os.listdir(tmp_path)) == ["a.csv", "a.gif"]


def test_an_interrupted_reproduction_leaves_the_folder_as_it_was(tmp_path, monkeypatch):
    out = tmp_path / "rep"
    rp.reproduce(["fig7"], quick=True, seeds=1, out=out, show_progress=False)
    before = {p.name: p.read_bytes() for p in out.iterdir()}
    assert set(before) == {"fig7.png", "results.json", "results.md"}

    def analysis(runs, out_dir):                        # draws its figure, then is interrupted
        (out_dir / "fig7.png").write_bytes(b"new")
        raise KeyboardInterrupt

    monkeypatch.setitem(rp.EXPERIMENTS, "fig7", (rp.plan_fig7, analysis))
    with pytest.raises(KeyboardInterrupt):
        rp.reproduce(["fig7"], quick=True, seeds=1, out=out, show_progress=False)
    assert {p.name: p.read_bytes() for p in out.iterdir()} == before    # no staging left either
    # stopped while publishing: the folder is marked
    monkeypatch.setitem(rp.EXPERIMENTS, "fig7", (rp.plan_fig7, rp.analyse_fig7))

    def no_json(*a, **k):
        raise KeyboardInterrupt

    import flockenv.provenance as prov

    monkeypatch.setattr(prov, "write_json", no_json)
    with pytest.raises(KeyboardInterrupt):
        rp.reproduce(["fig7"], quick=True, seeds=1, out=out, show_progress=False)
    assert (out / rp.INCOMPLETE).exists()
    monkeypatch.undo()
    rp.reproduce(["fig7"], quick=True, seeds=1, out=out, show_progress=False)
    assert not (out / rp.INCOMPLETE).exists()


def test_scenarios_each_have_their_own_line(capsys):
    assert main(["scenarios"]) == 0
    lines = capsys.readouterr().out.splitlines()
    descriptions = [line.split(None, 1)[1] for line in lines]
    assert len(set(descriptions)) == len(descriptions)
    assert any(line.startswith("fig6-ring") and "ring" in line.split(None, 1)[1] for line in lines)


def test_help_and_readme_agree_and_help_needs_no_simulator():
    assert cli.EXPERIMENT_IDS == tuple(rp.EXPERIMENTS)
    quick = next(a for a in cli.build_parser()._subparsers._group_actions[0].choices["reproduce"]
                 ._actions if "--quick" in a.option_strings).help
    figure = re.search(r"about (\d+ s)", quick).group(1)
    readme = README.read_text()
    assert re.search(rf"flockenv reproduce all --quick\s+# about {figure}", readme)
    code = ("import sys; from flockenv.app.cli import build_parser; build_parser(); "
            "print(sorted(m for m in sys.modules if m.startswith(('numba', 'matplotlib', "
            "'torch', 'flockenv.sim'))))")
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert done.stdout.strip() == "[]"


def test_the_rllib_hint_is_for_wheel_users(tmp_path, monkeypatch):
    from flockenv.training.train import TrainArgs, train

    monkeypatch.setitem(sys.modules, "flockenv.training.rllib", None)
    with pytest.raises(ValueError, match=r'pip install "flockenv\[rllib\]"'):
        train(TrainArgs(algo="rllib-ppo", out=str(tmp_path / "r")))


def test_the_compile_notice_shows_only_when_the_cache_is_cold(monkeypatch, capsys):
    from flockenv import progress

    monkeypatch.setattr(progress, "simulator_compiled", lambda: False)
    assert main(["evaluate", "zero", "--episodes", "1", "--set", "max_seconds=1"]) == 0
    assert capsys.readouterr().err.count(progress.COMPILE_NOTICE) == 1
    monkeypatch.setattr(progress, "simulator_compiled", lambda: True)
    assert main(["evaluate", "zero", "--episodes", "1", "--set", "max_seconds=1"]) == 0
    assert progress.COMPILE_NOTICE not in capsys.readouterr().err


def test_cache_detection_reads_numbas_index(tmp_path):
    from flockenv import progress

    code = "from flockenv.progress import simulator_compiled; print(simulator_compiled())"
    cold = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True,
                          env={**os.environ, "NUMBA_CACHE_DIR": str(tmp_path)})
    assert cold.stdout.strip() == "False"
    import flockenv

    env = flockenv.parallel_env(max_seconds=1)                  # compiled (or loaded) here
    env.reset(seed=0)
    env.step({a: env.action_space(a).sample() * 0 for a in env.agents})
    assert progress.simulator_compiled()


def test_bars_show_no_time_left_before_steps_are_timed():
    from flockenv import progress

    import io

    out = io.StringIO()
    bar = progress.Bar(total=100, file=out, mininterval=0)
    bar.refresh()
    assert "timing the first steps" in out.getvalue() and "<" not in out.getvalue()
    bar.update(1)                                                 # the first step: compiling
    bar.refresh()
    assert out.getvalue().rstrip().endswith("timing the first steps]")
    bar.update(9)
    bar.refresh()
    assert re.search(r"<\d\d:\d\d", out.getvalue().split("\r")[-1])
    bar.close()


def _commands() -> dict:
    import argparse

    parser = cli.build_parser()
    return next(a for a in parser._actions if isinstance(a, argparse._SubParsersAction)).choices


def _option_help(command, action) -> str:
    """An option's entry in ``flockenv COMMAND --help``, its whitespace removed."""
    return "".join(command._get_formatter()._format_action(action).split())


@pytest.mark.parametrize("name", sorted(_commands()))
def test_every_option_has_help_that_shows_its_default(name):
    import argparse

    from flockenv.training.common import TrainArgs

    command = _commands()[name]
    for action in command._actions:
        if isinstance(action, argparse._HelpAction):
            continue
        label = f"flockenv {name} {'/'.join(action.option_strings) or action.dest}"
        assert action.help and action.help != argparse.SUPPRESS, f"{label} has no help"
        default = action.default
        if name == "train" and default is None and action.dest != "out":
            default = getattr(TrainArgs, action.dest, None)  # a recipe's value or TrainArgs'
        if default is None or default is False or default == []:
            continue
        shown = _option_help(command, action)
        assert re.search(r"default\W*" + re.escape("".join(str(default).split())), shown), \
            f"{label}: its help does not show its default {default!r}: {shown}"


@pytest.mark.parametrize("argv,option,value", [
    (["simulate", "--gif", "x.gif"], "--size", "0"),
    (["simulate", "--gif", "x.gif"], "--size", "100000"),
    (["evaluate", "zero"], "--episodes", "0"),
    (["compare", "zero"], "--episodes", "-3"),
    (["sweep", "zero", "--param", "comm_delay=0"], "--episodes", "1000000000"),
    (["reproduce", "fig3"], "--seeds", "0"),
    (["reproduce", "fig3"], "--seeds", "10000000"),
    (["benchmark", "zero"], "--seeds", "-1"),
    (["benchmark", "zero"], "--seeds", "100000000"),
])
def test_sizes_out_of_range_are_refused_before_the_work(argv, option, value, tmp_path, capsys,
                                                        no_work, monkeypatch):
    monkeypatch.chdir(tmp_path)
    low, high = cli.SIZE_LIMITS[option.lstrip("-")]
    _fails([*argv, option, value], capsys,
           rf"{option} must be from {low:,} to {high:,} \(got {int(value):,}\)")
    assert os.listdir(tmp_path) == []


def test_a_reader_that_stops_reading_ends_the_command_quietly():
    read, write = os.pipe()
    os.close(read)                  # the reader has gone before the first line is written
    try:
        done = subprocess.run([sys.executable, "-m", "flockenv", "config", "flocking"],
                              stdout=write, stderr=subprocess.PIPE, text=True, timeout=120)
    finally:
        os.close(write)
    assert (done.returncode, done.stderr) == (cli.SIGPIPE_STATUS, "")
    shell = subprocess.run(f"'{sys.executable}' -m flockenv scenarios | head -1", shell=True,
                           capture_output=True, text=True, timeout=120)
    assert shell.stdout.startswith("flocking") and shell.stderr == ""


def test_a_broken_pipe_that_is_not_stdout_is_an_error(monkeypatch, capsys):
    def broken(args):
        raise BrokenPipeError(32, "Broken pipe")    # e.g. a pipe to a worker process

    monkeypatch.setattr(cli, "_dispatch", broken)
    assert main(["scenarios"]) == 1
    assert capsys.readouterr().err == "flockenv: error: [Errno 32] Broken pipe\n"
