"""A ``flockenv tune`` run: CMA-ES over the unit cube of :mod:`flockenv.tuning.space`,
each generation's candidates evaluated through :func:`flockenv.evaluation.executor.run_cells`,
checkpointed to ``tune.json`` after every generation, resumed by replaying the record
(see :mod:`flockenv.tuning`)."""

from __future__ import annotations

import sys
import time
from functools import partial
from pathlib import Path

import numpy as np

from flockenv.baselines import TUNED_FILE, make_policy
from flockenv.benchmark.suite import EVAL_SEED_BASE
from flockenv.benchmark.suites import V2
from flockenv.training.policy import TUNED_FORMAT
from flockenv.tuning.space import FULL, SIGMA0, Plan, _box, start, to_params, training_seeds

__all__ = ["RECORD", "evaluate", "tune"]

#: The run record's file, and the names of every file a run writes.
RECORD = "tune.json"
_OUTPUTS = (RECORD, TUNED_FILE, "convergence.png")
_FORMAT = "flockenv-tune-run/1"


# ------------------------------------------------------------------ one evaluation
def _config(name: str, seconds: float):
    """Suite v2's condition ``name``, built as the benchmark builds it, ``seconds`` long."""
    from flockenv.config import make_config

    condition = V2.conditions[V2.index(name)]
    return make_config(condition.scenario, **V2.overrides_of(condition, seconds=seconds))


def evaluate(cell) -> dict:
    """One candidate, ``(policy, params, {condition: root seeds}, seconds)``: its
    ``fitness`` (the mean 2018 fitness over every flight of the mixture; a flight whose
    fitness is not finite counts 0), the mean of each condition (``conditions``) and the
    CPU-seconds the evaluation took in the process that ran it (``cpu_seconds``)."""
    from flockenv.evaluation.fly import fly

    policy, params, seeds, seconds = cell
    t0 = time.process_time()
    per = {}
    for name, roots in seeds.items():
        if any(s >= EVAL_SEED_BASE for s in roots):
            raise ValueError(f"condition {name}: tuning flies training seeds only, below "
                             f"{EVAL_SEED_BASE} (got {roots})")
        cfg = _config(name, seconds)
        values = np.asarray(fly(cfg, make_policy(policy, cfg, **params), roots,
                                scores="task")["fitness"], dtype=float)
        per[name] = float(np.mean(np.where(np.isfinite(values), values, 0.0)))
    return {"fitness": float(np.mean(list(per.values()))), "conditions": per,
            "cpu_seconds": time.process_time() - t0}


def _evaluate_counted(cell, done) -> dict:
    """:func:`evaluate`, then ``done(1)`` (the progress bar of a run in this process)."""
    result = evaluate(cell)
    done(1)
    return result


# ------------------------------------------------------------------ the run
def _setup(policy: str, plan: Plan, seed: int) -> dict:
    """What fixes a run's search, as JSON data: a resumed run must match it."""
    import json

    setup = {"policy": policy, "box": _box(policy), "mixture": list(plan.conditions),
             "seeds": training_seeds(plan), "seconds": float(plan.seconds),
             "popsize": plan.popsize, "seed": seed, "sigma0": SIGMA0, "start": start(policy)}
    return json.loads(json.dumps(setup))


def _search(setup: dict):
    """A CMA-ES over the unit cube, from ``setup``'s start, seed and population."""
    import cma

    rng = np.random.default_rng(setup["seed"])
    options = {"seed": setup["seed"] + 1,   # cma reads 0 as "seed from the clock"
               "randn": lambda *shape: rng.standard_normal(shape),
               "bounds": [0.0, 1.0], "popsize": setup["popsize"],
               "verbose": -9, "verb_log": 0, "verb_disp": 0}
    return cma.CMAEvolutionStrategy(setup["start"], setup["sigma0"], options)


def _previous(out: Path, setup: dict, resume: bool, force: bool) -> dict | None:
    """The record a resumed run continues (None for a new run); refuses a folder that
    holds a run's files unless ``force`` or ``resume``, and a record of another setup."""
    from flockenv.training.runfolder import read_json

    if not resume:
        held = [n for n in _OUTPUTS if (out / n).exists()]
        if held and not force:
            raise ValueError(f"--out {out} already holds {', '.join(held)} (use --force to "
                             f"overwrite, or --resume to continue the run)")
        return None
    if not (out / RECORD).is_file():
        raise ValueError(f"--resume: {out} holds no {RECORD}: it is not a tune run")
    doc = read_json(out / RECORD, "tune run record")
    if not isinstance(doc, dict) or doc.get("format") != _FORMAT:
        raise ValueError(f"--resume: {out / RECORD} is not a tune run record (format "
                         f"{_FORMAT!r})")
    before = doc.get("setup") or {}
    differ = sorted(k for k in setup if before.get(k) != setup[k])
    if differ:
        raise ValueError(f"--resume: the run in {out} was made with other settings "
                         f"({', '.join(differ)}); resume it with the same policy, --quick, "
                         f"--seed and --popsize")
    return doc


def _replay(es, log: list, out: Path) -> None:
    """Tell ``es`` the recorded generations, checking it asks for the recorded candidates."""
    for g, generation in enumerate(log):
        asked = es.ask()
        if not np.array_equal(np.asarray(asked), np.asarray(generation["candidates"])):
            raise ValueError(f"--resume: generation {g + 1} of {out / RECORD} does not replay "
                             f"(another cma version, or an edited record)")
        es.tell(asked, [-f for f in generation["fitnesses"]])


def _generation(policy: str, asked, results: list, log: list, es) -> dict:
    """The record of one generation, with the best set of the run so far."""
    fitnesses = [r["fitness"] for r in results]
    best = log[-1]["best"] if log else None
    i = int(np.argmax(fitnesses))
    if best is None or fitnesses[i] > best["fitness"]:
        best = {"fitness": fitnesses[i], "params": to_params(policy, asked[i]),
                "generation": len(log) + 1}
    return {"candidates": [[float(u) for u in x] for x in asked],
            "params": [to_params(policy, x) for x in asked],
            "fitnesses": fitnesses, "conditions": [r["conditions"] for r in results],
            "median": float(np.median(fitnesses)), "best": best, "sigma": float(es.sigma),
            "cpu_seconds": float(sum(r["cpu_seconds"] for r in results))}


def _plot(log: list, path: Path, title: str) -> None:
    """Best-so-far and median fitness per generation, as a PNG written atomically."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.ticker import MaxNLocator

    from flockenv.provenance import atomic_write

    g = np.arange(1, len(log) + 1)
    fig, ax = plt.subplots(figsize=(7, 3.2))
    ax.plot(g, [x["best"]["fitness"] for x in log], marker="o", ms=3, label="best so far")
    ax.plot(g, [x["median"] for x in log], marker="o", ms=3, label="median of the generation")
    ax.set_xlabel("generation")
    ax.xaxis.set_major_locator(MaxNLocator(integer=True))
    ax.set_ylabel("2018 fitness")
    ax.set_title(title, fontsize=10)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    with atomic_write(path, "wb") as f:
        fig.savefig(f, format="png", dpi=110, bbox_inches="tight")
    plt.close(fig)


def _record(setup: dict, plan: Plan, log: list, spent: dict, complete: bool,
            stopped: dict | None = None) -> dict:
    """``tune.json``: the setup, the sizes, the versions, the time spent, the log and the
    best set."""
    import cma

    from flockenv.provenance import versions

    return {"format": _FORMAT, "complete": complete, "policy": setup["policy"],
            "setup": setup, "generations": plan.generations, "cma": cma.__version__,
            "versions": versions(), "spent": spent, "stopped": stopped,
            "best": log[-1]["best"] if log else None, "log": log}


def _spent(before: dict | None, cpu0: float, wall0: float, workers: float) -> dict:
    """CPU- and wall-seconds of the run so far: ``before`` (an earlier session's) plus this
    session's (this process's CPU time since ``cpu0``, and ``workers``, the CPU time the
    evaluations took in other processes)."""
    before = before or {"cpu_seconds": {"this_process": 0.0, "workers": 0.0}, "wall_seconds": 0.0}
    cpu = {"this_process": before["cpu_seconds"]["this_process"] + time.process_time() - cpu0,
           "workers": before["cpu_seconds"]["workers"] + workers}
    cpu["total"] = cpu["this_process"] + cpu["workers"]
    return {"cpu_seconds": cpu, "wall_seconds": before["wall_seconds"] + time.perf_counter() - wall0}


def _generation_flown(es, setup: dict, plan: Plan, run) -> tuple:
    """Ask ``es`` for a generation, evaluate it with ``run(cells)`` and tell ``es`` the
    fitnesses (CMA-ES minimises: it is told their negatives); returns (asked, results)."""
    asked = es.ask()
    policy = setup["policy"]
    results = run([(policy, to_params(policy, x), setup["seeds"], plan.seconds) for x in asked])
    es.tell(asked, [-r["fitness"] for r in results])
    return asked, results


def _write_outputs(stage: Path, doc: dict, plan: Plan) -> None:
    """The finished run's files, into the stage that publishes them together."""
    from flockenv.provenance import write_json

    write_json(stage / RECORD, doc)
    write_json(stage / TUNED_FILE, {"format": TUNED_FORMAT, "policy": doc["policy"],
                                    "params": doc["best"]["params"]})
    _plot(doc["log"], stage / "convergence.png",
          f"flockenv tune {doc['policy']}: {len(doc['log'])} generations of {plan.popsize}")


def _check_run(policy: str, seed, resume: bool, force: bool, backend: str, address) -> None:
    """The arguments of :func:`tune` that need no folder, checked before any work."""
    from flockenv.evaluation.executor import BACKENDS

    _box(policy)
    try:
        import cma  # noqa: F401  (the search itself, imported where it is used)
    except ImportError:
        raise ValueError('flockenv tune needs cma: pip install "flockenv[tune]"') from None
    if isinstance(seed, bool) or not isinstance(seed, int) or seed < 0:
        raise ValueError(f"--seed must be an integer >= 0 (got {seed!r})")
    if resume and force:
        raise ValueError("--resume and --force exclude each other")
    if backend not in BACKENDS:
        raise ValueError(f"--backend must be one of {list(BACKENDS)} (got {backend!r})")
    if address is not None and backend != "ray":
        raise ValueError("--address is only used with --backend ray")


def tune(policy: str, out, plan: Plan = FULL, seed: int = 0, resume: bool = False,
         force: bool = False, backend: str = "local", address: str | None = None,
         progress: bool = True) -> dict:
    """Tune ``policy`` (a key of :data:`BOXES`) by CMA-ES as ``plan`` says, into the folder
    ``out`` (see the module docstring); ``resume`` continues the run recorded there up to
    ``plan.generations``, ``force`` replaces one.  Returns the final ``tune.json``."""
    from flockenv.evaluation.executor import run_cells, session
    from flockenv.progress import Bar
    from flockenv.provenance import staged_folder, write_json

    _check_run(policy, seed, resume, force, backend, address)
    setup, out = _setup(policy, plan, seed), Path(out)
    cpu0, wall0, workers = time.process_time(), time.perf_counter(), 0.0
    with staged_folder(out, "--out", replaceable=_OUTPUTS) as stage:
        before = _previous(out, setup, resume, force)
        log, earlier = (list(before["log"]), before.get("spent")) if before else ([], None)
        if len(log) > plan.generations:
            raise ValueError(f"--generations must be at least the {len(log)} generations "
                             f"{out / RECORD} holds (got {plan.generations})")
        es = _search(setup)
        _replay(es, log, out)
        bar = Bar(total=plan.generations * plan.popsize, initial=len(log) * plan.popsize,
                  desc=f"tune {policy}", unit=" evaluations", disable=not progress,
                  mininterval=1.0, file=sys.stderr)
        local = backend == "local"
        fn = partial(_evaluate_counted, done=bar.update) if local else evaluate
        run = partial(run_cells, fn, backend=backend, address=address, progress=False)
        try:
            with session(backend, address):   # Ray started once for all the generations
                while len(log) < plan.generations and not es.stop():
                    asked, results = _generation_flown(es, setup, plan, run)
                    workers += 0.0 if local else sum(r["cpu_seconds"] for r in results)
                    log.append(_generation(policy, asked, results, log, es))
                    if not local:
                        bar.update(len(asked))
                    bar.set_postfix(best=f"{log[-1]['best']['fitness']:.4f}")
                    spent = _spent(earlier, cpu0, wall0, workers)
                    write_json(out / RECORD, _record(setup, plan, log, spent, complete=False))
        finally:
            bar.close()
        stopped = {str(k): str(v) for k, v in es.stop().items()} or None
        doc = _record(setup, plan, log, _spent(earlier, cpu0, wall0, workers), complete=True,
                      stopped=stopped)
        _write_outputs(stage, doc, plan)
    return doc
