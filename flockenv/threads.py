"""How many cores the compiled loops use, and how their threads wait: one place.

numba's OpenMP pool, left to itself, takes every core and keeps its threads spinning
between parallel loops.  On a machine another process keeps busy, a spinning thread and
the thread it waits for fight that process for the same cores, and a step of 1,024 flocks
took 11 times as long as on one thread.  So, before numba starts its threads:

- **One knob**, ``FLOCKENV_THREADS``: a whole number of threads (``1`` = the serial
  builds of every loop), or ``auto`` (the default).
- ``auto`` takes, in this order: ``NUMBA_NUM_THREADS`` if set; ``OMP_NUM_THREADS`` if set
  (Ray sets it in every worker, to the CPUs the task asked for, 1 by default; batch
  schedulers set it to a job's cores); **one thread in a child process** of
  ``multiprocessing`` (a ``SubprocVecEnv`` or ``Pool`` worker: its siblings take the other
  cores); else every core.
- The pool's threads **spin only briefly** (``GOMP_SPINCOUNT``: :data:`SPIN` iterations,
  the gaps between the loops of one step) and then sleep, unless ``OMP_WAIT_POLICY`` or
  ``GOMP_SPINCOUNT`` is set.  Spinning longer is what made a busy neighbour a collapse;
  sleeping at once (``OMP_WAIT_POLICY=PASSIVE``) cost an idle machine a sixth of its speed,
  as every loop of a step woke the threads again.  Beside a busy process, a batch that
  could run across cores also times both builds of its loops and runs the faster one
  (:class:`flockenv.sim.kernels.BuildChoice`): there, that is often one thread.

  If an OpenMP runtime was started before ``import flockenv`` (torch, imported first,
  starts one) without either variable, its threads spin, so ``auto`` takes one thread.

A value that is not a positive whole number or ``auto`` is a ``ValueError`` naming the
variable.  This module imports nothing of the package; ``import flockenv`` applies it
first thing.  If numba's threads were started before (another library used them), the
pool is left as it is.

**torch** (:func:`limit_torch`): where flockenv drives torch (``flockenv train``, a
learned policy flying in ``evaluate``, ``compare``, ``simulate`` and ``benchmark``), its
threads are the count the caller chose (``TrainArgs.threads``), else the count the rules
above chose, else (``auto``: every core) one.  torch's own default is a thread per core,
spinning between operations: beside a busy process, BenchMARL's MAPPO example took 89 s an
iteration with it and 17 s on one thread, and the shipped policy acting for 10 copters
took 39 ms on two threads and 8.4 ms on one (medians of 5 rounds on a shared 2-core
machine).  Routes that flockenv does not drive (BenchMARL, TorchRL, SuperSuit, your own
stable-baselines3 script) call :func:`limit_torch` themselves, or start with
``OMP_NUM_THREADS=1``, which torch reads at import.  Importing flockenv never imports torch.
"""

from __future__ import annotations

import multiprocessing
import os
import sys

__all__ = ["VAR", "requested", "apply", "count", "describe", "limit_torch"]

#: the environment variable that sets the thread count
VAR = "FLOCKENV_THREADS"
#: how long (``GOMP_SPINCOUNT``, busy-wait iterations) a pool thread spins for the next
#: parallel loop before it sleeps: the gaps between the loops of one step, not longer
SPIN = "10000"


def _positive(name: str, value: str) -> int:
    try:
        n = int(value)
    except ValueError:
        n = 0
    if n < 1 or str(n) != value.strip():
        raise ValueError(f"{name} must be a whole number of threads >= 1 or 'auto' "
                         f"(got {value!r})")
    return n


def requested(environ=None) -> tuple:
    """``(threads, why)``: the count the rules above give (``None``: every core)."""
    env = os.environ if environ is None else environ
    given = env.get(VAR, "auto").strip()
    if given.lower() != "auto":
        return _positive(VAR, given), VAR
    for name in ("NUMBA_NUM_THREADS", "OMP_NUM_THREADS"):
        if env.get(name, "").strip():
            try:
                return _positive(name, env[name]), name
            except ValueError:
                return None, f"{name} unreadable: every core"
    if multiprocessing.parent_process() is not None:
        return 1, "a child process"
    return None, "every core"


def _started() -> bool:
    parallel = sys.modules.get("numba.np.ufunc.parallel")
    return bool(parallel is not None and getattr(parallel, "_is_initialized", False))


_CHOSEN = (None, "not applied")


def _cores() -> int:
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except (AttributeError, OSError):
        return max(1, os.cpu_count() or 1)


def _openmp_loaded() -> bool:
    """Whether an OpenMP runtime is loaded already (it read its wait policy then)."""
    try:
        with open("/proc/self/maps") as f:
            return any("libgomp" in line or "libiomp" in line for line in f)
    except OSError:  # not Linux: cannot tell, assume not
        return False


def apply() -> None:
    """Set numba's thread count and the pool's wait policy from the rules above (called
    by ``import flockenv``, before anything starts an OpenMP runtime; once)."""
    global _CHOSEN
    if _CHOSEN[1] != "not applied":
        return
    n, why = requested()
    if "OMP_WAIT_POLICY" not in os.environ and "GOMP_SPINCOUNT" not in os.environ:
        if n is None and _openmp_loaded():
            # another library (torch, imported first) started OpenMP with spinning threads
            n, why = 1, ("OpenMP was started before flockenv with spinning threads: import "
                         "flockenv first, or set OMP_WAIT_POLICY=PASSIVE, for every core")
        os.environ["GOMP_SPINCOUNT"] = SPIN  # read when the runtime starts
        os.environ.setdefault("KMP_BLOCKTIME", "0")  # (LLVM's and Intel's runtimes: sleep)
    _CHOSEN = (n, why)
    if n is None or _started():
        return
    n = min(n, _cores())
    os.environ["NUMBA_NUM_THREADS"] = str(n)  # numba reads it on import (and on reloads)
    if "numba" in sys.modules:  # imported already, its threads not started yet
        from numba.core import config
        from numba.np.ufunc import parallel

        config.NUMBA_NUM_THREADS = parallel.NUM_THREADS = n


def count() -> int:
    """The threads the compiled loops use in this process."""
    from numba.core import config

    return int(config.NUMBA_NUM_THREADS)


def describe() -> str:
    """One line: the threads in use and the rule that chose them (for logs and results)."""
    return f"{count()} thread(s) ({_CHOSEN[1]})"


def limit_torch(threads: int | None = None) -> int:
    """Set torch's CPU threads (``torch.set_num_threads``: its intra-op pool, OpenMP and MKL)
    as the module docstring says, at most the process's cores, and return the count.

    ``threads``: a count the caller chose (``TrainArgs.threads``); ``None``, the count the
    thread policy chose (``FLOCKENV_THREADS`` and the rules of ``auto``), or one where it
    chose every core.  Imports torch: call it where torch is about to be used.
    """
    if threads is None:
        apply()
        n = _CHOSEN[0] or 1
    elif isinstance(threads, bool) or not isinstance(threads, int) or threads < 1:
        raise ValueError(f"threads must be an integer >= 1 (got {threads!r})")
    else:
        n = threads
    n = min(n, _cores())
    import torch

    torch.set_num_threads(n)
    return n
