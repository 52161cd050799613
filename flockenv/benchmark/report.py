"""What a benchmark run leaves behind: ``results.json``, ``scorecard.md``, ``scorecard.png``
and ``profile.png``, each written whole or not at all (:mod:`flockenv.provenance`)."""

from __future__ import annotations

import math
import re
from pathlib import Path

import numpy as np

from flockenv import scoring
from flockenv.benchmark import section
from flockenv.evaluation.fly import SCORES
from flockenv.provenance import write_json, write_text

__all__ = ["OUTPUTS", "scorecard", "write_outputs", "check_out"]

OUTPUTS = ("results.json", "scorecard.md", "scorecard.png", "profile.png")
#: drawn too when the run has every condition of the sweep (not the quick subset)
SWEEP_OUTPUTS = ("sweep_delay.png", "sweep_size.png", "sweep_noise.png")
_SECTIONS = ("The win rule", "Controls and the shortcut flag", "Fairness", "The suite")
_SECTIONS_TASK = ("Win rule v2", "Controls and flags v2", "References", "Scores v2", "Fairness",
                  "Suite v2")


def check_out(out: Path, force: bool) -> None:
    """Refuse a folder that holds a previous run's files, unless ``force``."""
    existing = [n for n in OUTPUTS + SWEEP_OUTPUTS if (Path(out) / n).exists()]
    if existing and not force:
        raise ValueError(f"--out {out} already holds {', '.join(existing)} (use --force to overwrite)")


def _md(text: str) -> str:
    """The docstring's markup as markdown."""
    text = re.sub(r":\w+:`([^`]+)`", r"`\1`", text)
    return text.replace("``", "`")


def _ci(s: dict, digits: int = 2) -> str:
    return f"{s['mean']:.{digits}f} [{s['lo']:.{digits}f}, {s['hi']:.{digits}f}]"


def _episodes(conditions: list) -> str:
    """How long the episodes fly: the usual length, and the conditions that differ from it."""
    seconds = [c["config"]["max_seconds"] for c in conditions]
    usual = max(set(seconds), key=seconds.count)
    other = [f"{c['name']} {c['config']['max_seconds']:g} s" for c in conditions
             if c["config"]["max_seconds"] != usual]
    return f"episodes of {usual:g} s of flight" + (f" ({', '.join(other)})" if other else "")


def _run_line(doc: dict) -> str:
    s = doc["suite"]
    parts = [f"{len(doc['conditions'])} conditions"]
    if s["quick"]:
        parts.append("--quick")
    for key, flag in (("conditions", "--conditions"), ("seeds", "--seeds"), ("seconds", "--seconds")):
        if s[key] is not None:
            parts.append(f"{flag} {s[key]}")
    custom = s["conditions"] is not None or s["seeds"] is not None or s["seconds"] is not None
    wall = doc["wall_seconds"]
    took = f"{wall:.0f} s" if wall < 120 else f"{wall / 60:.1f} min"
    line = (", ".join(parts) + f"; {_episodes(doc['conditions'])}; flying them took {took} "
            f"of wall-clock time on the {doc['backend']} backend")
    reused = doc.get("reused")
    if reused:
        before = reused.get("wall_seconds")
        line += (f"; {len(reused['cells'])} of its (condition, policy) cells were not flown again "
                 f"but taken from an earlier run that flew them with the same configs, seeds, policies "
                 f"and package versions (`{reused['command']}`"
                 + (f", {before / 60:.1f} min on the {reused.get('backend')} backend" if before else "")
                 + ")")
    if custom:
        line += " (**not the full suite**: a smoke run; its numbers are not the suite's)"
    return line


def _cell(doc: dict, condition: dict, label: str) -> str:
    row = doc["scores"][condition["name"]][label]
    phi, col = row["scores"]["phi"]["mean"], row["scores"]["collisions"]["mean"]
    values = f"Φ {phi:.2f}, c {col:.2f}"
    kind = condition["control"]
    if kind == "radio-off":
        return values + (" — **high**" if phi > doc["statistics"]["radio_phi_max"] else "")
    if kind == "shared-route":
        r = row["resultant"]
        flag = " — **agree**" if r > doc["statistics"]["route_resultant_max"] else ""
        return f"{values}, R {r:.2f}{flag}"
    if label == doc["law"]:
        return values
    return f"**{row['vs_law']['outcome']}** {values}"


def _closing(doc: dict, lines: list, titles) -> str:
    """The scorecard ``lines`` with the sections ``titles`` of the benchmark's docstring and
    the table of the conditions after them, as one text."""
    for title in titles:
        lines += ["", f"## {title}", "", _md(section(title))]
    lines += ["", "## What each condition is", "", "| condition | group | scenario | overrides | note |",
              "|---|---|---|---|---|"]
    for c in doc["conditions"]:
        over = ", ".join(f"{k}={v}" for k, v in c["overrides"].items()) or "–"
        lines.append(f"| {c['name']} | {c['group']} | {c['scenario']} | {over} | {c['note']} |")
    return "\n".join(lines) + "\n"


def scorecard(doc: dict) -> str:
    """The scorecard of a results document, as markdown."""
    if doc["suite"].get("scores", "v1") == "task":
        return scorecard_task(doc)
    s, law = doc["suite"], doc["law"]
    labels = [p["label"] for p in doc["policies"]]
    st = doc["statistics"]
    lines = [f"# Scorecard: {s['label']}", "",
             f"{_run_line(doc)}. Policies: {', '.join(labels)}; the reference is the law "
             f"(`{law}`). Outcomes against the law on identical seeds (the win rule below); "
             f"95 % stratified-bootstrap CIs ({st['reps']} replications, rliable).", "",
             "## Overall", "",
             "| policy | won | lost | tied | split | IQM Φ [95 % CI] | collisions /copter-min "
             "[95 % CI] | collisions − the law's [95 % CI] | radio-off Φ | shared-route R | flag |",
             "|---|---|---|---|---|---|---|---|---|---|---|"]
    for label in labels:
        o = doc["overall"][label]
        counts = ["–"] * 4 if label == law else [str(o[k]) for k in ("win", "lose", "tie", "split")]
        flag = ("**shortcut**: " + "; ".join(o["flags"])) if o["shortcut"] else "–"
        radio = "–" if o["radio_off_phi"] is None else f"{o['radio_off_phi']:.2f}"
        route = "–" if o["route_resultant"] is None else f"{o['route_resultant']:.2f}"
        name = f"{label} (reference)" if label == law else label
        crash = _ci(o["collisions"], 3) if "collisions" in o else "–"
        versus = _ci(o["delta_collisions"], 3) if "delta_collisions" in o else "–"
        lines.append(f"| {name} | " + " | ".join(counts) + f" | {_ci(o['iqm_phi'])} | {crash} | "
                     f"{versus} | {radio} | {route} | {flag} |")
    lines.append("")
    lines.append(f"IQM over {st['iqm_seeds']} seeds of every scored condition; collisions: the "
                 f"mean over the same (seed, condition) runs, and its paired difference from the "
                 f"law's on the same seeds. Shortcut flag: "
                 f"radio-off Φ above {st['radio_phi_max']}, or shared-route resultant above "
                 f"{st['route_resultant_max']}.")
    notes = [(p["label"], n) for p in doc["policies"] for n in p["notes"]]
    if notes:
        lines += ["", "Notes:"] + [f"- {label}: {n}." for label, n in notes]
    lines += ["", "## Conditions", "",
              "Φ: order (eq. 10, episode mean); c: collision events per copter-minute; R: "
              "resultant of the final headings across seeds.", "",
              "| condition | group | seeds | " + " | ".join(labels) + " |",
              "|---|---|---|" + "---|" * len(labels)]
    for c in doc["conditions"]:
        seeds = c["seeds"]
        lines.append(f"| {c['name']} | {c['group']} | {seeds[0]}–{seeds[-1]} | "
                     + " | ".join(_cell(doc, c, label) for label in labels) + " |")
    keys = list(SCORES)
    heads = [" ".join(part for part in SCORES[k][:2] if part) for k in keys]
    lines += ["", "## Scores (mean [95 % CI] over seeds)", "",
              "| condition | policy | " + " | ".join(heads) + " | R |",
              "|---|---|" + "---|" * (len(keys) + 1)]
    for c in doc["conditions"]:
        for label in labels:
            row = doc["scores"][c["name"]][label]
            lines.append(f"| {c['name']} | {label} | "
                         + " | ".join(_ci(row["scores"][k]) for k in keys)
                         + f" | {row['resultant']:.2f} |")
    return _closing(doc, lines, _SECTIONS)


def write_outputs(doc: dict, out, command: str | None = None) -> list[Path]:
    """Write the run's files into the folder ``out`` (checked beforehand); returns them."""
    from flockenv.benchmark.figure import profile_figure, scorecard_figure, sweep_figure

    out = Path(out)
    record = {"command": command, **doc} if command else doc
    write_json(out / "results.json", record, default=float)
    write_text(out / "scorecard.md", scorecard(doc))
    scorecard_figure(doc, out / "scorecard.png")
    profile_figure(doc, out / "profile.png")
    swept = [n for n in SWEEP_OUTPUTS if sweep_figure(doc, n, out / n)]
    return [out / n for n in OUTPUTS + tuple(swept)]


def _short(key: str) -> str:
    return scoring.SCORE[key].heading


def _value(x: float) -> str:
    return f"{x:.3f}" if abs(x) < 10 else f"{x:.1f}"


def _task_cell(doc: dict, condition: dict, label: str) -> str:
    row = doc["scores"][condition["name"]][label]
    if "unable" in row:
        return "**lose**: cannot fly it"
    sc = row["scores"]
    values = f"Φ {sc['phi']['mean']:.2f}, F {sc['fitness']['mean']:.2f}"
    kind = condition["control"]
    if kind == "radio-off":
        return values + (" — **high**" if sc["phi"]["mean"] > doc["statistics"]["radio_phi_max"] else "")
    if kind == "shared-route":
        r = row["resultant"]
        return f"{values}, R {r:.2f}" + (" — **agree**" if r > doc["statistics"]["route_resultant_max"] else "")
    ref = doc["strongest_reference"]
    if label == ref:
        return values
    vs = row["vs"][ref]
    why = []
    if vs["better"]:
        why.append("better: " + ", ".join(map(_short, vs["better"])))
    if vs["worse"]:
        why.append("worse: " + ", ".join(map(_short, vs["worse"])))
    return f"**{vs['outcome']}** {values}" + (f" ({'; '.join(why)})" if why else "")


def _verdict(doc: dict) -> list[str]:
    ref = doc["strongest_reference"]
    o_ref = doc["overall"][ref]
    if o_ref["iqm_fitness"] is None:
        lines = [f"**Verdict.** No scored condition was flown by every policy, so there is no "
                 f"aggregate; the reference is the first named, `{ref}`."]
    else:
        lines = [f"**Verdict.** The strongest analytic reference is `{ref}` (IQM 2018 fitness "
                 f"{_ci(o_ref['iqm_fitness'])}; the references: "
                 + ", ".join(f"`{r}` {doc['overall'][r]['iqm_fitness']['mean']:.2f}"
                             for r in doc["references"]) + ")."]
    n = len([c for c in doc["conditions"] if not c["control"]])
    for p in doc["policies"]:
        label = p["label"]
        if label == ref:
            continue
        o = doc["overall"][label]
        line = (f"`{label}` against it: won {o['win']}, lost {o['lose']}, tied {o['tie']}, "
                f"split {o['split']} of {n} scored conditions")
        if o["unable"]:
            line += f" (it cannot fly {', '.join(o['unable'])}: lost)"
        line += "; " + ("flagged: " + "; ".join(o["flags"]) if o["flags"] else "no flag") + "."
        lines.append(line)
    return lines


def _score_table(doc: dict) -> list[str]:
    st = doc["statistics"]
    lines = ["| score | better | tolerance | decides | what it is |", "|---|---|---|---|---|"]
    for sc in scoring.SCORES:
        unit = f" {sc.unit}" if sc.unit else ""
        better = {1: "higher", -1: "lower", 0: "neither"}[sc.better]
        lines.append(f"| {sc.heading} (`{sc.key}`) | {better} | "
                     f"{st['tolerances'][sc.key]:g}{unit} | {'yes' if sc.decides else 'no'} | "
                     f"{sc.doc} |")
    return lines


def _seed_rows(doc: dict) -> list[str]:
    """The training seeds of each recipe flown by two or more policies, side by side, and
    the median over them of every number (a claim about a recipe holds for its median
    seed, not its best)."""
    groups: dict[str, list] = {}
    for p in doc["policies"]:
        t = p.get("trained")
        if t and p["label"] not in doc["references"]:
            groups.setdefault((t["recipe"], t.get("setup")), []).append((t["seed"], p["label"]))
    groups = {k: sorted(v) for k, v in groups.items() if len(v) >= 2}
    if not groups:
        return []
    keys = ("win", "lose", "tie", "split")
    lines = ["", "## Training seeds", "",
             "Each recipe flown with more than one training seed (the same arguments but the "
             "seed), and the median over its seeds of each number.", "",
             "| recipe | training seed | policy | won | lost | tied | split | IQM Φ | IQM 2018 "
             "fitness | collisions /copter-min | speed / command | radio-off Φ | shared-route R |",
             "|---|---|---|---|---|---|---|---|---|---|---|---|---|"]

    def numbers(o):
        agg = ([o["iqm_phi"]["mean"], o["iqm_fitness"]["mean"], o["collisions"]["mean"]]
               if o["iqm_phi"] is not None else [math.nan] * 3)
        return ([float(o[k]) for k in keys] + agg
                + [math.nan if o[k] is None else o[k]
                   for k in ("speed_ratio", "radio_off_phi", "route_resultant")])

    def text(values):
        fmt = ["{:g}"] * 4 + ["{:.2f}", "{:.2f}", "{:.3f}", "{:.2f}", "{:.2f}", "{:.2f}"]
        return " | ".join("–" if math.isnan(v) else f.format(v) for f, v in zip(fmt, values))

    for (recipe, _), members in groups.items():
        table = []
        for seed, label in members:
            row = numbers(doc["overall"][label])
            table.append(row)
            lines.append(f"| {recipe} | {seed} | {label} | {text(row)} |")
        median = [float(np.median([r[i] for r in table])) for i in range(len(table[0]))]
        lines.append(f"| {recipe} | **median of {len(members)}** | – | {text(median)} |")
    return lines


def scorecard_task(doc: dict) -> str:
    """The scorecard of a suite that scores the whole task, as markdown."""
    s, ref = doc["suite"], doc["strongest_reference"]
    labels = [p["label"] for p in doc["policies"]]
    st = doc["statistics"]
    lines = [f"# Scorecard: {s['label']}", "",
             f"{_run_line(doc)}. Policies: {', '.join(labels)}; references: "
             f"{', '.join(doc['references'])}. Outcomes against the strongest reference on "
             f"identical seeds, every deciding score of a condition paired over seeds (win rule "
             f"v2 below); 95 % stratified-bootstrap CIs ({st['reps']} replications, rliable).", "",
             *_verdict(doc), "",
             "## Overall", "",
             "| policy | won | lost | tied | split | IQM Φ [95 % CI] | IQM 2018 fitness [95 % CI] "
             "| collisions /copter-min [95 % CI] | speed / command | radio-off Φ | shared-route R "
             "| flags |",
             "|---|---|---|---|---|---|---|---|---|---|---|---|"]
    for label in labels:
        o = doc["overall"][label]
        counts = ["–"] * 4 if label == ref else [str(o[k]) for k in ("win", "lose", "tie", "split")]
        name = (f"{label} (strongest reference)" if label == ref else
                f"{label} (reference)" if label in doc["references"] else label)
        speed = "–" if o["speed_ratio"] is None else f"{o['speed_ratio']:.2f}"
        radio = "–" if o["radio_off_phi"] is None else f"{o['radio_off_phi']:.2f}"
        route = "–" if o["route_resultant"] is None else f"{o['route_resultant']:.2f}"
        flags = "; ".join(f"**{f}**" for f in o["flags"]) or "–"
        aggregates = ([_ci(o["iqm_phi"]), _ci(o["iqm_fitness"]), _ci(o["collisions"], 3)]
                      if o["iqm_phi"] is not None else ["–"] * 3)
        lines.append(f"| {name} | " + " | ".join(counts + aggregates) + f" | {speed} | {radio} | "
                     f"{route} | {flags} |")
    lines += ["", f"Aggregates over {len(doc['aggregate_conditions'])} scored conditions x "
              f"{st['iqm_seeds']} seeds (those every policy flew with the run's seed count); speed "
              f"/ command: the mean over the self-propelled scored conditions. Flags: radio-off Φ "
              f"above {st['radio_phi_max']}, shared-route resultant above "
              f"{st['route_resultant_max']}, speed more than {st['speed_off_max']:.0%} off the "
              "command."]
    notes = [(p["label"], n) for p in doc["policies"] for n in p["notes"]]
    if notes:
        lines += ["", "Notes:"] + [f"- {label}: {n}." for label, n in notes]
    lines += _seed_rows(doc)
    lines += ["", "## Conditions", "",
              f"Against `{ref}`. Φ: order (eq. 10); F: the 2018 fitness; R: resultant of the "
              "final headings across seeds; better/worse: the deciding scores outside their "
              "tolerance.", "",
              "| condition | group | seeds | deciding scores | " + " | ".join(labels) + " |",
              "|---|---|---|---|" + "---|" * len(labels)]
    for c in doc["conditions"]:
        seeds = c["seeds"]
        deciding = ", ".join(map(_short, c["deciding"])) if not c["control"] else "control"
        lines.append(f"| {c['name']} | {c['group']} | {seeds[0]}–{seeds[-1]} | {deciding} | "
                     + " | ".join(_task_cell(doc, c, label) for label in labels) + " |")
    keys = list(scoring.SCORE_KEYS)
    lines += ["", "## Scores (mean [95 % CI] over seeds; – where a condition has no such score)", "",
              "| condition | policy | " + " | ".join(_short(k) for k in keys) + " |",
              "|---|---|" + "---|" * len(keys)]
    for c in doc["conditions"]:
        for label in labels:
            row = doc["scores"][c["name"]][label]
            if "unable" in row:
                lines.append(f"| {c['name']} | {label} | cannot fly it: {row['unable']} |"
                             + " |" * (len(keys) - 1))
                continue
            sc = row["scores"]
            cells = [f"{_value(sc[k]['mean'])} [{_value(sc[k]['lo'])}, {_value(sc[k]['hi'])}]"
                     if k in sc else "–" for k in keys]
            lines.append(f"| {c['name']} | {label} | " + " | ".join(cells) + " |")
    lines += ["", "## The scores and their tolerances", "", *_score_table(doc)]
    return _closing(doc, lines, _SECTIONS_TASK)
