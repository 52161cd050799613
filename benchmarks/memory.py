"""The memory check's estimate against what a run takes: ``python benchmarks/memory.py``.

Each row runs in a fresh process, on one thread: the package imported and its loops
compiled (or loaded) by small runs of every kind of flock the row's uses, then the row's
env is made, reset and stepped until every slot of its radio ring has been written.
*measured* is the peak resident memory of that run above what the process held before it
(the kernel's count: numba's allocations inside the loops are not seen by Python's
tracemalloc); *estimate* is :func:`flockenv.sim.memory.needed_bytes` of the simulator
and the interface stepping it, what :func:`~flockenv.sim.memory.check` holds against
the machine's memory.  Rows of a batch of one run the PettingZoo env, larger batches the
engine that the VecEnv steps (its last step kept while the next is built).

    python benchmarks/memory.py                  # the table (Linux; a few seconds a row)
    python benchmarks/memory.py --rows 3000:3000 60000:4096 --estimate-only
"""

from __future__ import annotations

import argparse
import ctypes
import gc
import json
import os
import re
import resource
import subprocess
import sys

MIB = 1024 ** 2

#: (n_agents, comm_capacity, batch size) of the default table: each peaks under 2 GB
ROWS = ((300, 300, 1), (1000, 64, 1), (1000, 1000, 1), (2000, 256, 1), (3000, 3000, 1),
        (8000, 64, 1), (100, 100, 64), (600, 32, 8), (40, 40, 512))


def _release() -> None:
    """Hand the memory freed so far back to the system (glibc keeps it otherwise, and a
    row reusing it would not be counted)."""
    try:
        ctypes.CDLL("libc.so.6").malloc_trim(0)
    except (OSError, AttributeError):
        pass


def _rss() -> int:
    """Resident memory of this process now, bytes."""
    with open("/proc/self/statm") as f:
        return int(f.read().split()[1]) * os.sysconf("SC_PAGE_SIZE")


def _peak_from_here() -> None:
    """Count the peak resident memory from now on (Linux: the kernel's high-water mark
    reset; elsewhere the peak stays the process's, which overstates a small row)."""
    try:
        with open("/proc/self/clear_refs", "w") as f:
            f.write("5")
    except OSError:
        pass


def _peak_rss() -> int:
    """The peak resident memory of this process since :func:`_peak_from_here`, bytes."""
    try:
        with open("/proc/self/status") as f:
            return int(re.search(r"VmHWM:\s+(\d+)", f.read()).group(1)) * 1024
    except (OSError, AttributeError):
        kib = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
        return kib * (1 if sys.platform == "darwin" else 1024)


def _make(n_agents: int, comm_capacity: int, batch: int):
    """The env of a row, reset: its engine and a function that steps it (zero actions)."""
    import numpy as np

    import flockenv
    from flockenv.engine import BatchedFlock

    if batch == 1:
        env = flockenv.parallel_env(n_agents=n_agents, comm_capacity=comm_capacity)
        env.reset(seed=0)
        zero = {a: np.zeros(env.action_space(a).shape, np.float32) for a in env.agents}
        return env.unwrapped.core, lambda: env.step(zero)
    engine = BatchedFlock(flockenv.make_config(n_agents=n_agents, comm_capacity=comm_capacity),
                          batch)
    last = [engine.reset(list(range(batch)))]
    zero = np.zeros((batch, n_agents, engine.D))

    def step():  # the last step kept while the next is built, as a learner keeps it
        last[0] = engine.step(zero)

    return engine, step


def estimate(engine) -> int:
    """What :func:`~flockenv.sim.memory.check` holds ``engine`` (a PettingZoo env's if a
    batch of one) to, bytes."""
    from flockenv.sim import memory

    interface = memory.Interface(obs_dim=engine.obs_dim, per_agent=engine.B == 1)
    return memory.needed_bytes(engine.sim, interface)


def measure(n_agents: int, comm_capacity: int, batch: int = 1) -> dict:
    """One row, in this process (call it in a fresh one): estimate and measured, bytes.
    The env steps until every slot of its radio ring has been written (and two more)."""
    from flockenv.sim.kernels import BuildChoice

    for n, c in ((20, 20), (150, 8), (600, 8)):  # the loops a row runs, compiled or loaded
        step = _make(n, c, min(batch, 2))[1]
        for _ in range(2 * BuildChoice.PROBES):  # (both builds, where a batch times them)
            step()
    gc.collect()
    _release()
    base = _rss()
    _peak_from_here()
    engine, step = _make(n_agents, comm_capacity, batch)
    sim = engine.sim
    for _ in range(-(-sim.ring_slots * sim.comm_ticks // sim.ticks_per_decision) + 2):
        step()
    return {"n_agents": n_agents, "comm_capacity": comm_capacity, "batch": batch,
            "estimate": estimate(engine), "measured": max(_peak_rss(), _rss()) - base}


def measure_apart(n_agents: int, comm_capacity: int, batch: int = 1) -> dict:
    """:func:`measure` in a fresh process (one thread, so no row waits on another's cores)."""
    env = {**os.environ, "FLOCKENV_THREADS": "1", "NUMBA_NUM_THREADS": "1",
           "OMP_NUM_THREADS": "1"}
    code = (f"import sys, json; sys.path.insert(0, {os.path.dirname(__file__)!r}); "
            f"import memory; print(json.dumps(memory.measure({n_agents}, {comm_capacity}, "
            f"{batch})))")
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=env,
                       check=True)
    return json.loads(r.stdout.strip().splitlines()[-1])


def estimate_only(n_agents: int, comm_capacity: int, batch: int = 1) -> dict:
    """The estimate of a row of any size (nothing large is allocated: no reset)."""
    import flockenv
    from flockenv.engine import BatchedFlock
    from flockenv.sim import memory

    os.environ[memory.LIMIT_VAR] = "1e9"  # (no size refused)
    engine = BatchedFlock(flockenv.make_config(n_agents=n_agents, comm_capacity=comm_capacity),
                          batch)
    return {"n_agents": n_agents, "comm_capacity": comm_capacity, "batch": batch,
            "estimate": estimate(engine), "measured": None}


def _row(text: str) -> tuple:
    parts = [int(x) for x in text.split(":")]
    if len(parts) not in (2, 3):
        raise argparse.ArgumentTypeError(f"a row is N:CAPACITY[:BATCH] (got {text!r})")
    return tuple(parts) if len(parts) == 3 else (*parts, 1)


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--rows", nargs="+", type=_row, default=ROWS, metavar="N:CAPACITY[:BATCH]")
    p.add_argument("--estimate-only", action="store_true",
                   help="print the estimate alone (any size: nothing is allocated)")
    args = p.parse_args(argv)
    print(f"{'n_agents':>9} {'capacity':>9} {'batch':>6} {'estimate MiB':>13} "
          f"{'measured MiB':>13} {'estimate/measured':>18}")
    for n, c, b in args.rows:
        r = estimate_only(n, c, b) if args.estimate_only else measure_apart(n, c, b)
        e, m = r["estimate"], r["measured"]
        measured, ratio = ("-", "-") if m is None else (f"{m / MIB:.0f}", f"{e / m:.2f}")
        print(f"{n:>9} {c:>9} {b:>6} {e / MIB:>13.0f} {measured:>13} {ratio:>18}", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
