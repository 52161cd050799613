"""Seeing the flock: frames of one flock, a window, animations and trajectory traces.

:class:`Renderer` draws one flock of a :class:`~flockenv.engine.BatchedFlock` (its
true state, batch index ``b``) as an ``(H, W, 3)`` uint8 RGB array with Pillow's
``ImageDraw``, top-down (the first two coordinates; a 1-D flock is drawn on
``y = 0``).  Every interface draws through it: ``render_mode="rgb_array"`` and
``"human"`` of the PettingZoo env and ``flockenv simulate``.

What a frame shows
    the flight area (white) and what lies outside it (grey), walls (dark outline),
    obstacles (filled grey; a task's own moving obstacles too, and a pursuer such as
    the predator as a purple ring, :meth:`flockenv.task.spec.Task.draw`), the target's
    waypoint path (light blue) and the target
    (green cross-hair; for a leader target, the point the leader chases), communication
    links between copters within ``comm_range`` (light grey, toggle with ``links``),
    each copter (blue disk; a leader copter orange; a copter lost to a fault a grey
    cross) with its velocity arrow (to where it would be in ``arrow_seconds``), a red
    circle of radius ``r_collision`` around every copter closer than that to another,
    and a readout of time, Φ (eq. 10, true velocities of the copters still flying)
    and the collision events of the episode so far.

World to pixel
    The frame covers the world box :attr:`Renderer.bounds` ``(x_min, y_min, x_max,
    y_max)`` at :attr:`Renderer.scale` pixels per metre, the same on both axes, with
    ``y`` pointing up: a point ``(x, y)`` lies at column ``(x - x_min) * scale`` and
    row ``(y_max - y) * scale``, i.e. in pixel ``frame[int(row), int(col)]``
    (:meth:`Renderer.world_to_pixel`).  The box is the arena (a square's side, a
    circle's or ring's outer diameter) plus a margin of 6 % and 2 m on each side,
    widened to the frame's aspect ratio, and fixed.  Without an arena
    (``arena_shape="none"``) it is the bounding box of the target path, the target,
    the obstacles and the copters at the episode's first frame, plus the margin;
    when copters later leave it the view pans (without zooming) just enough to
    keep them all in sight, or centres on the flock if the flock is larger than
    the view.  :attr:`bounds` is the view of the latest frame.

Over 500 lines because a frame, the window, the animation writers and the CSV trace
share the one world-to-pixel mapping above.
"""

from __future__ import annotations

import csv
import functools
import importlib.util
import os
import sys
import time
import warnings
from pathlib import Path

import numpy as np
from PIL import Image, ImageDraw, ImageFont

from flockenv import metrics

__all__ = ["Renderer", "COLORS", "HumanWindow", "AnimationWriter", "TraceWriter",
           "display_available"]

#: RGB colour of each element of a frame.
COLORS = {
    "free": (255, 255, 255),       # the flight area
    "outside": (222, 226, 231),    # outside the arena, inside a ring's hole
    "wall": (70, 70, 70),
    "obstacle": (160, 160, 160),
    "path": (158, 202, 240),
    "target": (44, 160, 44),
    "link": (200, 200, 200),
    "arrow": (25, 45, 70),
    "collision": (214, 39, 40),
    "drone": (31, 119, 180),
    "drone_edge": (15, 60, 95),
    "leader": (255, 127, 14),
    "lost": (120, 120, 120),       # a copter taken out by a fault
    "threat": (148, 103, 189),     # a task's pursuer (the predator)
    "text": (0, 0, 0),
}


def _project(p: np.ndarray) -> np.ndarray:
    """(..., D) world points -> (..., 2) top-down x, y (y = 0 for a 1-D world)."""
    p = np.asarray(p, float)
    if p.shape[-1] >= 2:
        return p[..., :2]
    return np.concatenate([p, np.zeros(p.shape[:-1] + (1,))], axis=-1)


@functools.lru_cache(maxsize=8)
def _font(size: int):
    """A TrueType font with Greek letters (matplotlib ships DejaVu Sans), else Pillow's."""
    try:
        import matplotlib

        return ImageFont.truetype(str(Path(matplotlib.get_data_path()) / "fonts" / "ttf"
                                      / "DejaVuSans.ttf"), size)
    except (ImportError, OSError):
        return ImageFont.load_default(size)


class Renderer:
    """Draws flock ``b`` of ``flockenv`` (a :class:`~flockenv.engine.BatchedFlock`).

    ``size`` is the frame's width and height in pixels (an int for a square frame,
    or ``(width, height)``); ``links`` draws the communication links;
    ``arrow_seconds`` sets the length of the velocity arrows.  The renderer reads
    ``flock.state`` at every :meth:`frame`, so it follows resets of the flock.
    See the module docstring for what is drawn and the world-to-pixel mapping.
    """

    MARGIN = 0.06       # of the world box's larger side, on each side ...
    MARGIN_M = 2.0      # ... plus this many metres

    def __init__(self, flock, size=480, links: bool = True, arrow_seconds: float = 4.0):
        w, h = (size, size) if np.isscalar(size) else size
        if int(w) != w or int(h) != h or w < 32 or h < 32:
            raise ValueError(f"size must be an int or (width, height) of ints >= 32 (got {size!r})")
        self.flock = flock
        self.width, self.height = int(w), int(h)
        self.links = bool(links)
        self.arrow_seconds = float(arrow_seconds)
        cfg = flock.cfg
        self.arena, self.path = flock.arena, flock.target.path
        self.follow = self.arena.shape == "none"
        self._lo = self._span = None
        if not self.follow:
            self._set_view(self._arena_box())
        self._base_key = self._base = None
        self._font = _font(max(10, round(min(self.width, self.height) / 36)))
        self._readout_box = None
        self._r_collision = cfg.r_collision
        self._comm_range = cfg.radio.comm_range

    # ------------------------------------------------------------ mapping
    @property
    def scale(self) -> float:
        """Pixels per metre."""
        return self.width / self._span[0]

    @property
    def bounds(self) -> tuple:
        """``(x_min, y_min, x_max, y_max)`` of the world shown by the latest frame (m)."""
        if self._lo is None:
            raise RuntimeError("without an arena the view is set by the first frame: draw one first")
        (x0, y0), (sx, sy) = self._lo, self._span
        return (float(x0), float(y0), float(x0 + sx), float(y0 + sy))

    def world_to_pixel(self, points) -> np.ndarray:
        """(..., D) world points (m) -> (..., 2) float pixel coordinates ``(col, row)``.

        ``col = (x - x_min) * scale``, ``row = (y_max - y) * scale``; the point is drawn
        in ``frame[int(row), int(col)]``.  Uses the view of the latest frame.
        """
        xy = _project(points)
        x0, _, _, y1 = self.bounds
        return np.stack([(xy[..., 0] - x0) * self.scale, (y1 - xy[..., 1]) * self.scale], axis=-1)

    def _set_view(self, box) -> None:
        """Show the world box ``(lo, hi)`` plus the margin, widened to the frame's aspect."""
        lo, hi = (np.asarray(a, float) for a in box)
        pad = self.MARGIN * max(hi - lo) + self.MARGIN_M
        lo, hi = lo - pad, hi + pad
        span = hi - lo
        aspect = self.width / self.height
        want = np.array([max(span[0], span[1] * aspect), max(span[1], span[0] / aspect)])
        self._lo, self._span = (lo + hi) / 2 - want / 2, want

    def _arena_box(self):
        a = self.arena
        c = _project(np.asarray(a.center, float))
        half = a.size / 2 if a.shape == "square" else a.size
        return c - half, c + half

    def _content_box(self, xy: np.ndarray, b: int):
        """Bounding box of the path, target (of flock ``b``), obstacles and the points ``xy``."""
        pts = [xy]
        if self.path is not None:
            pts.append(_project(np.asarray(self.path.waypoints, float)))
        pts.append(_project(self.flock.target.state(self.flock.state)[0][b:b + 1]))
        for c, r in self.arena.obstacle_circles:
            c = _project(np.asarray(c, float))
            pts += [c - r, c + r]
        pts += [np.asarray(p, float) for p in self.arena.obstacle_polygons]
        pts = np.vstack([np.reshape(p, (-1, 2)) for p in pts])
        return pts.min(0), pts.max(0)

    def _follow(self, xy: np.ndarray, b: int, first: bool) -> None:
        """Without an arena: fit the view at the episode's start, then pan to keep ``xy``."""
        if first or self._lo is None:
            self._set_view(self._content_box(xy, b))
            return
        pad = 2.0 * self._r_collision
        lo, hi = xy.min(0) - pad, xy.max(0) + pad
        view_lo, view_hi = self._lo, self._lo + self._span
        if np.any(hi - lo > self._span):
            self._lo = (lo + hi) / 2 - self._span / 2
        else:
            self._lo = view_lo + np.minimum(lo - view_lo, 0) + np.maximum(hi - view_hi, 0)

    # ------------------------------------------------------------ drawing
    def _disk(self, draw, c, r, **style) -> None:
        draw.ellipse([c[0] - r, c[1] - r, c[0] + r, c[1] + r], **style)

    def _background(self) -> Image.Image:
        """Arena, obstacles and path for the current view (cached while it stays)."""
        key = (self.bounds, self.width, self.height)
        if key == self._base_key:
            return self._base
        a, s = self.arena, self.scale
        img = Image.new("RGB", (self.width, self.height),
                        COLORS["free" if a.shape == "none" else "outside"])
        draw = ImageDraw.Draw(img)
        wall = dict(outline=COLORS["wall"], width=2)
        c = self.world_to_pixel(np.asarray(a.center, float))
        if a.shape == "square":
            lo, hi = self.world_to_pixel(np.stack(self._arena_box()))
            draw.rectangle([lo[0], hi[1], hi[0], lo[1]], fill=COLORS["free"], **wall)
        elif a.shape in ("circle", "ring"):
            self._disk(draw, c, a.size * s, fill=COLORS["free"], **wall)
            if a.shape == "ring":
                self._disk(draw, c, a.inner_radius * s, fill=COLORS["outside"], **wall)
        obstacle = dict(fill=COLORS["obstacle"], outline=COLORS["wall"])
        for center, r in a.obstacle_circles:
            self._disk(draw, self.world_to_pixel(np.asarray(center, float)), r * s, **obstacle)
        for poly in a.obstacle_polygons:
            draw.polygon([tuple(p) for p in self.world_to_pixel(np.asarray(poly, float))], **obstacle)
        if self.path is not None:
            pts = [tuple(p) for p in self.world_to_pixel(np.asarray(self.path.waypoints, float))]
            if self.path.loop:
                pts.append(pts[0])
            draw.line(pts, fill=COLORS["path"], width=max(2, round(self.width / 160)), joint="curve")
        self._base_key, self._base = key, img
        return img

    def _entities(self, draw, shapes) -> None:
        """The task's own entities (:meth:`flockenv.task.spec.Task.draw`): its obstacles as
        the arena's are drawn, a threat as a ring of its colour."""
        s = self.scale
        for role, center, radius in shapes:
            c = self.world_to_pixel(_project(np.asarray(center, float)))
            if role == "obstacle":
                self._disk(draw, c, radius * s, fill=COLORS["obstacle"], outline=COLORS["wall"])
            else:
                self._disk(draw, c, max(radius * s, 3.0), outline=COLORS["threat"],
                           width=max(2, round(self.width / 240)))
                self._disk(draw, c, max(2.0, self.width / 120), fill=COLORS["threat"])

    def frame(self, b: int = 0, links: bool | None = None) -> np.ndarray:
        """The picture of flock ``b`` now: an ``(height, width, 3)`` uint8 RGB array
        (read-only; copy it to draw on it).  ``links`` overrides :attr:`links` for this frame.
        """
        flock = self.flock
        st, n, t = flock.state, flock.N, flock.time()
        if st is None:
            raise RuntimeError("nothing to draw before the flock is reset")
        xy = _project(st.pos[b])                                   # (M, 2), leader last
        alive = getattr(st, "alive", None)                         # copters not lost (faults)
        alive = np.ones(len(xy), bool) if alive is None else alive[b]
        if self.follow:
            self._follow(xy[alive] if alive.any() else xy, b, first=st.tick[b] == 0)
        img = self._background().copy()
        draw = ImageDraw.Draw(img)
        px = self.world_to_pixel(xy)
        if self.links if links is None else links:
            near = np.triu(metrics.pair_distances(st.pos[b]) <= self._comm_range, 1)
            for i, j in zip(*np.nonzero(near & alive[:, None] & alive[None, :])):
                draw.line([tuple(px[i]), tuple(px[j])], fill=COLORS["link"], width=1)
        if flock.cfg.target.target_kind != "none":  # a leader's target is the point it chases
            self._target(draw, flock.target.state(st)[0][b] if self.path is None
                         else self.path.position(t[b]))
        self._entities(draw, flock.task.draw(flock.task_state, b))
        tips = self.world_to_pixel(xy + _project(st.vel[b]) * self.arrow_seconds)
        self._arrows(draw, px[alive], tips[alive])
        self._copters(draw, px, alive, (st.colliding[b] > 0) & alive, n)
        phi = float(metrics.velocity_correlation(st.vel[b, :n][alive[:n]]))
        events = int(flock.stats.sums["collision_events"][b])
        self._readout(draw, f"t {t[b]:.1f} s   Φ {phi:.2f}   collisions {events}")
        return np.asarray(img)

    def _target(self, draw, point) -> None:
        """A cross-hair at the world ``point``."""
        c, r = self.world_to_pixel(point), max(5.0, 1.5 * self._r_collision * self.scale)
        self._disk(draw, c, r, outline=COLORS["target"], width=2)
        for d in ((r + 3, 0), (0, r + 3)):
            draw.line([tuple(c - d), tuple(c + d)], fill=COLORS["target"], width=2)

    def _copters(self, draw, px: np.ndarray, alive: np.ndarray, colliding: np.ndarray,
                 n: int) -> None:
        """Collision circles, then the copters: disks (the leader, index >= ``n``, orange),
        lost ones as grey crosses."""
        r_body = max(3.0, 0.5 * self._r_collision * self.scale)
        for i in np.flatnonzero(colliding):
            self._disk(draw, px[i], max(self._r_collision * self.scale, r_body + 2),
                       outline=COLORS["collision"], width=2)
        for i, p in enumerate(px):
            if alive[i]:
                self._disk(draw, p, r_body, fill=COLORS["drone" if i < n else "leader"],
                           outline=COLORS["drone_edge"])
            else:
                for d in ((r_body, r_body), (r_body, -r_body)):
                    draw.line([tuple(p - d), tuple(p + d)], fill=COLORS["lost"], width=2)

    def _arrows(self, draw, base: np.ndarray, tip: np.ndarray) -> None:
        """Velocity arrows from ``base`` to ``tip`` (pixel coordinates, (M, 2))."""
        vec = tip - base
        length = np.linalg.norm(vec, axis=-1)
        head = max(4.0, self.width / 90)
        u = vec / np.maximum(length, 1e-9)[:, None]
        perp = np.stack([-u[:, 1], u[:, 0]], axis=-1)
        for k in np.flatnonzero(length >= 1.0):
            draw.line([tuple(base[k]), tuple(tip[k])], fill=COLORS["arrow"], width=2)
            h = min(head, length[k])
            back = tip[k] - u[k] * h
            draw.polygon([tuple(tip[k]), tuple(back + perp[k] * h / 2),
                          tuple(back - perp[k] * h / 2)], fill=COLORS["arrow"])

    def _readout(self, draw, text: str) -> None:
        """``text`` in a box at the top left; the box is sized once, for long readouts."""
        x = y = max(3, round(self.width / 100))
        if self._readout_box is None:
            widest = "t 0000.0 s   Φ -0.00   collisions 0000"
            box = draw.textbbox((x, y), widest, font=self._font)
            self._readout_box = [box[0] - 3, box[1] - 2, box[2] + 3, box[3] + 2]
        draw.rectangle(self._readout_box, fill=COLORS["free"], outline=COLORS["outside"])
        draw.text((x, y), text, fill=COLORS["text"], font=self._font)

    @staticmethod
    def palette_image() -> Image.Image:
        """A "P" image whose palette holds every colour of :data:`COLORS` and a grey ramp
        (for the anti-aliased text), to map frames onto one fixed GIF palette.

        Pillow's mapping onto a palette is approximate, so the ramp keeps clear of the
        greys of :data:`COLORS`: those map exactly.
        """
        colors = list(dict.fromkeys(COLORS.values()))
        greys = [c[0] for c in colors if c[0] == c[1] == c[2]]
        colors += [(g, g, g) for g in range(0, 256, 16) if min(abs(g - k) for k in greys) > 12]
        flat = [c for rgb in colors for c in rgb]
        pal = Image.new("P", (1, 1))
        pal.putpalette(flat + flat[:3] * (256 - len(flat) // 3))
        return pal


# ---------------------------------------------------------------- human mode
def display_available() -> bool:
    """Whether a window can be opened: a desktop OS, or X11 / Wayland on the others."""
    if sys.platform in ("win32", "darwin"):
        return True
    return bool(os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY"))


_NON_INTERACTIVE = {"agg", "cairo", "pdf", "pgf", "ps", "svg", "template",
                    "module://matplotlib_inline.backend_inline"}
_INTERACTIVE = ("QtAgg", "TkAgg", "GTK4Agg", "GTK3Agg", "WXAgg", "MacOSX")


def _toolkit() -> tuple:
    """``(toolkit, why)``: ``"pygame"`` or ``"matplotlib"`` (switched to an interactive
    backend), or ``None`` and why no window can open."""
    if not display_available():
        return None, "no display was found (DISPLAY and WAYLAND_DISPLAY are unset)"
    if importlib.util.find_spec("pygame") is not None:
        return "pygame", ""
    import matplotlib

    if matplotlib.get_backend().lower() in _NON_INTERACTIVE:
        import matplotlib.pyplot as plt

        for candidate in _INTERACTIVE:
            try:
                plt.switch_backend(candidate)
                break
            except ImportError:
                continue
        else:
            return None, ("neither pygame nor an interactive matplotlib backend (Qt, Tk, GTK, "
                          "wx, macOS) could be loaded (pip install pygame for a window)")
    return "matplotlib", ""


class HumanWindow:
    """A window that shows frames at most ``fps`` per second (``render_mode="human"``).

    It uses pygame if it is installed, else matplotlib: its current backend if that
    is interactive, else the first of Qt, Tk, GTK, wx or macOS that loads (pyplot is
    switched to it, which closes open pyplot figures).  The window opens at the first
    :meth:`show` and, once the user closes it, frames are dropped.

    Where no window can open (no display: on Linux, ``DISPLAY`` and ``WAYLAND_DISPLAY``
    unset; or no toolkit), construction warns once with a ``UserWarning`` that says how
    to get the frames (``render_mode="rgb_array"``, or ``flockenv simulate --gif``), and
    :meth:`show` drops them without waiting: :attr:`toolkit` is ``None``.  So human mode
    runs on a headless machine (a server, CI) as it does at a desktop.
    """

    def __init__(self, title: str = "flockenv", fps: float = 5.0):
        self.title, self.period = title, 1.0 / fps
        self._last = None
        self._closed = False
        self._window = None
        self.toolkit, why = _toolkit()
        if self.toolkit is None:
            warnings.warn(f"render_mode='human' cannot open a window: {why}; the frames are "
                          f"drawn but not shown. To get them, make the env with "
                          f"render_mode='rgb_array', or write them to a file with flockenv "
                          f"simulate --gif", UserWarning, stacklevel=3)
            self._closed = True   # show() drops every frame

    def show(self, frame: np.ndarray) -> None:
        """Show ``frame`` ((H, W, 3) uint8), waiting so frames are ``1 / fps`` apart."""
        if self._closed:
            return
        if self._window is None:
            self._window = (self._open_pygame if self.toolkit == "pygame" else self._open_mpl)(frame)
        elif self.toolkit == "pygame":
            self._window(frame)
        else:
            self._window.set_data(frame)
        self._wait()

    def _open_pygame(self, frame):
        import pygame

        pygame.display.init()
        screen = pygame.display.set_mode(frame.shape[1::-1])
        pygame.display.set_caption(self.title)

        def blit(f):
            for event in pygame.event.get():
                if event.type == pygame.QUIT:
                    self.close()
                    return
            screen.blit(pygame.surfarray.make_surface(np.swapaxes(f, 0, 1)), (0, 0))
            pygame.display.flip()

        blit(frame)
        return blit

    def _open_mpl(self, frame):
        import matplotlib.pyplot as plt

        h, w = frame.shape[:2]
        fig = plt.figure(self.title, figsize=(w / 100, h / 100), dpi=100)
        ax = fig.add_axes((0, 0, 1, 1))
        ax.set_axis_off()
        image = ax.imshow(frame, interpolation="nearest")
        fig.canvas.mpl_connect("close_event", lambda _: setattr(self, "_closed", True))
        fig.show()
        self._fig = fig
        return image

    def _wait(self) -> None:
        now = time.perf_counter()
        delay = 0.0 if self._last is None else max(0.0, self.period - (now - self._last))
        if self.toolkit == "pygame":
            time.sleep(delay)
        elif not self._closed:
            self._fig.canvas.draw_idle()
            self._fig.canvas.start_event_loop(max(delay, 1e-3))
        self._last = time.perf_counter()

    def close(self) -> None:
        if self._window is not None and not self._closed:
            if self.toolkit == "pygame":
                import pygame

                pygame.display.quit()
            else:
                import matplotlib.pyplot as plt

                plt.close(self._fig)
        self._closed = True


# ------------------------------------------------------------- animations
class AnimationWriter:
    """Frames to an animated GIF (Pillow) or an MP4 (imageio with imageio-ffmpeg).

    The format follows the file's suffix (``.gif`` or ``.mp4``).  GIF frames are
    mapped onto one fixed palette (:meth:`Renderer.palette_image`), so files stay
    small and colours do not flicker; they are kept (one byte per pixel) and written
    at :meth:`close`.  MP4 frames are streamed to the encoder.  A missing encoder
    raises ``ValueError`` at construction, saying what to install.
    """

    def __init__(self, path, fps: float):
        self.path = Path(path)
        self.fps = float(fps)
        if not self.fps > 0:
            raise ValueError(f"fps must be > 0 (got {fps!r})")
        self.kind = self.path.suffix.lower().lstrip(".")
        self._frames: list = []
        self._writer = None
        if self.kind == "gif":
            self._palette = Renderer.palette_image()
        elif self.kind == "mp4":
            if importlib.util.find_spec("imageio_ffmpeg") is None:
                raise ValueError(f"writing {self.path} needs an MP4 encoder: pip install imageio "
                                 "imageio-ffmpeg (or write a GIF with --gif)")
            import imageio.v2 as imageio

            self._writer = imageio.get_writer(self.path, format="FFMPEG", fps=self.fps,
                                              codec="libx264", quality=7)
        else:
            raise ValueError(f"animation files must end in .gif or .mp4 (got {self.path})")

    def append(self, frame: np.ndarray) -> None:
        if self.kind == "gif":
            self._frames.append(Image.fromarray(frame).quantize(palette=self._palette,
                                                                dither=Image.Dither.NONE))
        else:
            self._writer.append_data(frame)

    def close(self) -> None:
        if self.kind == "gif":
            if self._frames:
                self._frames[0].save(self.path, save_all=True, append_images=self._frames[1:],
                                     duration=round(1000 / self.fps), loop=0)
            self._frames = []
        elif self._writer is not None:
            self._writer.close()
            self._writer = None

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()


# ----------------------------------------------------------------- traces
class TraceWriter:
    """A CSV of every copter's true and measured (GPS fix) state, one row per copter per call.

    Columns: ``time, agent, x, y, vx, vy, gps_x, gps_y, gps_vx, gps_vy`` (with ``z``
    and ``vz`` in 3-D, without ``y`` in 1-D); agents are ``drone_i`` and, for a leader
    target, ``leader``.  Values in m and m/s.
    """

    def __init__(self, path, flock):
        self.flock = flock
        axes = "xyz"[:flock.D]
        state = [*axes, *(f"v{a}" for a in axes)]
        self._file = open(path, "w", newline="")
        self._csv = csv.writer(self._file)
        self._csv.writerow(["time", "agent", *state, *(f"gps_{c}" for c in state)])
        self._names = [f"drone_{i}" for i in range(flock.N)] + ["leader"] * flock.cfg.n_leaders
        self.rows = 0

    def add(self, b: int = 0) -> None:
        """Rows for the current state of flock ``b``."""
        st = self.flock.state
        t = f"{self.flock.time()[b]:.3f}"
        values = np.concatenate([st.pos[b], st.vel[b], st.fix_pos[b], st.fix_vel[b]], axis=-1)
        self._csv.writerows([t, name, *(f"{v:.4f}" for v in row)]
                            for name, row in zip(self._names, values))
        self.rows += len(self._names)

    def close(self) -> None:
        self._file.close()

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()
