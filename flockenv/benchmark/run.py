"""Fly every policy on every condition of a suite and score the results.

A cell is one (condition, policy): the policy flies all the condition's seeds in one
batch (:func:`flockenv.evaluation.fly.fly`).  Cells run here or as Ray tasks
(:func:`flockenv.evaluation.executor.run_cells`); the scores are computed afterwards from the
per-seed numbers alone, so both backends give the same document.
"""

from __future__ import annotations

import dataclasses
import json
import sys
import time
from functools import partial
from importlib import metadata

import numpy as np

from flockenv import scoring
from flockenv.benchmark import rule
from flockenv.evaluation import stats
from flockenv.evaluation.fly import SCORES, fly, resultant
from flockenv.benchmark.policies import build, contenders
from flockenv.benchmark.suite import CONTROL_RADIO, CONTROL_ROUTE, Suite
from flockenv.benchmark.suites import DEFAULT_SUITE, get_suite
from flockenv.provenance import versions
from flockenv.config import make_config

__all__ = ["run_benchmark", "with_references", "score", "versus_law", "versus", "score_task"]


def with_references(suite, references=None) -> Suite:
    """The published suite ``suite`` (a version or a :class:`Suite` of the same conditions),
    with ``references`` (specs) in place of its own when given."""
    s = suite if isinstance(suite, Suite) else get_suite(suite)
    if get_suite(s.version).conditions != s.conditions:
        raise ValueError(f"suite {s.version}: a run flies a published suite's conditions")
    if references is not None:
        s = dataclasses.replace(s, references=tuple(references))
    if not s.references:
        raise ValueError("references must name at least one policy (the reference)")
    return s


def _config(suite, condition, quick: bool, seconds: float | None):
    return make_config(condition.scenario, **suite.overrides_of(condition, quick, seconds))


def _cell(cell, progress=None) -> dict:
    """One (condition, policy) cell: ``(suite version, condition name, contender, seeds,
    quick, seconds, trust)`` -> the per-seed numbers, the notes and the wall time."""
    version, name, who, seeds, quick, seconds, trust = cell
    suite = get_suite(version)
    condition = suite.conditions[suite.index(name)]
    cfg = _config(suite, condition, quick, seconds)
    try:
        policy, notes = build(who, cfg, trust)
    except ValueError as e:
        if suite.scores != "task":
            raise
        # a policy that cannot fly this condition (a model of another dimension) loses it
        if progress is not None:
            progress(cfg.n_steps * len(seeds) * cfg.n_agents)
        return {"unable": str(e), "notes": [], "wall_seconds": 0.0}
    t0 = time.perf_counter()
    out = fly(cfg, policy, seeds, progress, scores=suite.scores)
    return {"per_seed": out, "notes": notes, "wall_seconds": time.perf_counter() - t0}


def run_benchmark(policies, suite: str = DEFAULT_SUITE, conditions: str | None = None,
                  quick: bool = False, seeds: int | None = None, seconds: float | None = None,
                  executor="local", trust: bool = False, progress: bool = True,
                  reuse: dict | None = None) -> dict:
    """Fly the law and ``policies`` (specs or ``(label, factory)`` pairs, see
    :mod:`flockenv.benchmark.policies`) on the conditions of ``suite`` that match
    ``conditions`` (:meth:`Suite.select`), on identical seeds, and score them
    (:func:`score`).  ``quick``: the quick subset, fewer seeds, shorter episodes;
    ``seeds`` / ``seconds`` replace every condition's seed count / episode length (for
    smoke runs; the document records them).  ``suite``: a version, or a published
    :class:`~flockenv.benchmark.suite.Suite` with other analytic references
    (``dataclasses.replace(get_suite("v2"), references=(...))``; its conditions are the
    published ones).  ``executor``: an :class:`~flockenv.evaluation.executor.Executor` or a
    backend name.  ``reuse``: a results document of an earlier run whose cells (condition,
    policy) this run would fly the same way (the same config, seeds, policy source, files of
    a model or tuned set and package versions) are taken from it instead of flown again;
    the document lists them.
    Returns the results document."""
    from flockenv.evaluation.executor import Executor, run_cells
    from flockenv.progress import Bar

    executor = Executor(executor) if isinstance(executor, str) else Executor(*executor)
    backend, address = executor

    s = with_references(suite)
    chosen = s.select(conditions, quick)
    if seconds is not None and not seconds > 0:
        raise ValueError(f"seconds must be > 0 (got {seconds})")
    refs = s.references
    who = contenders(policies, refs)
    n_refs = len(contenders([], refs))
    stats.rliable_modules()   # fail before the work when the extra is missing
    configs = {c.name: _config(s, c, quick, seconds) for c in chosen}
    seed_lists = {c.name: s.seeds_of(c, quick, seeds) for c in chosen}
    first = chosen[0]
    for w in who:   # a policy that cannot be built fails here, not after an hour
        build(w, configs[first.name], trust)
    digests = {w.label: w.digest for w in who}   # the files each policy flies from
    cells = [(s.version, c.name, w, seed_lists[c.name], quick, seconds, trust)
             for c in chosen for w in who]
    done_before = _reusable(reuse, configs, seed_lists, who, digests)
    todo = [cell for cell in cells if (cell[1], cell[2].label) not in done_before]
    t0 = time.perf_counter()
    if backend == "local":
        work = {c.name: configs[c.name].n_steps * len(seed_lists[c.name]) * configs[c.name].n_agents
                for c in chosen}
        bar = Bar(total=sum(work[c[1]] for c in todo), desc="benchmark", unit=" copter-steps",
                  unit_scale=True, disable=not progress, mininterval=1.0, file=sys.stderr)
        try:
            results = run_cells(partial(_cell, progress=bar.update), todo, "local",
                                progress=False)
        finally:
            bar.close()
    else:
        results = run_cells(_cell, todo, backend, address, desc="benchmark", progress=progress)
    wall = time.perf_counter() - t0
    flown = dict(zip([(cell[1], cell[2].label) for cell in todo], results))
    flown.update(done_before)
    doc_conditions = []
    for c in chosen:
        runs = {w.label: flown[c.name, w.label] for w in who}
        doc_conditions.append({
            "name": c.name, "group": c.group, "index": s.index(c.name), "note": c.note,
            "scenario": c.scenario, "overrides": c.overrides, "control": c.control,
            "seeds": seed_lists[c.name], "config": configs[c.name].to_dict(),
            **({"applicable": list(scoring.applicable(configs[c.name])),
                "deciding": list(scoring.deciding(configs[c.name])),
                "self_propelled": scoring.self_propelled(configs[c.name])}
               if s.scores == "task" else {}),
            "results": runs})
    doc = {
        "suite": {"name": s.name, "version": s.version, "label": s.label, "quick": quick,
                  "conditions": conditions, "seeds": seeds, "seconds": seconds,
                  "scores": s.scores, "default_seeds": s.quick_seeds if quick else s.seeds},
        "law": who[0].label,
        "references": [w.label for w in who[:n_refs]],
        "policies": [{"label": w.label, "source": w.source, "digest": digests[w.label],
                      "trained": w.trained,
                      "notes": sorted({n for c in doc_conditions
                                       for n in c["results"][w.label]["notes"]})}
                     for w in who],
        "backend": backend, "wall_seconds": wall,
        **({"reused": {"command": reuse.get("command"), "wall_seconds": reuse.get("wall_seconds"),
                       "backend": reuse.get("backend"),
                       "cells": sorted([name, label] for name, label in done_before)}}
           if done_before else {}),
        "versions": {**versions(), **_bench_versions()},
        "conditions": doc_conditions,
    }
    doc.update(score(doc))
    return doc


def _plain(data):
    """``data`` as JSON has it (tuples as lists), to compare a document read from a file
    with one made here."""
    return json.loads(json.dumps(data))


def _reusable(reuse: dict | None, configs: dict, seed_lists: dict, who, digests: dict) -> dict:
    """``{(condition, label): cell result}`` of the cells of the earlier results document
    ``reuse`` that this run would fly the same way: the same condition config and seeds, a
    policy of the same label, source and files (``digests``, :attr:`Contender.digest`), the same
    package versions (None: none)."""
    if reuse is None:
        return {}
    if reuse.get("versions") != {**versions(), **_bench_versions()}:
        raise ValueError("reuse: the earlier run was flown with other package versions "
                         f"({reuse.get('versions')}); fly it again")
    sources = {p["label"]: (p["source"], p.get("digest")) for p in reuse.get("policies", [])}
    out = {}
    for c in reuse.get("conditions", []):
        name = c["name"]
        if name not in configs or c["seeds"] != seed_lists[name] or \
                _plain(c["config"]) != _plain(configs[name].to_dict()):
            continue
        for w in who:
            res = c["results"].get(w.label)
            if res is not None and sources.get(w.label) == (w.source, digests[w.label]):
                out[name, w.label] = res
    return out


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
    """The scores of a results document (:func:`score_task` for a suite that scores the
    whole task): per condition and policy the mean and CI of each
    score and the heading resultant, against the law the paired differences and the
    outcome (:func:`flockenv.benchmark.rule.outcome`), and per policy the overall row:
    outcomes counted over the scored conditions, the IQM of Φ over them, the mean collision
    rate over them (and, for a policy, its paired difference from the law's), the controls'
    readings and the shortcut flags."""
    if doc["suite"].get("scores", "v1") == "task":
        return score_task(doc)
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


def _ci(triple) -> dict:
    return dict(zip(("mean", "lo", "hi"), triple))


def versus(a: dict, ref: dict, keys) -> dict:
    """Win rule v2: policy A against a reference on the same seeds, over the scores
    ``keys``: per score the paired differences' mean and CI and the verdict
    (:func:`flockenv.benchmark.rule.verdict`), and the outcome."""
    keys = list(keys)
    for key in keys:
        if len(a[key]) != len(ref[key]) or not len(a[key]):
            raise ValueError(f"{key}: A and the reference must have one number per seed, the "
                             f"same seeds (got {len(a[key])} and {len(ref[key])})")
    deltas = np.array([np.subtract(a[k], ref[k]) for k in keys]).T
    out = {}
    for key, ci in zip(keys, stats.mean_intervals(deltas)):
        spec = scoring.SCORE[key]
        out[key] = {**_ci(ci), "verdict": rule.verdict(ci[1:], spec.better, spec.tolerance)}
    return {"scores": out, "outcome": rule.outcome_of(v["verdict"] for v in out.values()),
            "better": [k for k in keys if out[k]["verdict"] == "better"],
            "worse": [k for k in keys if out[k]["verdict"] == "worse"]}


def _aggregate_conditions(doc: dict) -> list:
    """The scored conditions every policy flew with the run's seed count: the ones the
    aggregates (IQM, mean collisions, mean speed) are taken over."""
    labels = [p["label"] for p in doc["policies"]]
    n = doc["suite"]["seeds"] or doc["suite"]["default_seeds"]
    return [c for c in doc["conditions"] if not c["control"] and len(c["seeds"]) == n
            and not any("unable" in c["results"][label] for label in labels)]


def score_task(doc: dict) -> dict:
    """The scores of a results document of a suite that scores the whole task: per
    condition and policy the mean and CI of every score it has; against each reference the
    per-score verdicts and the outcome (:func:`versus`; a policy that could not fly the
    condition loses it); the strongest reference (the highest IQM of the 2018 fitness over
    :func:`_aggregate_conditions`; the first reference when there is none), and per policy the overall row against it: outcomes
    counted over the scored conditions, the IQMs of Φ and of the fitness, the mean
    collision rate, the mean speed over the command over the self-propelled conditions, the
    controls' readings and the flags."""
    refs = doc["references"]
    labels = [p["label"] for p in doc["policies"]]
    scored = {}
    for c in doc["conditions"]:
        rows = {}
        for label in labels:
            res = c["results"][label]
            if "unable" in res:
                rows[label] = {"unable": res["unable"]}
                continue
            per_seed = res["per_seed"]
            keys = [k for k in c["applicable"]] + sorted(k for k in per_seed
                                                         if k.startswith("fitness_"))
            table = np.array([per_seed[k] for k in keys]).T
            rows[label] = {"scores": {k: _ci(ci) for k, ci in zip(keys, stats.mean_intervals(table))},
                           "resultant": resultant(per_seed["heading"])}
        if not c["control"]:
            for label in labels:
                if "unable" in rows[label]:
                    rows[label]["vs"] = {r: {"outcome": "lose", "unable": True}
                                         for r in refs if r != label}
                    continue
                rows[label]["vs"] = {
                    r: versus(c["results"][label]["per_seed"], c["results"][r]["per_seed"],
                              c["deciding"])
                    for r in refs if r != label and "unable" not in rows[r]}
        scored[c["name"]] = rows
    plain = [c for c in doc["conditions"] if not c["control"]]
    agg = _aggregate_conditions(doc)

    def table(label, key, conds):  # (n seeds, conditions)
        return np.array([c["results"][label]["per_seed"][key] for c in conds]).T

    if agg:
        iqm = stats.iqm_interval({**{("phi", lb): table(lb, "phi", agg) for lb in labels},
                                  **{("fitness", lb): table(lb, "fitness", agg) for lb in labels}})
        crash = stats.mean_interval({lb: table(lb, "collisions", agg) for lb in labels})
        strongest = max(refs, key=lambda r: iqm["fitness", r][0])
    else:   # no condition every policy flew: no aggregate, and the first reference decides
        iqm, crash, strongest = None, None, refs[0]
    controls = {c["control"]: c["name"] for c in doc["conditions"] if c["control"]}
    overall = {}
    for label in labels:
        counts = {o: 0 for o in rule.OUTCOMES}
        unable = []
        if label != strongest:
            for c in plain:
                vs = scored[c["name"]][label]["vs"].get(strongest)
                if vs is not None:
                    counts[vs["outcome"]] += 1
                    if vs.get("unable"):
                        unable.append(c["name"])
        radio, route = controls.get(CONTROL_RADIO), controls.get(CONTROL_ROUTE)
        radio_phi = (scored[radio][label]["scores"]["phi"]["mean"]
                     if radio and "scores" in scored[radio][label] else None)
        route_r = (scored[route][label]["resultant"]
                   if route and "scores" in scored[route][label] else None)
        ratios = [scored[c["name"]][label]["scores"]["speed_ratio"]["mean"] for c in plain
                  if c["self_propelled"] and "scores" in scored[c["name"]][label]]
        speed = float(np.mean(ratios)) if ratios else None
        shortcut = rule.shortcut_flags(radio_phi, route_r)
        speed_flag = rule.speed_flags(speed)
        overall[label] = {
            **({o: counts[o] for o in rule.OUTCOMES} if label != strongest else {}),
            "unable": unable,
            "iqm_phi": _ci(iqm["phi", label]) if iqm else None,
            "iqm_fitness": _ci(iqm["fitness", label]) if iqm else None,
            "collisions": _ci(crash[label]) if crash else None, "speed_ratio": speed,
            "radio_off_phi": radio_phi, "route_resultant": route_r,
            "flags": shortcut + speed_flag, "shortcut": bool(shortcut),
            "ignores_speed": bool(speed_flag)}
    return {"scores": scored, "overall": overall, "strongest_reference": strongest,
            "aggregate_conditions": [c["name"] for c in agg],
            "statistics": {"confidence": stats.CONFIDENCE, "reps": stats.REPS,
                           "bootstrap_seed": stats.BOOTSTRAP_SEED,
                           "iqm_seeds": doc["suite"]["seeds"] or doc["suite"]["default_seeds"],
                           "radio_phi_max": rule.RADIO_PHI_MAX,
                           "route_resultant_max": rule.ROUTE_RESULTANT_MAX,
                           "speed_off_max": rule.SPEED_OFF_MAX,
                           "tolerances": {s.key: s.tolerance for s in scoring.SCORES},
                           "sample_seconds": scoring.SAMPLE_SECONDS,
                           "task_settle_fraction": scoring.TASK_SETTLE_FRACTION}}
