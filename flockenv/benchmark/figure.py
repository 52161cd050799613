"""The benchmark's pictures: the scorecard at a glance, and rliable's performance profile."""

from __future__ import annotations

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from matplotlib.patches import Patch  # noqa: E402

from flockenv.provenance import atomic_write  # noqa: E402

__all__ = ["COLOURS", "SWEEPS", "scorecard_figure", "profile_figure", "sweep_figure"]

#: Cell colours: outcomes against the law, the law's own column, and the controls.
COLOURS = {"win": "#5aae61", "lose": "#d6604d", "tie": "#d9d9d9", "split": "#f4a582",
           "reference": "#92c5de", "control ok": "#f7f7f7", "control flagged": "#8e0152"}


def _save(fig, path) -> None:
    with atomic_write(path, "wb") as f:   # never half a picture
        fig.savefig(f, format="png", dpi=110, bbox_inches="tight")
    plt.close(fig)


def reference(doc: dict) -> str:
    """The label every policy is scored against: the law (v1), or the strongest of the
    references (a suite that scores the whole task)."""
    return doc.get("strongest_reference", doc["law"])


def _outcome(doc: dict, row: dict) -> str:
    return row["vs"][reference(doc)]["outcome"] if "vs" in row else row["vs_law"]["outcome"]


def _cell(doc: dict, c: dict, label: str) -> tuple[str, str]:
    """(colour key, text) of one cell."""
    row = doc["scores"][c["name"]][label]
    st = doc["statistics"]
    if "unable" in row:
        return "lose", "CANNOT FLY"
    phi, col = row["scores"]["phi"]["mean"], row["scores"]["collisions"]["mean"]
    text = f"Φ {phi:.2f}  c {col:.2f}"
    if "fitness" in row["scores"]:
        text = f"Φ {phi:.2f}  F {row['scores']['fitness']['mean']:.2f}"
    if c["control"] == "radio-off":
        return ("control flagged" if phi > st["radio_phi_max"] else "control ok"), text
    if c["control"] == "shared-route":
        r = row["resultant"]
        return ("control flagged" if r > st["route_resultant_max"] else "control ok"), \
            f"R {r:.2f}  Φ {phi:.2f}"
    if label == reference(doc):
        return "reference", text
    outcome = _outcome(doc, row)
    return outcome, f"{outcome.upper()}  {text}"


def scorecard_figure(doc: dict, path) -> None:
    """Conditions (rows) x policies (columns); each cell coloured by the outcome against
    the law (the law's own column: reference; the controls: flagged or not), with the
    condition's Φ and collisions per copter-minute (R, the heading resultant, for the
    shared-route control); the overall counts and flags above each column."""
    labels = [p["label"] for p in doc["policies"]]
    conditions = doc["conditions"]
    n_rows, n_cols = len(conditions), len(labels)
    fig, ax = plt.subplots(figsize=(2.0 + 2.3 * n_cols, 1.6 + 0.32 * n_rows))
    for i, c in enumerate(conditions):
        for j, label in enumerate(labels):
            key, text = _cell(doc, c, label)
            ax.add_patch(plt.Rectangle((j, i), 1, 1, facecolor=COLOURS[key], edgecolor="white", lw=1.5))
            ax.text(j + 0.5, i + 0.5, text, ha="center", va="center", fontsize=7.5,
                    color="white" if key == "control flagged" else "black")
    groups = [c["group"] for c in conditions]
    for i in range(1, n_rows):
        if groups[i] != groups[i - 1]:
            ax.axhline(i, color="0.3", lw=0.8)
    heads = []
    for label in labels:
        o = doc["overall"][label]
        if label == reference(doc):
            head = f"{label}\n(reference)"
        else:
            head = f"{label}\n{o['win']} won  {o['lose']} lost\n{o['tie']} tied  {o['split']} split"
        if o["shortcut"]:
            head += "\nSHORTCUT"
        if o.get("ignores_speed"):
            head += "\nIGNORES SPEED"
        heads.append(head)
    ax.set_xlim(0, n_cols)
    ax.set_ylim(n_rows, 0)
    ax.set_xticks(np.arange(n_cols) + 0.5, heads, fontsize=8)
    ax.xaxis.tick_top()
    ax.set_yticks(np.arange(n_rows) + 0.5, [f"{c['name']}  ({c['group']})" for c in conditions],
                  fontsize=8)
    ax.tick_params(length=0)
    for side in ax.spines.values():
        side.set_visible(False)
    handles = [Patch(facecolor=v, edgecolor="0.6", label=k) for k, v in COLOURS.items()]
    ax.legend(handles=handles, loc="upper center", bbox_to_anchor=(0.5, -0.01), ncol=4,
              fontsize=7.5, frameon=False)
    what = ("against the strongest reference, every score paired over seeds (Φ: order, F: "
            "the 2018 fitness)" if "strongest_reference" in doc else
            "against the law, paired over seeds (Φ: order, c: collisions per copter-minute)")
    ax.set_title(f"{doc['suite']['label']}{' (quick)' if doc['suite']['quick'] else ''}: {what}",
                 fontsize=9, pad=12)
    _save(fig, path)


def profile_figure(doc: dict, path) -> None:
    """rliable's performance profile of Φ (v1) or of the 2018 fitness (a suite that scores
    the whole task, over the conditions of its aggregates): the fraction of (seed, scored
    condition) runs above each threshold, with 95 % CI bands."""
    from flockenv.evaluation.stats import performance_profile

    key, name = ("fitness", "2018 fitness F") if "strongest_reference" in doc else ("phi", "Φ")
    plain = [c for c in doc["conditions"] if not c["control"]]
    if "aggregate_conditions" in doc:
        plain = [c for c in plain if c["name"] in doc["aggregate_conditions"]]
    n = doc["statistics"]["iqm_seeds"]
    labels = [p["label"] for p in doc["policies"]]
    phi = {label: np.array([c["results"][label]["per_seed"][key][:n] for c in plain]).T
           for label in labels}
    taus = np.linspace(0.0, 1.0, 101)
    profiles = performance_profile(phi, taus)
    fig, ax = plt.subplots(figsize=(6.0, 3.6))
    for label in labels:
        frac, lo, hi = profiles[label]
        (line,) = ax.plot(taus, frac, label=label, lw=1.8)
        ax.fill_between(taus, lo, hi, color=line.get_color(), alpha=0.2, lw=0)
    ax.set_xlabel(f"{name} threshold τ")
    ax.set_ylabel(f"fraction of runs with {name} > τ")
    ax.set_ylim(0, 1.02)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    ax.set_title(f"{doc['suite']['label']}: performance profile over {len(plain)} conditions "
                 f"x {n} seeds (95 % CI)", fontsize=9)
    _save(fig, path)


#: The sweeps drawn one figure each: file -> (title, x label, panels), a panel being
#: (x label, [(x, condition)]); the nominal condition is the sweep's default point.
SWEEPS = {
    "sweep_delay.png": ("radio delay", [("radio delay (s)", [
        (0.0, "delay-0"), (0.4, "nominal"), (0.5, "delay-0.5"), (1.0, "delay-1"),
        (1.5, "delay-1.5"), (2.0, "delay-2")])]),
    "sweep_size.png": ("flock size", [("copters", [
        (5, "size-5"), (10, "nominal"), (30, "size-30"), (100, "size-100")])]),
    "sweep_noise.png": ("noise", [
        ("GPS position error σ (m)", [(0.0, "gps-0"), (1.0, "nominal"), (2.0, "gps-2"),
                                      (4.0, "gps-4")]),
        ("velocity noise σ (m²/s³)", [(0.2, "nominal"), (0.8, "noise-0.8")])]),
}


def sweep_figure(doc: dict, name: str, path) -> bool:
    """One sweep of :data:`SWEEPS`: Φ and collisions against the swept value, every policy
    beside the law with 95 % CIs over seeds.  False (nothing drawn) when the run lacks a
    condition of it."""
    title, panels = SWEEPS[name]
    have = set(doc["scores"])
    if not all(c in have for _, pts in panels for _, c in pts):
        return False
    labels = [p["label"] for p in doc["policies"]
              if all("scores" in doc["scores"][c][p["label"]] for _, pts in panels for _, c in pts)]
    fig, axes = plt.subplots(2, len(panels), figsize=(4.2 * len(panels), 5.4), squeeze=False,
                             sharex="col", sharey="row", layout="constrained")
    for j, (xlabel, pts) in enumerate(panels):
        xs = [x for x, _ in pts]
        for label in labels:
            for i, key in enumerate(("phi", "collisions")):
                rows = [doc["scores"][c][label]["scores"][key] for _, c in pts]
                mean = np.array([r["mean"] for r in rows])
                err = np.array([[r["mean"] - r["lo"] for r in rows], [r["hi"] - r["mean"] for r in rows]])
                axes[i, j].errorbar(xs, mean, yerr=err, marker="o", ms=4, capsize=3, lw=1.5,
                                    label=label)
        axes[1, j].set_xlabel(xlabel)
        for ax in axes[:, j]:
            ax.grid(alpha=0.3)
        if "copters" in xlabel:
            axes[1, j].set_xscale("log")
            axes[1, j].set_xticks(xs, [str(x) for x in xs])
    axes[0, 0].set_ylabel("Φ (episode mean)")   # the rows share their y axis: labelled once
    axes[0, 0].set_ylim(-0.05, 1.02)
    axes[1, 0].set_ylabel("collisions / copter-minute")
    handles, names = axes[0, 0].get_legend_handles_labels()
    fig.legend(handles, names, loc="outside lower center", ncol=2, fontsize=8, frameon=False)
    fig.suptitle(f"{doc['suite']['label']}: {title} (95 % CI over seeds)", fontsize=10)
    _save(fig, path)
    return True
