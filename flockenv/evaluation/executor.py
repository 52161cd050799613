"""Where independent cells of work run: in this process, or as Ray tasks.

``run_cells(fn, cells, backend="ray")`` runs ``fn(cell)`` for every cell and returns
the results in the order of ``cells``, with a progress bar over finished cells.  On
Ray each cell is a task: without ``address`` a local Ray instance is started (and
stopped afterwards), with it the cluster at that address is joined.  A task that
fails or whose worker dies is retried ``retries`` times; cells that still fail are
reported together in one error, never left out of the results.  Ray is an optional
extra (``pip install "flockenv[ray]"``).
"""

from __future__ import annotations

import contextlib
import sys
from typing import NamedTuple

__all__ = ["BACKENDS", "Executor", "run_cells", "session"]

BACKENDS = ("local", "ray")


class Executor(NamedTuple):
    """Where cells run: ``backend`` (one of :data:`BACKENDS`) and, for Ray, the
    ``address`` of a cluster to join (None: a local Ray instance)."""

    backend: str = "local"
    address: str | None = None


def _ray():
    try:
        import ray
    except ImportError:
        raise ValueError('backend "ray" needs Ray: pip install "flockenv[ray]"') from None
    return ray


def _init(ray, address: str | None) -> None:
    ray.init(address=address, include_dashboard=False, log_to_driver=False,
             configure_logging=False)


@contextlib.contextmanager
def session(backend: str = "local", address: str | None = None):
    """Ray started (or the cluster at ``address`` joined) once for a run of many
    :func:`run_cells` calls (a tuner's generations), and stopped after it, when ``backend``
    is ``"ray"`` and Ray is not running yet; nothing otherwise."""
    if backend != "ray":
        yield
        return
    ray = _ray()
    started = not ray.is_initialized()
    if started:
        _init(ray, address)
    try:
        yield
    finally:
        if started:
            ray.shutdown()


def run_cells(fn, cells: list, backend: str = "local", address: str | None = None,
              retries: int = 2, desc: str = "cells", progress: bool = True) -> list:
    from flockenv.progress import Bar

    if backend not in BACKENDS:
        raise ValueError(f"backend must be one of {list(BACKENDS)} (got {backend!r})")
    if address is not None and backend != "ray":
        raise ValueError("address is only used with backend='ray'")
    cells = list(cells)
    bar = Bar(total=len(cells), desc=desc, disable=not progress, mininterval=1.0, file=sys.stderr)
    if backend == "local":
        results = []
        for cell in cells:
            results.append(fn(cell))
            bar.update(1)
        bar.close()
        return results

    ray = _ray()
    started = not ray.is_initialized()
    if started:
        _init(ray, address)
    try:
        task = ray.remote(max_retries=retries, retry_exceptions=True)(fn)
        refs = [task.remote(cell) for cell in cells]
        where = {ref: i for i, ref in enumerate(refs)}
        results, failed, pending = [None] * len(cells), {}, list(refs)
        while pending:
            done, pending = ray.wait(pending, num_returns=1)
            for ref in done:
                try:
                    results[where[ref]] = ray.get(ref)
                except Exception as e:  # after its retries
                    failed[where[ref]] = f"{type(e).__name__}: {str(e).splitlines()[0] if str(e) else ''}"
                bar.update(1)
    finally:
        bar.close()
        if started:
            ray.shutdown()
    if failed:
        lines = "; ".join(f"cell {i} {cells[i]!r}: {why}" for i, why in sorted(failed.items()))
        raise RuntimeError(f"{len(failed)} of {len(cells)} cells failed after {retries} retries: {lines}")
    return results
