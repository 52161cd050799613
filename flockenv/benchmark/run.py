"""Fly every policy on every condition of a suite and score the results.

A cell is one (condition, policy): the policy flies all the condition's seeds in one
batch (:func:`flockenv.benchmark.fly.fly`).  Cells run here or as Ray tasks
(:func:`flockenv.app.backends.run_cells`); the scores are computed afterwards from the
per-seed numbers alone, so both backends give the same document.
"""

from __future__ import annotations

import sys
import time
from functools import partial
from importlib import metadata

import numpy as np

from flockenv.benchmark import rule, stats
from flockenv.benchmark.fly import SCORES, fly, resultant
from flockenv.benchmark.policies import LAW, build, contenders
from flockenv.benchmark.suite import CONTROL_RADIO, CONTROL_ROUTE, get_suite
from flockenv.provenance import versions
from flockenv.scenarios import make_config

__all__ = ["run_benchmark", "score", "versus_law"]


def _config(suite, condition, quick: bool, seconds: float | None):
    return make_config(condition.scenario, **suite.overrides_of(condition, quick, seconds))


def _cell(cell, progress=None) -> dict:
    """One (condition, policy) cell: ``(suite version, condition name, contender, seeds,
    quick, seconds, trust)`` -> the per-seed numbers, the notes and the wall time."""
    version, name, who, seeds, quick, seconds, trust = cell
    suite = get_suite(version)
    condition = suite.conditions[suite.index(name)]
    cfg = _config(suite, condition, quick, seconds)
    policy, notes = build(who, cfg, trust)
    t0 = time.perf_counter()
    out = fly(cfg, policy, seeds, progress)
    return {"per_seed": out, "notes": notes, "wall_seconds": time.perf_counter() - t0}


def run_benchmark(policies, suite: str = "v1", conditions: str | None = None,
                  quick: bool = False, seeds: int | None = None, seconds: float | None = None,
                  backend: str = "local", address: str | None = None, trust: bool = False,
                  progress: bool = True) -> dict:
    """Fly the law and ``policies`` (specs or ``(label, factory)`` pairs, see
    :mod:`flockenv.benchmark.policies`) on the conditions of ``suite`` that match
    ``conditions`` (:meth:`Suite.select`), on identical seeds, and score them
    (:func:`score`).  ``quick``: the quick subset, fewer seeds, shorter episodes;
    ``seeds`` / ``seconds`` replace every condition's seed count / episode length (for
    smoke runs; the document records them).  Returns the results document."""
    from flockenv.app.backends import run_cells
    from flockenv.progress import Bar

    s = get_suite(suite)
    chosen = s.select(conditions, quick)
    if seconds is not None and not seconds > 0:
        raise ValueError(f"seconds must be > 0 (got {seconds})")
    who = contenders(policies)
    stats.rliable_modules()   # fail before the work when the extra is missing
    configs = {c.name: _config(s, c, quick, seconds) for c in chosen}
    seed_lists = {c.name: s.seeds_of(c, quick, seeds) for c in chosen}
    first = chosen[0]
    for w in who:   # a policy that cannot be built fails here, not after an hour
        build(w, configs[first.name], trust)
    cells = [(s.version, c.name, w, seed_lists[c.name], quick, seconds, trust)
             for c in chosen for w in who]
    t0 = time.perf_counter()
    if backend == "local":
        work = {c.name: configs[c.name].n_steps * len(seed_lists[c.name]) * configs[c.name].n_agents
                for c in chosen}
        bar = Bar(total=sum(work[c[1]] for c in cells), desc="benchmark", unit=" copter-steps",
                  unit_scale=True, disable=not progress, mininterval=1.0, file=sys.stderr)
        try:
            results = run_cells(partial(_cell, progress=bar.update), cells, "local",
                                progress=False)
        finally:
            bar.close()
    else:
        results = run_cells(_cell, cells, backend, address, desc="benchmark", progress=progress)
    wall = time.perf_counter() - t0
    done = iter(results)
    doc_conditions = []
    for c in chosen:
        runs = {w.label: next(done) for w in who}
        doc_conditions.append({
            "name": c.name, "group": c.group, "index": s.index(c.name), "note": c.note,
            "scenario": c.scenario, "overrides": c.overrides, "control": c.control,
            "seeds": seed_lists[c.name], "config": configs[c.name].to_dict(),
            "results": runs})
    doc = {
        "suite": {"name": s.name, "version": s.version, "label": s.label, "quick": quick,
                  "conditions": conditions, "seeds": seeds, "seconds": seconds},
        "law": who[0].label,
        "policies": [{"label": w.label, "source": w.source,
                      "notes": sorted({n for c in doc_conditions
                                       for n in c["results"][w.label]["notes"]})}
                     for w in who],
        "backend": backend, "wall_seconds": wall,
        "versions": {**versions(), **_bench_versions()},
        "conditions": doc_conditions,
    }
    doc.update(score(doc))
    return doc


def _bench_versions() -> dict:
    out = {}
    for name in ("rliable", "arch", "pandas"):
        try:
            out[name] = metadata.version(name)
        except metadata.PackageNotFoundError:
            pass
    return out


def versus_law(a: dict, law: dict) -> dict:
    """Policy A against the law on the same seeds, by the win rule: the per-seed
    differences of ``phi`` and ``collisions`` (lists in ``a`` and ``law``, seed by seed),
    the mean and CI of each, and the outcome."""
    for key in ("phi", "collisions"):
        if len(a[key]) != len(law[key]) or not len(a[key]):
            raise ValueError(f"{key}: A and the law must have one number per seed, the same "
                             f"seeds (got {len(a[key])} and {len(law[key])})")
    deltas = np.array([np.subtract(a[k], law[k]) for k in ("phi", "collisions")]).T
    dphi, dc = stats.mean_intervals(deltas)
    return {"delta_phi": dict(zip(("mean", "lo", "hi"), dphi)),
            "delta_collisions": dict(zip(("mean", "lo", "hi"), dc)),
            "outcome": rule.outcome(dphi[1:], dc[1:])}


def score(doc: dict) -> dict:
    """The scores of a results document: per condition and policy the mean and CI of each
    score and the heading resultant, against the law the paired differences and the
    outcome (:func:`flockenv.benchmark.rule.outcome`), and per policy the overall row:
    outcomes counted over the scored conditions, the IQM of Φ over them, the mean collision
    rate over them (and, for a policy, its paired difference from the law's), the controls'
    readings and the shortcut flags."""
    law = doc["law"]
    labels = [p["label"] for p in doc["policies"]]
    keys = list(SCORES)
    scored, overall = {}, {}
    for c in doc["conditions"]:
        rows = {}
        base = c["results"][law]["per_seed"]
        for label in labels:
            per_seed = c["results"][label]["per_seed"]
            table = np.array([per_seed[k] for k in keys]).T
            row = {"scores": {k: dict(zip(("mean", "lo", "hi"), ci))
                              for k, ci in zip(keys, stats.mean_intervals(table))},
                   "resultant": resultant(per_seed["heading"])}
            if label != law:
                row["vs_law"] = versus_law(per_seed, base)
            rows[label] = row
        scored[c["name"]] = rows
    plain = [c for c in doc["conditions"] if not c["control"]]
    n = min(len(c["seeds"]) for c in plain)
    def table(label, key):  # (n seeds, scored conditions)
        return np.array([c["results"][label]["per_seed"][key][:n] for c in plain]).T

    iqm = stats.iqm_interval({label: table(label, "phi") for label in labels})
    # collisions overall: each policy's mean over the scored conditions, and its paired
    # difference from the law's (the same seeds), with stratified-bootstrap CIs
    collisions = {label: table(label, "collisions") for label in labels}
    crash = stats.mean_interval({**collisions, **{
        ("delta", label): collisions[label] - collisions[law] for label in labels if label != law}})
    controls = {c["control"]: c["name"] for c in doc["conditions"] if c["control"]}
    for label in labels:
        counts = {o: 0 for o in rule.OUTCOMES}
        if label != law:
            for c in plain:
                counts[scored[c["name"]][label]["vs_law"]["outcome"]] += 1
        radio = controls.get(CONTROL_RADIO)
        route = controls.get(CONTROL_ROUTE)
        radio_phi = scored[radio][label]["scores"]["phi"]["mean"] if radio else None
        route_r = scored[route][label]["resultant"] if route else None
        flags = rule.shortcut_flags(radio_phi, route_r)
        overall[label] = {**({o: counts[o] for o in rule.OUTCOMES} if label != law else {}),
                          "iqm_phi": dict(zip(("mean", "lo", "hi"), iqm[label])),
                          "collisions": dict(zip(("mean", "lo", "hi"), crash[label])),
                          **({"delta_collisions": dict(zip(("mean", "lo", "hi"),
                                                           crash["delta", label]))}
                             if label != law else {}),
                          "radio_off_phi": radio_phi, "route_resultant": route_r,
                          "flags": flags, "shortcut": bool(flags)}
    return {"scores": scored, "overall": overall,
            "statistics": {"confidence": stats.CONFIDENCE, "reps": stats.REPS,
                           "bootstrap_seed": stats.BOOTSTRAP_SEED, "iqm_seeds": n,
                           "radio_phi_max": rule.RADIO_PHI_MAX,
                           "route_resultant_max": rule.ROUTE_RESULTANT_MAX}}
