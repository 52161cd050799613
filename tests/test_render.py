"""Rendering: frames of the true state, the human window, animations and traces."""

import csv
import importlib.util
import sys
import warnings

import numpy as np
import pytest
from PIL import Image
from pettingzoo.test import render_test

import flockenv
from flockenv import render
from flockenv.app.cli import main
from flockenv.render import COLORS, AnimationWriter

QUIET = dict(noise_sigma=0.0, gps_sigma=0.0, gps_vel_sigma=0.0)


def make(scenario="flocking", render_mode="rgb_array", **kw):
    kw.setdefault("max_seconds", 4.0)
    return flockenv.parallel_env(scenario, render_mode=render_mode, **kw)


def placed(positions, velocities=None, **kw):
    """An env of len(positions) copters reset at known positions, noise off, and its frame."""
    positions = np.asarray(positions, float)
    velocities = np.zeros_like(positions) if velocities is None else np.asarray(velocities, float)
    env = make(n_agents=len(positions), **QUIET, **kw)
    env.reset(seed=0, options={"positions": positions, "velocities": velocities})
    return env, env.render()


def color_at(env, frame, point):
    """The colour of the pixel where the world ``point`` is drawn (the documented mapping)."""
    col, row = env.renderer.world_to_pixel(np.asarray(point, float))
    return tuple(int(c) for c in frame[int(row), int(col)])


def test_a_task_s_entities_are_drawn():
    # the moving obstacle as the arena's obstacles are, the predator as a ring of its colour
    env = make("moving-obstacle", **QUIET)
    env.reset(seed=0)
    env.core.task_state["position"][0] = [-60.0, 60.0]
    frame = env.render()
    assert color_at(env, frame, [-60.0, 60.0]) == COLORS["obstacle"]
    assert color_at(env, frame, [-60.0, 60.0 - 12.0]) == COLORS["free"]
    env = make("predator", **QUIET)
    env.reset(seed=0)
    where = env.core.task_state["position"][0]
    assert color_at(env, env.render(), where) == COLORS["threat"]


def test_frame_shape_and_dtype():
    env = make()
    env.reset(seed=0)
    frame = env.render()
    assert frame.shape == (480, 480, 3) and frame.dtype == np.uint8


@pytest.mark.parametrize("scenario", ["ring-arena", "tracking", "fig5"])
def test_other_scenarios_render(scenario):
    env = make(scenario)
    env.reset(seed=0)
    env.step({a: env.action_space(a).sample() for a in env.agents})
    assert env.render().shape == (480, 480, 3)


@pytest.mark.parametrize("dim", [1, 3])
def test_other_dimensions_render_top_down(dim):
    env = make(dim=dim)
    env.reset(seed=0)
    assert env.render().shape == (480, 480, 3)


def test_frame_changes_when_the_flock_moves():
    env = make()
    env.reset(seed=0)
    before = env.render().copy()
    for _ in range(5):
        env.step({a: np.array([1.0, 0.0]) for a in env.agents})
    assert np.any(env.render() != before)


def test_world_to_pixel_is_the_documented_mapping():
    env, frame = placed([[0.0, 0.0]])
    r = env.renderer
    x0, y0, x1, y1 = r.bounds
    assert r.bounds == pytest.approx((-114.0, -114.0, 114.0, 114.0))  # 200 m square + margin
    np.testing.assert_allclose(r.world_to_pixel([x0, y1]), [0.0, 0.0])
    np.testing.assert_allclose(r.world_to_pixel([x1, y0]), [frame.shape[1], frame.shape[0]])
    assert r.scale == pytest.approx(frame.shape[1] / (x1 - x0))


def test_drones_are_drawn_where_they_are():
    pos = [[-50.0, 30.0], [40.0, -60.0]]          # 127 m apart: no link
    env, frame = placed(pos, velocities=[[1.0, 0.0], [0.0, 1.0]])
    for p in pos:
        assert color_at(env, frame, p) == COLORS["drone"]
        assert color_at(env, frame, np.add(p, [-8.0, -8.0])) == COLORS["free"]
    for p in ([0.0, 0.0], [-5.0, -15.0], [70.0, 70.0], [-80.0, -80.0]):
        assert color_at(env, frame, p) == COLORS["free"]
    assert color_at(env, frame, [-108.0, 0.0]) == COLORS["outside"]   # beyond the west wall


def test_links_can_be_toggled():
    env, frame = placed([[-10.0, 0.0], [10.0, 0.0]])   # 20 m apart, within comm_range
    assert color_at(env, frame, [0.0, 0.0]) == COLORS["link"]
    env.render_links = False
    assert color_at(env, env.render(), [0.0, 0.0]) == COLORS["free"]


def test_collision_radius_drawn_when_too_close():
    env, frame = placed([[-1.0, 0.0], [1.0, 0.0]])     # 2 m < r_collision = 3 m
    assert (frame == COLORS["collision"]).all(-1).any()
    env, frame = placed([[-10.0, 0.0], [10.0, 0.0]])
    assert not (frame == COLORS["collision"]).all(-1).any()


def test_view_follows_a_flock_without_arena():
    env = make("tracking", n_agents=2, **QUIET)
    env.reset(seed=0, options={"positions": [[0.0, 0.0], [20.0, 0.0]], "velocities": np.zeros((2, 2))})
    env.render()
    env.step({a: np.zeros(2) for a in env.agents})
    env.core.state.pos[0, :, 0] += 400.0                # far out of the first view
    frame = env.render()
    for p in env.core.state.pos[0]:
        assert color_at(env, frame, p) == COLORS["drone"]


def test_render_without_mode_warns_and_returns_none():
    env = make(render_mode=None)
    env.reset(seed=0)
    with pytest.warns(UserWarning, match="render_mode"):
        assert env.render() is None


def test_render_before_reset_raises():
    with pytest.raises(RuntimeError, match="reset"):
        make().render()


@pytest.mark.parametrize("mode", ["ansi", "rgb", "RGB_ARRAY"])
def test_invalid_render_mode_raises(mode):
    with pytest.raises(ValueError, match="render_mode") as err:
        make(render_mode=mode)
    assert mode in str(err.value)


def headless(monkeypatch):
    """This process as on a Linux server: no X11 or Wayland display."""
    monkeypatch.setattr(sys, "platform", "linux")
    monkeypatch.delenv("DISPLAY", raising=False)
    monkeypatch.delenv("WAYLAND_DISPLAY", raising=False)


def test_human_without_display_warns_once_how_to_get_the_frames(monkeypatch):
    headless(monkeypatch)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        env = make(render_mode="human")
        env.reset(seed=0)
        assert env.render() is None and env.render() is None
        env.close()
    assert len(caught) == 1 and caught[0].category is UserWarning
    message = str(caught[0].message)
    for words in ("cannot open a window", "no display", "render_mode='rgb_array'",
                  "flockenv simulate --gif"):
        assert words in message
    assert env._window.toolkit is None


def test_human_without_a_toolkit_warns_and_runs(monkeypatch):
    import matplotlib
    import matplotlib.pyplot as plt

    monkeypatch.setenv("DISPLAY", ":0")
    find_spec = importlib.util.find_spec
    monkeypatch.setattr(importlib.util, "find_spec",
                        lambda name, *a: None if name == "pygame" else find_spec(name, *a))
    monkeypatch.setattr(matplotlib, "get_backend", lambda: "agg")

    def no_backend(name):
        raise ImportError(f"no {name}")

    monkeypatch.setattr(plt, "switch_backend", no_backend)
    with pytest.warns(UserWarning, match="pip install pygame"):
        env = make(render_mode="human")
    env.reset(seed=0)
    assert env.render() is None


def test_pettingzoo_render_test_without_a_display(monkeypatch):
    headless(monkeypatch)
    with pytest.warns(UserWarning, match="cannot open a window"):
        render_test(lambda render_mode=None: flockenv.env(render_mode=render_mode,
                                                          max_seconds=4.0))


class FakeWindow:
    """Stands in for the window, to see what it is given."""

    def __init__(self, title, fps):
        self.frames, self.closed = [], False

    def show(self, frame):
        self.frames.append(frame)

    def close(self):
        self.closed = True


def test_human_mode_shows_frames_and_closes(monkeypatch):
    monkeypatch.setattr(render, "HumanWindow", FakeWindow)
    env = make(render_mode="human")
    env.reset(seed=0)
    assert env.render() is None
    assert env._window.frames[0].shape == (480, 480, 3)
    env.close()
    assert env._window.closed


def test_gif_has_every_frame(tmp_path):
    env = make()
    env.reset(seed=0)
    path = tmp_path / "a.gif"
    with AnimationWriter(path, fps=10) as gif:
        for _ in range(4):
            gif.append(env.render())
            env.step({a: np.array([1.0, 0.0]) for a in env.agents})
    with Image.open(path) as im:
        assert im.n_frames == 4 and im.info["duration"] == 100


def test_mp4_needs_an_encoder(tmp_path):
    if importlib.util.find_spec("imageio_ffmpeg") is None:
        with pytest.raises(ValueError, match="imageio-ffmpeg"):
            AnimationWriter(tmp_path / "a.mp4", fps=10)
    else:
        env = make()
        env.reset(seed=0)
        with AnimationWriter(tmp_path / "a.mp4", fps=10) as mp4:
            mp4.append(env.render())
        assert (tmp_path / "a.mp4").stat().st_size > 0


def test_animation_suffix_checked(tmp_path):
    with pytest.raises(ValueError, match=".gif or .mp4"):
        AnimationWriter(tmp_path / "a.avi", fps=10)


def test_cli_simulate_writes_gif_and_trace(tmp_path, capsys):
    import imageio.v3 as iio

    gif, trace = tmp_path / "f.gif", tmp_path / "f.csv"
    rc = main(["simulate", "--policy", "zero", "--seconds", "2", "--every", "3", "--seed", "1",
               "--set", "n_agents=4", "--size", "160", "--gif", str(gif), "--trace", str(trace)])
    assert rc == 0
    frames = iio.imread(gif, index=None)
    assert frames.shape == (10 // 3 + 1, 160, 160, 3)       # steps 0, 3, 6, 9 of 10
    with open(trace, newline="") as f:
        rows = list(csv.DictReader(f))
    assert list(rows[0]) == ["time", "agent", "x", "y", "vx", "vy",
                             "gps_x", "gps_y", "gps_vx", "gps_vy"]
    assert len(rows) == (10 + 1) * 4
    assert rows[-1]["agent"] == "drone_3" and float(rows[-1]["time"]) == pytest.approx(2.0)
    env = flockenv.parallel_env(n_agents=4)                 # the trace starts where seed 1 starts
    env.reset(seed=1)
    np.testing.assert_allclose(float(rows[0]["x"]), env.core.state.pos[0, 0, 0], atol=1e-4)


def test_cli_simulate_errors(tmp_path, capsys):
    assert main(["simulate", "--seconds", "1"]) == 2
    assert "--gif" in capsys.readouterr().err
    assert main(["simulate", "--every", "0", "--gif", str(tmp_path / "a.gif")]) == 2
    assert "--every" in capsys.readouterr().err
    assert main(["simulate", "--policy", "nonsense", "--trace", str(tmp_path / "a.csv")]) == 2
