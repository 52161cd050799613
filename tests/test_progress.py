"""Progress says what it knows: a bar's time left leaves out the time numba spends
compiling, a training bar counts the steps that are trained, and the compile notice
names what is compiled."""

import io
import re

import pytest
import tqdm.std
from numba.core import event

from flockenv import progress


class Clock:
    """A clock for the bar and the compile clock alike: only ``advance`` moves it."""

    def __init__(self):
        self.t = 1000.0

    def __call__(self):
        return self.t

    def advance(self, seconds):
        self.t += seconds


def _shown(out: io.StringIO) -> str:
    return out.getvalue().split("\r")[-1]


def test_time_spent_compiling_is_left_out_of_the_time_left(monkeypatch):
    clock = Clock()
    monkeypatch.setattr(tqdm.std, "time", clock)
    monkeypatch.setattr(progress, "_now", clock, raising=False)
    out = io.StringIO()
    bar = progress.Bar(total=1000, file=out, mininterval=0)
    bar.update(1)                       # the first step: after the first loops compiled
    clock.advance(1.0)
    event.start_event("numba:compile")  # a later setting compiles loops of its own, 300 s
    clock.advance(150.0)
    event.start_event("numba:compile")  # ... a loop within the loop: counted once
    clock.advance(100.0)
    event.end_event("numba:compile")
    clock.advance(50.0)
    event.end_event("numba:compile")
    clock.advance(1.0)
    bar.update(9)                       # 9 steps in the 2 s that were not compiling
    bar.refresh()
    left = re.search(r"<(\d\d):(\d\d)", _shown(out))
    assert left, _shown(out)
    assert int(left[1]) * 60 + int(left[2]) == pytest.approx(990 / 4.5, abs=1), _shown(out)
    bar.close()


def test_no_time_left_is_shown_while_only_compiling_has_been_timed(monkeypatch):
    clock = Clock()
    monkeypatch.setattr(tqdm.std, "time", clock)
    monkeypatch.setattr(progress, "_now", clock, raising=False)
    out = io.StringIO()
    bar = progress.Bar(total=100, file=out, mininterval=0)
    bar.update(1)
    event.start_event("numba:compile")
    clock.advance(60.0)
    event.end_event("numba:compile")
    bar.update(1)                       # a step that was all compiling
    bar.refresh()
    assert _shown(out).rstrip().endswith("timing the first steps]"), _shown(out)
    bar.close()


def test_the_compile_notice_names_the_loops_and_the_work(monkeypatch):
    monkeypatch.setattr(progress, "simulator_compiled", lambda: False)
    out = io.StringIO()
    assert progress.compile_notice("reproduce", file=out)
    said = out.getvalue()
    assert said.startswith(progress.COMPILE_NOTICE) and "numba" in said and "flight" in said
    assert f"about {progress._about(progress.COMPILE_SECONDS['reproduce'])}" in said
    assert [progress._about(s) for s in (20, 55, 75, 100, 150)] == \
        ["20 s", "1 min", "1.5 min", "1.5 min", "2.5 min"]


def test_a_training_bar_counts_the_whole_rollouts_that_are_trained(tmp_path, capsys):
    import json

    from flockenv.training.train import TrainArgs, train

    args = TrainArgs(timesteps=100, num_envs=1, n_steps=16, batch_size=80, n_epochs=1,
                     out=str(tmp_path / "run"), overrides={"max_seconds": 2.0},
                     checkpoint_every=10_000)            # one rollout: 10 copters x 16 steps
    train(args)
    err = capsys.readouterr().err
    bars = [line for line in err.replace("\r", "\n").splitlines() if line.startswith("train")]
    assert bars and "160/160" in bars[-1], err
    assert "training 160 agent-steps, to 160 in all" in err and "rounded up" in err
    assert json.loads((tmp_path / "run" / "run.json").read_text())["timesteps"] == 160


def test_a_paced_bar_counts_whole_rounds_not_the_fast_part_of_one(monkeypatch):
    """PPO's iterations: a rollout's steps come fast, then the update takes longer with no
    step; the time left is that of whole iterations, and none is shown before one."""
    clock = Clock()
    monkeypatch.setattr(tqdm.std, "time", clock)
    monkeypatch.setattr(progress, "_now", clock, raising=False)
    out = io.StringIO()
    bar = progress.Bar(total=1000, file=out, mininterval=0)

    def left():
        bar.refresh()
        m = re.search(r"<(\d\d):(\d\d)", _shown(out))
        return None if m is None else int(m[1]) * 60 + int(m[2])

    bar.pace()                          # the first rollout starts
    for _ in range(10):
        clock.advance(0.1)
        bar.update(10)                  # 100 steps in 1 s
    assert left() is None and _shown(out).rstrip().endswith("timing the first steps]")
    clock.advance(4.0)                  # the update: 4 s, no step
    bar.pace()                          # the second rollout starts: one iteration timed
    assert left() == pytest.approx(900 / (100 / 5.0), abs=1)
    clock.advance(0.5)
    bar.update(50)                      # halfway through the second rollout's steps
    assert left() == pytest.approx(850 / 20.0, abs=1)   # still the whole iterations' rate
    bar.close()
