"""Reproduce the paper's published metrics (Figs. 5-8 and the conclusions' 6-10 m claim),
and the headline of the 2018 study of the optimised law (``opt2018``).

Each experiment is a *plan* (the runs: a config, the law's parameters, seeds) and an
*analysis* of their results (our number beside the paper's, whether it falls in
the paper's band, and a figure in the paper's style).  All runs of all requested
experiments fly under one progress bar, then the analyses write
``OUT/<id>.png``, ``OUT/results.json`` (numbers, configs, seeds, package versions)
and ``OUT/results.md`` (the table).

Nothing in ``OUT`` changes until every run and analysis is done: the figures are
drawn in a staging folder inside it (``OUT/.reproduce-*``, removed when the run
stops, whichever way), then moved into place under an ``OUT/INCOMPLETE`` marker
that is removed once ``results.json`` and ``results.md`` are written.  So an
interrupted reproduction leaves the folder as it was, or, if stopped while moving
its files, marked.  The simulator and the plots are imported when first needed.
Over 500 lines because each experiment's plan and analysis stand together, one after
the other, in the paper's order.
"""

from __future__ import annotations

import dataclasses
import math
import os
import shutil
import sys
import tempfile
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

if TYPE_CHECKING:
    from flockenv.config import FlockConfig
    from flockenv.rollout import Rollout

__all__ = ["EXPERIMENTS", "Run", "Result", "reproduce", "INCOMPLETE"]

#: Marker file of a reproduction folder whose files are being replaced.
INCOMPLETE = "INCOMPLETE"


def _config(scenario: str, **overrides):
    """The scenario's config (:func:`flockenv.config.make_config`, imported when first
    needed)."""
    from flockenv.config import make_config

    return make_config(scenario, **overrides)


class _LazyPlots:
    """``plots.<figure>``: flockenv.plots (and matplotlib) imported at the first figure."""

    def __getattr__(self, name):
        from flockenv import plots as module

        return getattr(module, name)


plots = _LazyPlots()


@dataclass
class Run:
    """One batch of episodes: a config flown by the law with ``law`` parameters, or by
    ``policy``."""

    key: str
    config: FlockConfig
    seeds: list
    law: dict = field(default_factory=dict)
    record: bool = False
    #: the policy that flies it, a spec of :mod:`flockenv.benchmark.policies` (a built-in
    #: name, a run folder or ``module:factory``); None: the 2014 law with ``law``
    policy: str | None = None
    #: keep the whole-task scores of :mod:`flockenv.scoring` (``Rollout.scores``)
    scores: bool = False

    @property
    def cost(self) -> int:
        """Agent-steps, the unit of the progress bar."""
        return self.config.n_steps * len(self.seeds) * self.config.n_agents


@dataclass
class Result:
    id: str
    paper: str
    ours: str
    in_band: bool
    values: dict
    figure: str


def _seeds(k: int) -> list:
    return list(range(k))


def _pooled(x: np.ndarray) -> tuple[float, float]:
    return float(np.mean(x)), float(np.std(x))


# ------------------------------------------------------------------- the law per experiment
#: The law's parameters per experiment, as the paper tuned its law per experiment (its
#: defaults elsewhere: :class:`flockenv.baselines.VasarhelyiParams`).  Chosen on tuning
#: seeds 100-102, never on the reproductions' seeds 0-4:
#: - formation flights (Figs. 5, 6): r2 = 0.7 r0, a friction gain at the equilibrium
#:   distance of C / (0.7 r0)^2 (the default r2 = r1 damps it at C / r1^2): the tracking
#:   term holds the flock together, and the stronger damping cost Fig. 5's flock its order
#:   after the corners (Φ̄ 0.70 against 0.87 on the tuning seeds);
#: - Fig. 8: the paper's own C = 30 m²/s, with r2 = r0: the friction beyond r1 is C / d²,
#:   weaker at the equilibrium distance, where the 1 s radio delay sits in the neighbour
#:   term (with r2 = r1, Φ(4 r0) was 0.79).
LAW_SETS = {
    "formation": {"r2_frac": 0.7},
    "fig8": {"C_frict": 30.0, "D": 1.0, "dt_pred": 1.0, "tau": 1.0, "r2_frac": 1.0},
}


# ------------------------------------------------------------------- fig 3
#: The paper's overall lag from commanded to measured velocity (§II.D, Fig. 3), and the band
#: we hold ours to: "approximately 1.5 s".
LAG_PAPER, LAG_BAND = 1.5, (1.3, 1.7)
LAG_MAX_SHIFT = 5.0  # s, the longest time difference the correlation is computed for


def plan_fig3(quick: bool, k: int) -> list[Run]:
    """One copter tracking a target that flies the 60 m x 40 m rectangle at 2 m/s (the
    paper's target-tracking test of the velocity controller)."""
    cfg = _config("tracking", n_agents=1, max_seconds=120.0 if quick else 300.0)
    return [Run("fig3", cfg, _seeds(k), record=True)]


def lag_correlation(commanded: np.ndarray, measured: np.ndarray, dt: float,
                    max_shift: float = LAG_MAX_SHIFT) -> tuple[np.ndarray, np.ndarray]:
    """Fig. 3's inset: the correlation of the commanded velocity (the input of the velocity
    controller) and the measured velocity (the output of the whole system) as a function of
    the time ``shift`` by which the measurement trails, both (T, ..., D) sampled every
    ``dt``: (shifts (S,), correlation (S,)), pooled over the other axes."""
    c = commanded - commanded.mean(0)
    m = measured - measured.mean(0)
    shifts = np.arange(int(round(max_shift / dt)) + 1)
    corr = [float((c[:len(c) - s] * m[s:]).sum()
                  / np.sqrt((c[:len(c) - s] ** 2).sum() * (m[s:] ** 2).sum())) for s in shifts]
    return shifts * dt, np.array(corr)


def peak_lag(shifts: np.ndarray, corr: np.ndarray) -> float:
    """The shift of the correlation's peak, refined by a parabola through its neighbours."""
    k = int(np.argmax(corr))
    if 0 < k < len(corr) - 1:
        y0, y1, y2 = corr[k - 1:k + 2]
        return float(shifts[k] + 0.5 * (y0 - y2) / (y0 - 2 * y1 + y2) * (shifts[1] - shifts[0]))
    return float(shifts[k])


def analyse_fig3(runs: dict, out: Path) -> Result:
    r = runs["fig3"]
    dt = r.config.physics.dt_decision
    skip = int(round(20.0 / dt))  # after the take-off transient
    # the command of step k holds from t_k; the measurement at t_k is the state before it
    cmd = r.commands[skip:, :, 0]                     # (T, B, D)
    meas = r.measured[skip:-1, :, 0]                  # (T, B, D)
    shifts, corr = lag_correlation(cmd, meas, dt)
    lag = peak_lag(shifts, corr)
    per_seed = [peak_lag(*lag_correlation(cmd[:, b], meas[:, b], dt)) for b in range(cmd.shape[1])]
    fig = out / "fig3.png"
    t = r.times[skip:] - dt
    plots.lag_measurement(t, cmd[:, 0, 0], meas[:, 0, 0], shifts, corr, lag,
                          title=f"Fig. 3: commanded and measured velocity, one copter tracking a "
                                f"moving target; lag {lag:.2f} s", path_out=fig)
    c = r.config.physics
    ok = LAG_BAND[0] <= lag <= LAG_BAND[1]
    return Result("fig3", f"about {LAG_PAPER} s overall lag from commanded to measured velocity "
                  f"(band {LAG_BAND[0]}-{LAG_BAND[1]} s)",
                  f"lag {lag:.2f} s (seeds {min(per_seed):.2f}-{max(per_seed):.2f} s): tau_ctrl "
                  f"{c.tau_ctrl:g} s, reaction time {c.ctrl_latency:g} s, GPS {r.config.gps.gps_rate:g} Hz",
                  ok, {"lag": lag, "lag_per_seed": per_seed, "shifts": shifts.tolist(),
                       "correlation": corr.tolist(), "tau_ctrl": c.tau_ctrl,
                       "ctrl_latency": c.ctrl_latency}, fig.name)


# ------------------------------------------------------------------- fig 5
#: In band (written before the runs): Φ̄ within this of the paper's 0.84, a spread (std over
#: the window) of at least this, and after every corner a lowest Φ at least this far below
#: the mid-edge level.
FIG5_BAND, FIG5_SPREAD, FIG5_DIP = 0.1, 0.1, 0.05


def plan_fig5(quick: bool, k: int) -> list[Run]:
    return [Run("fig5", _config("fig5"), _seeds(k), LAW_SETS["formation"], record=True)]


def analyse_fig5(runs: dict, out: Path) -> Result:
    r = runs["fig5"]
    t = r.times
    phi = r.metrics["phi"]                                       # (T, B)
    window = (t >= 25.0) & (t <= 250.0)
    mean, std = _pooled(phi[window])
    path = r.config.make_path()
    lengths = np.linalg.norm(np.diff(np.asarray(path.waypoints), axis=0), axis=1)
    corners = np.cumsum(lengths)[:-1] / path.speed               # leader at each corner
    mids = (corners[:-1] + corners[1:]) / 2                      # half way along each edge

    def lowest(a):  # the lowest Φ in the 10 s after time a, mean over seeds
        return float(phi[(t >= a) & (t < a + 10.0)].min(axis=0).mean())

    dips = [lowest(c) for c in corners]
    rest = float(np.mean([lowest(m) for m in mids]))
    dip = float(np.mean(dips))
    fig = out / "fig5.png"
    plots.trajectories_with_phi(
        r.positions[:, 0, :r.config.n_agents], t, phi[:, 0], leader=r.positions[1:, 0, -1],
        path=list(path.waypoints[1:5]) + [path.waypoints[1]], marks=corners, window=(25, 250),
        title=f"Fig. 5: 9 copters follow a leader (seed {r.seeds[0]}); Φ̄ = {mean:.2f} ± {std:.2f}",
        path_out=fig)
    seen = [d < rest - FIG5_DIP for d in dips]
    ok = abs(mean - 0.84) <= FIG5_BAND and std >= FIG5_SPREAD and all(seen)
    return Result("fig5", f"Φ̄ = 0.84 ± 0.21 over t = 25-250 s, low-Φ spikes at the corners (in "
                  f"band: Φ̄ within ±{FIG5_BAND} of 0.84, spread ≥ {FIG5_SPREAD}, a dip of "
                  f"{FIG5_DIP} after every corner)",
                  f"Φ̄ = {mean:.2f} ± {std:.2f}; lowest Φ in the 10 s after a corner {dip:.2f} vs "
                  f"{rest:.2f} half way along an edge; a dip after {sum(seen)} of {len(seen)} "
                  "corners", ok,
                  {"phi_mean": mean, "phi_std": std, "phi_min_after_corner": dip,
                   "phi_min_after_each_corner": dips, "dip_after_each_corner": seen,
                   "phi_min_mid_edge": rest, "corner_times": corners.tolist(),
                   "collision_events": [s["collision_events"] for s in r.summaries]}, fig.name)


# ------------------------------------------------------------------- fig 6
#: In band: in every settled phase, the ring's closest-neighbour std at most this (m) and
#: its mean within this share of r0.
FIG6_STD, FIG6_TRACK = 1.5, 0.2


def plan_fig6(quick: bool, k: int) -> list[Run]:
    return [Run(name, _config(name), _seeds(k), LAW_SETS["formation"])
            for name in ("fig6-ring", "fig6-line")]


def _phases(cfg: FlockConfig) -> list[tuple[float, float, float]]:
    """(start, end, r0) of each constant-r0 phase."""
    edges = [0.0] + [s[0] for s in cfg.task.r0_schedule] + [cfg.max_seconds]
    values = [cfg.task.r0] + [s[1] for s in cfg.task.r0_schedule]
    return [(a, b, r) for a, b, r in zip(edges[:-1], edges[1:], values)]


def analyse_fig6(runs: dict, out: Path) -> Result:
    panels, values = [], {}
    for name in ("fig6-ring", "fig6-line"):
        r = runs[name]
        t, m, s = r.times, r.metrics["nn_mean"], r.metrics["nn_std"]
        phases = []
        for a, b, r0 in _phases(r.config):
            settled = (t >= a + 40.0) & (t < b)                 # 40 s to settle after a step
            phases.append({"r0": r0, "from": a + 40.0, "to": b,
                           "nn_mean": float(m[settled].mean()), "nn_std": float(s[settled].mean())})
        values[name] = phases
        panels.append((f"{name.split('-')[1]} (mean over {len(r.seeds)} seeds)", t, m.mean(1),
                       s.mean(1), r.config.task.r0_at(t)))
    fig = out / "fig6.png"
    plots.neighbor_distance_bands(panels, title="Fig. 6: closest-neighbour distance, r0 = 7 → 17 → 7 m",
                                  path_out=fig)
    ring = values["fig6-ring"]
    ok = all(p["nn_std"] <= FIG6_STD and abs(p["nn_mean"] - p["r0"]) <= FIG6_TRACK * p["r0"]
             for p in ring)
    text = "; ".join(f"r0 {p['r0']:.0f} m: {p['nn_mean']:.1f} ± {p['nn_std']:.1f} m" for p in ring)
    line = "; ".join(f"{p['nn_mean']:.1f} ± {p['nn_std']:.1f}" for p in values["fig6-line"])
    return Result("fig6", "rotating ring: closest-neighbour std ≈ 1 m, mean follows r0 7 → 17 → 7 m "
                  f"(in band: std ≤ {FIG6_STD} m, mean within {FIG6_TRACK:.0%} of r0)",
                  f"ring {text} (line: {line} m)", ok, values, fig.name)


# ------------------------------------------------------------------- fig 7
#: In band: the swirl order (after take-off) at least this, Φ at or above 0.95 less than this
#: share of the time, and less than this share of copter-time outside the ring.
FIG7_SWIRL, FIG7_HIGH_SHARE, FIG7_OUTSIDE = 0.5, 0.2, 0.05


def plan_fig7(quick: bool, k: int) -> list[Run]:
    return [Run("fig7", _config("fig7"), _seeds(k), record=True)]


def swirl_order(positions: np.ndarray, velocities: np.ndarray, center) -> np.ndarray:
    """|mean over agents of (r̂ × v̂)| about ``center``: 1 when all circle the same way."""
    d = positions - np.asarray(center)
    cross = d[..., 0] * velocities[..., 1] - d[..., 1] * velocities[..., 0]
    norm = np.linalg.norm(d, axis=-1) * np.linalg.norm(velocities, axis=-1)
    return np.abs(np.mean(np.where(norm > 1e-9, cross / np.maximum(norm, 1e-9), 0.0), axis=-1))


def analyse_fig7(runs: dict, out: Path) -> Result:
    r = runs["fig7"]
    n, t = r.config.n_agents, r.times
    swirl = swirl_order(r.positions[1:, :, :n], r.velocities[1:, :, :n], r.config.center)
    phi = r.metrics["phi"]
    periods = [(30.0, 120.0), (120.0, 210.0), (210.0, 300.0)]
    per = [float(phi[(t >= a) & (t < b)].mean()) for a, b in periods]
    after = t >= 30.0
    s_mean = float(swirl[after].mean())
    high = float((phi[after] >= 0.95).mean())
    fig = out / "fig7.png"
    plots.trajectory_periods(r.positions[1:, 0, :n], t, phi[:, 0], periods, arena=r.config.make_arena(),
                             title=f"Fig. 7: SPP flock in a ring-shaped area (seed {r.seeds[0]})",
                             path_out=fig)
    outside = float(np.mean([s["outside_fraction"] for s in r.summaries]))
    ok = s_mean >= FIG7_SWIRL and high < FIG7_HIGH_SHARE and outside < FIG7_OUTSIDE
    return Result("fig7", "coherent swirling in the ring-shaped area; Φ cannot stay high for long "
                  f"(in band: swirl order ≥ {FIG7_SWIRL}, Φ ≥ 0.95 less than "
                  f"{FIG7_HIGH_SHARE:.0%} of the time, under {FIG7_OUTSIDE:.0%} outside)",
                  f"swirl order {s_mean:.2f}; Φ per 90 s period {', '.join(f'{p:.2f}' for p in per)}; "
                  f"Φ ≥ 0.95 {100 * high:.0f} % of the time; {100 * outside:.1f} % outside", ok,
                  {"swirl_order": s_mean, "phi_periods": per, "share_phi_ge_0.95": high,
                   "outside_fraction": outside},
                  fig.name)


# ------------------------------------------------------------------- fig 8
#: In band: Φ(5 r0) below the first at r_C = r0, at least the second from r_C > 3 r0 on, and
#: rising with r_C (no fall larger than the slack between neighbouring ranges).
FIG8_LOW, FIG8_HIGH, FIG8_SLACK = 0.5, 0.8, 0.03


def plan_fig8(quick: bool, k: int) -> list[Run]:
    ranges = (8.0, 16.0, 24.0, 40.0) if quick else (8.0, 16.0, 24.0, 32.0, 40.0, 56.0, 80.0)
    seconds = 150.0 if quick else 600.0
    seeds = _seeds(1 if quick else min(k, 3))
    return [Run(f"fig8/{rc:g}", _config("fig8", comm_range=rc, max_seconds=seconds), seeds,
                LAW_SETS["fig8"]) for rc in ranges]


def analyse_fig8(runs: dict, out: Path) -> Result:
    keys = sorted(runs, key=lambda k: float(k.split("/")[1]))
    r0 = runs[keys[0]].config.task.r0
    rc = np.array([float(k.split("/")[1]) for k in keys])
    mean = np.array([runs[k].metrics["phi_local"].mean() for k in keys])  # eq. 11 over the run
    std = np.array([runs[k].metrics["phi_local"].std() for k in keys])
    fig = out / "fig8.png"
    plots.sweep_with_errorbars(rc / r0, {"Φ(r = 5 r0), ours": (mean, std)}, xlabel="r_C / r0",
                               ylabel="Φ(r = 5 r0)", band=(3.0, rc.max() / r0), hline=0.8,
                               title=f"Fig. 8: 100 agents, 1 s delay, {runs[keys[0]].config.max_seconds:.0f} s",
                               path_out=fig)
    high = mean[rc > 3 * r0]
    first = mean[rc == rc.min()]
    rising = bool(np.all(np.diff(mean) >= -FIG8_SLACK))
    ok = bool(high.size and high.min() >= FIG8_HIGH and first.max() < FIG8_LOW and rising)
    rise = float(high.mean() - mean[0]) if high.size else 0.0
    spread = float(high.max() - high.min()) if high.size else 0.0
    text = ", ".join(f"{c / r0:g} r0: {m:.2f}" for c, m in zip(rc, mean))
    return Result("fig8", "Φ(5 r0) high once r_C > 3 r0 (100 agents, 1 s delay; in band: below "
                  f"{FIG8_LOW} at r_C = r0, rising with r_C, ≥ {FIG8_HIGH} beyond 3 r0)",
                  f"Φ(5 r0) at r_C = {text}", ok,
                  {"r_C": rc.tolist(), "phi_5r0": mean.tolist(), "phi_5r0_std": std.tolist(),
                   "rise_from_1_r0": rise, "spread_beyond_3_r0": spread,
                   "collision_events": {k: [s["collision_events"] for s in runs[k].summaries]
                                        for k in keys}}, fig.name)


# ------------------------------------------------------------------- gap
GAP_SPEEDS = (0.0, 2.0, 4.0)
#: In band: the smallest collision-free r0 in 6-10 m at every speed (the paper's claim).
GAP_BAND = (6.0, 10.0)


def plan_gap(quick: bool, k: int) -> list[Run]:
    r0s = (3.0, 6.0, 10.0) if quick else (2.0, 3.0, 4.0, 6.0, 8.0, 10.0, 12.0, 14.0)
    speeds = (4.0,) if quick else GAP_SPEEDS
    seconds = 120.0 if quick else 300.0
    from flockenv.scenarios.paths import IMPERFECTIONS

    # ±2 m GPS (1 m std per axis), the 1.5 s overall lag (the default copter: fig3), the
    # radio's 0.4 ± 0.2 s, and wind as in the presets of Figs. 5-7
    env = dict(gps_sigma=1.0, max_seconds=seconds, **IMPERFECTIONS)
    return [Run(f"gap/{v:g}/{r0:g}", _config("flocking", r0=r0, v_flock=v, init_spacing=r0, **env),
                _seeds(k)) for v in speeds for r0 in r0s]


def analyse_gap(runs: dict, out: Path) -> Result:
    speeds = sorted({float(k.split("/")[1]) for k in runs})
    series, safe, values = {}, {}, {}
    for v in speeds:
        keys = sorted((k for k in runs if float(k.split("/")[1]) == v), key=lambda k: float(k.split("/")[2]))
        r0 = np.array([float(k.split("/")[2]) for k in keys])
        per_min = [np.array([s["collision_events"] for s in runs[k].summaries]) * 60.0
                   / runs[k].config.max_seconds for k in keys]
        m = np.array([p.mean() for p in per_min])
        series[f"v_flock = {v:g} m/s"] = (m, np.array([p.std() for p in per_min]))
        zero = m == 0
        first = next((i for i in range(len(r0)) if zero[i:].all()), None)
        safe[v] = float(r0[first]) if first is not None else math.inf
        values[f"{v:g}"] = {"r0": r0.tolist(), "collisions_per_minute": m.tolist(),
                            "smallest_safe_r0": safe[v] if math.isfinite(safe[v]) else None}
    fig = out / "gap.png"
    plots.sweep_with_errorbars(r0, series, xlabel="r0 (m)", ylabel="collision events per minute",
                               band=(6.0, 10.0), logy=True,
                               title="Smallest safe r0: ±2 m GPS, 1.5 s lag", path_out=fig)
    ok = all(GAP_BAND[0] <= s <= GAP_BAND[1] for s in safe.values())
    text = "; ".join(f"{v:g} m/s: {s:g} m" if math.isfinite(s)
                     else f"{v:g} m/s: none up to {r0.max():g} m" for v, s in safe.items())
    return Result("gap", "6-10 m is the smallest safe r0 at 0-4 m/s (±2 m GPS, 1.5 s lag; in band: "
                  f"{GAP_BAND[0]:g}-{GAP_BAND[1]:g} m at every speed)",
                  f"smallest r0 with no collision: {text}", ok, values, fig.name)


# ------------------------------------------------------------------- opt2018
#: The policy the 2018 experiment flies (a spec of :mod:`flockenv.benchmark.policies`): the
#: 2018 law with the parameters tuned for this model.
OPT2018_POLICY = "vasarhelyi2018-tuned"
#: The commanded speeds of the 2018 study's three optimisations (m/s).
OPT2018_SPEEDS = (4.0, 6.0, 8.0)
#: What the 2018 study reports (Vásárhelyi et al., Science Robotics 3, eaat3536): the best
#: fitness per v_flock, and the velocity correlation at 4 m/s.
OPT2018_PAPER_FITNESS = {4.0: 0.92, 6.0: 0.87, 8.0: 0.80}
OPT2018_PAPER_CORRELATION = {4.0: 0.92}
#: In band (written before the runs), every value the mean over the seeds: at every speed
#: the time-mean collision ratio below the fitness's collision scale a_tol (the study's
#: "no collisions": the fitness's collision part above 1/4) and the total fitness within
#: this of the paper's; the correlation within clusters within this of the paper's where
#: the paper reports one.
OPT2018_COLLISION_RATIO = 3e-5
OPT2018_FITNESS_BAND = 0.1
OPT2018_CORRELATION_BAND = 0.05
#: The square arena's side (m).  No source at hand gives the 2018 study's own: the group's
#: robotsim ships its parameter file for this law (V_Flock 4 m/s, V_Max 8 m/s) with a
#: square arena (ArenaShape 1) of ArenaRadius 230 m, which its wall term reads as the
#: distance from the centre to each wall (``Shill_Wall_LinSqrt``: ArenaRadius - |x_i|), a
#: 460 m square; this model's ``arena_size`` is the side.
OPT2018_ARENA = 460.0
#: robotsim's imperfections (``unitparams.dat``) in this model's config: tau_PID 1 s,
#: a_max 6 m/s², communication range 100 m, delay 1 s (no jitter, no loss), GPS and control
#: refresh 0.2 s (the broadcast at the GPS rate), outer noise 0.2 m²/s³, inner (GPS) noise
#: 0.005 m²/s², whose position error has about 0.7 m std with a 10 s correlation time.  Its
#: copter is the first-order controller with no reaction time of a base unit (as Fig. 8's
#: preset), and its V_Max of 8 m/s lets the flock fly 8 m/s.
OPT2018_IMPERFECTIONS = dict(
    tau_ctrl=1.0, a_max=6.0, ctrl_latency=0.0, comm_range=100.0, comm_delay=1.0,
    comm_jitter=0.0, packet_loss=0.0, dt_decision=0.2, gps_rate=5.0, comm_rate=5.0,
    noise_sigma=0.2, gps_sigma=0.7, gps_tau=10.0, v_max=8.0)
#: The flights: 100 copters, 10 minutes, the start a jittered lattice of 40 m spacing (10 x 10
#: copters over 400 m; robotsim starts them at random over the whole arena, about 46 m apart
#: on average), 3 seeds per speed; --quick: 30 copters, 60 s, 1 seed.
OPT2018_FULL = dict(n_agents=100, max_seconds=600.0)
OPT2018_QUICK = dict(n_agents=30, max_seconds=60.0)
OPT2018_START = dict(init_spacing=40.0, init_jitter=0.45, init_speed=1.0)


def opt2018_config(v_flock: float, quick: bool = False):
    """The 2018 study's setting in this model at commanded speed ``v_flock`` (m/s)."""
    size = OPT2018_QUICK if quick else OPT2018_FULL
    return _config("flocking", arena_shape="square", arena_size=OPT2018_ARENA,
                       v_flock=v_flock, **size, **OPT2018_START, **OPT2018_IMPERFECTIONS)


def plan_opt2018(quick: bool, k: int) -> list[Run]:
    """One run per speed of :data:`OPT2018_SPEEDS`, flown by :data:`OPT2018_POLICY` with the
    whole-task scores.  The policy is built once here, so a spec that names no policy is
    refused before anything flies."""
    seeds = _seeds(1 if quick else min(k, 3))
    runs = [Run(f"opt2018/{v:g}", opt2018_config(v, quick), seeds, policy=OPT2018_POLICY,
                scores=True) for v in OPT2018_SPEEDS]
    build_policy(runs[0])
    return runs


def collision_ratio_of(part, a_tol: float) -> np.ndarray:
    """The collision ratio whose part of the 2018 fitness, ``F3(ratio, a_tol) = a_tol² /
    (ratio + a_tol)²`` (:func:`flockenv.metrics.rational_decay`), is ``part`` in (0, 1]."""
    part = np.asarray(part, dtype=float)
    return np.maximum(a_tol * (1.0 / np.sqrt(part) - 1.0), 0.0)


def _opt2018_speed(run: Rollout, v: float) -> dict:
    """One speed's scores, means over the seeds, beside the paper's."""
    from flockenv.metrics import FitnessTolerances

    s = run.scores
    ratio = collision_ratio_of(s["fitness_collisions"], FitnessTolerances().a_tol)
    mean = {k: float(np.mean(s[k])) for k in ("fitness", "phi_cluster", "phi", "collisions",
                                              "outside", "outside_distance", "speed_ratio")}
    parts = {k: float(np.mean(x)) for k, x in s.items() if k.startswith("fitness_")}
    return {"v_flock": v, **mean, "fitness_std": float(np.std(s["fitness"])),
            "phi_cluster_std": float(np.std(s["phi_cluster"])),
            "fitness_per_seed": [float(x) for x in s["fitness"]],
            "collision_ratio": float(ratio.mean()), **parts,
            "paper_fitness": OPT2018_PAPER_FITNESS[v],
            "paper_correlation": OPT2018_PAPER_CORRELATION.get(v)}


def opt2018_in_band(row: dict) -> dict:
    """Which of the pass criteria one speed's ``row`` meets: {criterion: bool}."""
    ok = {"no_collisions": row["collision_ratio"] < OPT2018_COLLISION_RATIO,
          "fitness": abs(row["fitness"] - row["paper_fitness"]) <= OPT2018_FITNESS_BAND}
    if row["paper_correlation"] is not None:
        ok["correlation"] = (abs(row["phi_cluster"] - row["paper_correlation"])
                             <= OPT2018_CORRELATION_BAND)
    return ok


def analyse_opt2018(runs: dict, out: Path) -> Result:
    keys = sorted(runs, key=lambda k: float(k.split("/")[1]))
    rows = [_opt2018_speed(runs[k], float(k.split("/")[1])) for k in keys]
    for row in rows:
        row["in_band"] = opt2018_in_band(row)
    speeds = np.array([r["v_flock"] for r in rows])
    first = runs[keys[0]].config
    fig = out / "opt2018.png"
    plots.sweep_with_errorbars(
        speeds, {"fitness, ours": (np.array([r["fitness"] for r in rows]),
                                   np.array([r["fitness_std"] for r in rows])),
                 "fitness, paper": (np.array([r["paper_fitness"] for r in rows]),
                                    np.zeros(len(rows))),
                 "correlation in clusters, ours": (np.array([r["phi_cluster"] for r in rows]),
                                                   np.array([r["phi_cluster_std"] for r in rows]))},
        xlabel="v_flock (m/s)", ylabel="2018 fitness, correlation",
        hline=OPT2018_PAPER_CORRELATION[4.0],
        title=f"2018 law ({OPT2018_POLICY}): "
              f"{first.n_agents} copters, {first.arena.arena_size:g} m square, "
              f"{first.max_seconds:.0f} s",
        path_out=fig)
    ok = all(all(r["in_band"].values()) for r in rows)
    paper = "; ".join(
        f"{v:g} m/s: fitness {f:.2f}"
        + (f", correlation {OPT2018_PAPER_CORRELATION[v]:.2f}" if v in OPT2018_PAPER_CORRELATION
           else "")
        for v, f in OPT2018_PAPER_FITNESS.items())
    ours = "; ".join(
        f"{r['v_flock']:g} m/s: fitness {r['fitness']:.2f}, correlation {r['phi_cluster']:.2f}, "
        f"Φ {r['phi']:.2f}, collision ratio {r['collision_ratio']:.1e} "
        f"({r['collisions']:.3f} /copter-min), outside {100 * r['outside']:.1f} % "
        f"({r['outside_distance']:.2f} m)"
        + ("" if all(r["in_band"].values()) else
           f" [out: {', '.join(c for c, y in r['in_band'].items() if not y)}]")
        for r in rows)
    return Result("opt2018", f"2018 optimised law, 100 copters, 10 min: {paper} (in band: "
                  f"collision ratio < {OPT2018_COLLISION_RATIO:g}, fitness within "
                  f"±{OPT2018_FITNESS_BAND} and correlation within ±{OPT2018_CORRELATION_BAND} "
                  "of the paper's)",
                  f"{OPT2018_POLICY}, {first.n_agents} copters, {first.max_seconds:.0f} s: {ours}",
                  ok, {"policy": OPT2018_POLICY, "speeds": rows}, fig.name)


EXPERIMENTS = {
    "fig3": (plan_fig3, analyse_fig3),
    "fig5": (plan_fig5, analyse_fig5),
    "fig6": (plan_fig6, analyse_fig6),
    "fig7": (plan_fig7, analyse_fig7),
    "fig8": (plan_fig8, analyse_fig8),
    "gap": (plan_gap, analyse_gap),
    "opt2018": (plan_opt2018, analyse_opt2018),
}


# ------------------------------------------------------------------ driver
def build_policy(run: Run):
    """The policy that flies ``run``: its ``policy`` spec, or the paper's law with its
    ``law`` parameters."""
    if run.policy is None:
        from flockenv.baselines import VasarhelyiPolicy

        return VasarhelyiPolicy(run.config, **run.law)
    from flockenv.benchmark.policies import build, contender

    return build(contender(run.policy), run.config)[0]


def execute(run: Run, progress=None) -> Rollout:
    """Fly one run with its policy (the paper's law unless it names another)."""
    from flockenv.rollout import rollout

    step = len(run.seeds) * run.config.n_agents
    return rollout(run.config, build_policy(run), run.seeds, record=run.record,
                   progress=None if progress is None else (lambda _k: progress(step)),
                   scores=run.scores)


def _execute_seed(cell) -> Rollout:
    """A Ray cell: one seed of one run."""
    run, seed = cell
    return execute(dataclasses.replace(run, seeds=[seed]))


def _fly_all(plans: dict, backend: str, address, show_progress: bool) -> dict:
    """Every run of every plan: {run key: Rollout}.  On Ray each (run, seed) is a task,
    and the per-seed results are joined back into one batch per run."""
    from flockenv.progress import Bar
    from flockenv.rollout import Rollout

    runs = [r for rs in plans.values() for r in rs]
    if backend == "local":
        total = sum(r.cost for r in runs)
        with Bar(total=total, unit=" agent-steps", unit_scale=True, disable=not show_progress,
                  desc="reproduce", file=sys.stderr, mininterval=1.0) as bar:
            return {r.key: execute(r, bar.update) for r in runs}
    from flockenv.evaluation.executor import run_cells

    cells = [(r, s) for r in runs for s in r.seeds]
    parts = iter(run_cells(_execute_seed, cells, backend, address, desc="reproduce",
                           progress=show_progress))
    return {r.key: Rollout.join([next(parts) for _ in r.seeds]) for r in runs}


def reproduce(which=("all",), quick: bool = False, out="reproduction", seeds: int | None = None,
              show_progress: bool = True, backend: str = "local", address: str | None = None) -> dict:
    """Run the experiments ``which`` (ids of :data:`EXPERIMENTS`, or "all") and write the
    figures, ``results.json`` and ``results.md`` into ``out``.  Returns the results dict.
    ``backend="ray"`` runs every (setting, seed) as a Ray task (:mod:`flockenv.evaluation.executor`);
    the numbers are identical to the local backend's."""
    from flockenv.provenance import versions

    ids = list(EXPERIMENTS) if "all" in which else list(dict.fromkeys(which))
    unknown = [i for i in ids if i not in EXPERIMENTS]
    if unknown:
        raise ValueError(f"unknown experiment(s) {unknown}; choose from {list(EXPERIMENTS)} or all")
    k = seeds if seeds is not None else (2 if quick else 5)
    if k < 1:
        raise ValueError(f"seeds must be >= 1 (got {k})")
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    plans = {i: EXPERIMENTS[i][0](quick, k) for i in ids}
    t0 = time.perf_counter()
    done = _fly_all(plans, backend, address, show_progress)
    stage = Path(tempfile.mkdtemp(prefix=".reproduce-", dir=out))
    try:
        results: dict[str, dict] = {}
        for i, runs in plans.items():
            res = EXPERIMENTS[i][1]({r.key: done[r.key] for r in runs}, stage)
            results[i] = {
                "paper": res.paper, "ours": res.ours, "in_band": bool(res.in_band),
                "values": res.values, "figure": res.figure,
                "runs": [{"key": r.key, "seeds": r.seeds, "law": r.law,
                          **({"policy": r.policy} if r.policy is not None else {}),
                          "config": r.config.to_dict(),
                          "wall_seconds": done[r.key].wall_seconds} for r in runs],
            }
        wall = time.perf_counter() - t0
        doc = {"experiments": results, "quick": quick, "seeds": k, "wall_seconds": wall,
               "backend": backend, "versions": versions(),
               "command": "flockenv reproduce " + " ".join(ids) + (" --quick" if quick else "")
                          + (f" --seeds {seeds}" if seeds is not None else "")}
        _publish(stage, out, doc)
    finally:
        shutil.rmtree(stage, ignore_errors=True)
    return doc


def _publish(stage: Path, out: Path, doc: dict) -> None:
    """Move the staged figures into ``out``, then write the results, under the marker."""
    from flockenv.provenance import write_json, write_text

    marker = out / INCOMPLETE
    write_text(marker, f"{doc['command']}: replacing this folder's results; if this file is "
                       f"still here, that was interrupted and the folder mixes two runs\n")
    for f in sorted(stage.iterdir()):
        os.replace(f, out / f.name)
    write_json(out / "results.json", doc, default=float)
    write_text(out / "results.md", markdown_table(doc))
    marker.unlink()


def markdown_table(doc: dict) -> str:
    rows = ["| id | paper | ours | in band |", "|---|---|---|---|"]
    for i, r in doc["experiments"].items():
        rows.append(f"| {i} | {r['paper']} | {r['ours']} | {'yes' if r['in_band'] else 'no'} |")
    mode = "quick" if doc["quick"] else "full"
    rows.append("")
    rows.append(f"`{doc['command']}` ({mode}, {doc['seeds']} seeds, {doc['wall_seconds']:.0f} s "
                f"on this machine)")
    return "\n".join(rows) + "\n"
