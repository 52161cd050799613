"""Paper-style figures (matplotlib), shared by ``flockenv reproduce`` and the other tools.

Every function draws into a new figure, saves it as PNG when ``path`` is given,
and returns the figure.  Inputs are plain arrays.
"""

from __future__ import annotations

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

__all__ = ["trajectories_with_phi", "neighbor_distance_bands", "trajectory_periods",
           "sweep_with_errorbars", "draw_arena", "training_curve", "compare_bars", "sweep_lines"]


def _save(fig, path):
    if path is not None:
        from flockenv.provenance import atomic_write

        with atomic_write(path, "wb") as f:   # never half a picture, even when interrupted
            fig.savefig(f, format="png", dpi=110, bbox_inches="tight")
        plt.close(fig)
    return fig


def draw_arena(ax, arena) -> None:
    """Outline of a :class:`flockenv.geometry.Arena` (2-D) on ``ax``."""
    c = np.asarray(arena.center, float)
    t = np.linspace(0, 2 * np.pi, 200)
    style = dict(color="0.3", lw=1.2)
    if arena.shape == "square":
        h = arena.size / 2
        ax.plot(c[0] + h * np.array([-1, 1, 1, -1, -1]), c[1] + h * np.array([-1, -1, 1, 1, -1]), **style)
    elif arena.shape in ("circle", "ring"):
        ax.plot(c[0] + arena.size * np.cos(t), c[1] + arena.size * np.sin(t), **style)
        if arena.shape == "ring":
            ax.plot(c[0] + arena.inner_radius * np.cos(t), c[1] + arena.inner_radius * np.sin(t), **style)
    for (cx, cy), r in arena.obstacle_circles:
        ax.fill(cx + r * np.cos(t), cy + r * np.sin(t), color="0.6")
    for poly in arena.obstacle_polygons:
        p = np.asarray(poly)
        ax.fill(p[:, 0], p[:, 1], color="0.6")


def trajectories_with_phi(positions, times, phi, *, leader=None, path=None, marks=(),
                          window=None, title="", path_out=None):
    """Fig. 5 style: tracks of the agents (T, N, 2), the leader's (T, 2) and its path,
    with Φ(t) in a strip below them (so it hides no track); ``marks`` are times drawn as
    blue lines (the corners), ``window`` a (t0, t1) shaded as the averaging period."""
    fig, (ax, strip) = plt.subplots(2, 1, figsize=(7.5, 8), height_ratios=(3, 1),
                                  layout="constrained")
    if path is not None:
        p = np.asarray(path)
        ax.plot(p[:, 0], p[:, 1], color="0.75", lw=6, solid_capstyle="round", zorder=0)
    for i in range(positions.shape[1]):
        ax.plot(positions[:, i, 0], positions[:, i, 1], lw=0.7)
    if leader is not None:
        ax.plot(leader[:, 0], leader[:, 1], color="red", lw=2.2, label="leader")
        ax.legend(loc="upper left")
    ax.set_aspect("equal")
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    ax.set_title(title)
    strip.plot(times, phi, lw=0.8, color="k")
    for m in marks:
        strip.axvline(m, color="tab:blue", lw=0.6)
    if window is not None:
        strip.axvspan(*window, color="0.9", zorder=0)
    strip.set_ylim(-0.2, 1.05)
    strip.set_xlabel("t (s)")
    strip.set_ylabel("Φ")
    return _save(fig, path_out)


def neighbor_distance_bands(panels, *, title="", path_out=None):
    """Fig. 6 style: for each ``(label, times, mean, std, r0)`` a panel with the mean
    closest-neighbour distance, a ± std band and the commanded r0 (dashed)."""
    fig, axes = plt.subplots(len(panels), 1, figsize=(8, 2.8 * len(panels)), sharex=True,
                             squeeze=False)
    for ax, (label, t, mean, std, r0) in zip(axes[:, 0], panels):
        ax.fill_between(t, mean - std, mean + std, color="0.8", label="± std")
        ax.plot(t, mean, color="red", lw=1.2, label="mean")
        ax.plot(t, r0, "k--", lw=0.8, label="r0")
        ax.set_ylabel("closest neighbour (m)")
        ax.set_title(label, fontsize=10)
        ax.legend(loc="upper right", fontsize=8)
    axes[-1, 0].set_xlabel("t (s)")
    fig.suptitle(title)
    return _save(fig, path_out)


def trajectory_periods(positions, times, phi, periods, *, arena=None, title="", path_out=None):
    """Fig. 7 style: tracks (T, N, 2) in consecutive ``periods`` [(t0, t1), ...] above Φ(t)."""
    n = len(periods)
    fig = plt.figure(figsize=(4 * n, 6.5))
    for k, (t0, t1) in enumerate(periods):
        ax = fig.add_subplot(2, n, k + 1)
        sel = (times >= t0) & (times <= t1)
        if arena is not None:
            draw_arena(ax, arena)
        for i in range(positions.shape[1]):
            ax.plot(positions[sel, i, 0], positions[sel, i, 1], lw=0.7)
        ax.set_aspect("equal")
        ax.set_title(f"{t0:.0f}-{t1:.0f} s", fontsize=10)
    ax = fig.add_subplot(2, 1, 2)
    ax.plot(times, phi, color="k", lw=0.8)
    for t0, _ in periods:
        ax.axvline(t0, color="tab:blue", lw=0.6)
    ax.set_xlabel("t (s)")
    ax.set_ylabel("Φ")
    ax.set_ylim(-0.3, 1.05)
    fig.suptitle(title)
    return _save(fig, path_out)


def sweep_with_errorbars(x, series, *, xlabel, ylabel, band=None, hline=None, title="",
                         logy=False, path_out=None):
    """Fig. 8 style: ``series`` maps a label to (mean, err) arrays over ``x``;
    ``band`` (x0, x1) is shaded (the paper's claim), ``hline`` a reference level."""
    fig, ax = plt.subplots(figsize=(6.5, 4.2))
    if band is not None:
        ax.axvspan(*band, color="tab:green", alpha=0.12, label="paper")
    for label, (mean, err) in series.items():
        ax.errorbar(x, mean, yerr=err, marker="o", capsize=3, label=label)
    if hline is not None:
        ax.axhline(hline, color="0.5", ls=":", lw=1)
    if logy:
        ax.set_yscale("symlog", linthresh=0.1)
    ax.set_xlabel(xlabel)
    ax.set_ylabel(ylabel)
    ax.set_title(title)
    ax.legend(fontsize=8)
    return _save(fig, path_out)


def training_curve(steps, curves: dict, *, title="Training curve", path_out=None):
    """One panel per named curve against training steps."""
    fig, axes = plt.subplots(len(curves), 1, figsize=(7, 2.2 * len(curves)), sharex=True,
                             squeeze=False)
    for ax, (label, ys) in zip(axes[:, 0], curves.items()):
        x, y = np.asarray(steps, float), np.asarray(ys, float)
        ok = np.isfinite(y)  # metrics logged only at updates where an episode ended
        ax.plot(x[ok], y[ok], color="tab:blue")
        ax.set_ylabel(label, fontsize=9)
        ax.grid(alpha=0.3)
    axes[-1, 0].set_xlabel("agent-steps")
    fig.suptitle(title)
    return _save(fig, path_out)


def compare_bars(labels, metrics: dict, *, title="", path_out=None):
    """One bar panel per metric: ``metrics`` maps a metric label to (means, ci) over ``labels``."""
    fig, axes = plt.subplots(1, len(metrics), figsize=(3.0 * len(metrics), 3.4), squeeze=False)
    colors = plt.rcParams["axes.prop_cycle"].by_key()["color"]
    for ax, (name, (mean, ci)) in zip(axes[0], metrics.items()):
        ax.bar(range(len(labels)), mean, yerr=ci, capsize=4, color=colors[:len(labels)])
        ax.set_xticks(range(len(labels)), labels, rotation=30, ha="right", fontsize=8)
        ax.set_title(name, fontsize=10)
        ax.grid(axis="y", alpha=0.3)
    fig.suptitle(title)
    fig.tight_layout()
    return _save(fig, path_out)


def sweep_lines(x, panels: dict, *, xlabel, title="", path_out=None):
    """Stacked panels, one per metric; each maps a series label to (means, ci) over ``x``."""
    fig, axes = plt.subplots(len(panels), 1, figsize=(6.5, 3.0 * len(panels)), sharex=True,
                             squeeze=False)
    for ax, (name, series) in zip(axes[:, 0], panels.items()):
        for label, (mean, ci) in series.items():
            ax.errorbar(x, mean, yerr=ci, marker="o", capsize=3, label=label)
        ax.set_ylabel(name)
        ax.grid(alpha=0.3)
        ax.legend(fontsize=8)
    axes[-1, 0].set_xlabel(xlabel)
    fig.suptitle(title)
    return _save(fig, path_out)


def lag_measurement(times, commanded, measured, shifts, corr, lag, *, title="", path_out=None):
    """Fig. 3: a commanded and a measured velocity component over time, and (inset) their
    correlation against the time difference, with its peak (the lag)."""
    fig, ax = plt.subplots(figsize=(8, 4))
    ax.plot(times, commanded, label="commanded velocity (controller input)", lw=1.2)
    ax.plot(times, measured, label="measured velocity (GPS)", lw=1.2)
    ax.set_xlabel("t (s)")
    ax.set_ylabel("v_x (m/s)")
    ax.legend(loc="lower left", fontsize=8)
    ax.set_title(title, fontsize=10)
    inset = ax.inset_axes([0.68, 0.58, 0.3, 0.38])
    inset.plot(shifts, corr, color="k", lw=1)
    inset.axvline(lag, color="C3", lw=1, ls="--")
    inset.set_xlabel("time difference (s)", fontsize=7)
    inset.set_ylabel("correlation", fontsize=7)
    inset.tick_params(labelsize=7)
    fig.tight_layout()
    return _save(fig, path_out)
