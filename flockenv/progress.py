"""Progress of long work: bars that show no time left before it can be known, and a
notice when the simulator's compiled loops are about to be compiled.

The first run of a command compiles the simulator's loops with numba (one to two
minutes on 2 cores, :data:`COMPILE_SECONDS`; later runs load them from numba's disk
cache), and a run of many settings (``flockenv reproduce``) compiles more of them as it
meets new ones, in the middle of its bar.  A bar that divided by that time would promise
hours, so :class:`Bar` shows rate and time left only from the steps timed after its first
update, and leaves out of their time every second numba spent compiling
(:func:`compile_seconds`).
"""

from __future__ import annotations

import functools
import math
import sys
import time

from tqdm import tqdm

__all__ = ["Bar", "COMPILE_NOTICE", "COMPILE_SECONDS", "compile_seconds", "simulator_compiled",
           "compile_notice"]

#: What the notice names: numba compiles these loops of the simulator to machine code.
COMPILE_NOTICE = ("numba is compiling the simulator's loops (flight, radio, neighbour search, "
                  "observations, rewards) to machine code")
#: How long that takes from an empty cache (``NUMBA_CACHE_DIR`` a new folder), in seconds,
#: by the work that needs them: the CPU time of the cold run less that of the warm one (one
#: core compiles), on a 2-core machine that other work kept busy (load 4 to 14), where
#: compiling takes longer than on an idle one (idle, the same machine compiled the
#: reproduction's in about 75 s and the benchmark's in 49 s).  ``flight``: one episode of
#: ``flocking`` (``flockenv evaluate zero``: the loops every command flies with; the law and
#: learned policies add a few); ``reproduce``: ``flockenv reproduce all --quick``, which
#: meets more (the radio of larger flocks, the law); ``benchmark``: ``flockenv benchmark
#: vasarhelyi --quick``.
COMPILE_SECONDS = {"flight": 55, "reproduce": 128, "benchmark": 61}

_now = time.perf_counter   # the compile clock's time (a test's own clock replaces it)


class Bar(tqdm):
    """``tqdm`` whose rate and time left count only the steps after its first update,
    and only the time of theirs that numba did not spend compiling."""

    def __init__(self, *args, **kwargs):
        self._mark = None                     # (n, time, compile seconds) at the first update
        self._paced = None                    # pace(): (steps, seconds) of whole rounds
        super().__init__(*args, **kwargs)

    def update(self, n=1):
        shown = super().update(n)
        if self._mark is None and not self.disable:
            self._mark = (self.n, self._time(), compile_seconds())
        return shown

    def pace(self) -> None:
        """Work that comes in rounds of steps and then a pause (PPO: a rollout, then the
        update that learns from it): call this as each round starts, and rate and time left
        count whole rounds only, the steps and time from the first call to the latest
        (nothing is shown before one round is whole)."""
        if self.disable:
            return
        now = (self.n, self._time(), compile_seconds())
        if self._paced is None:
            self._mark, self._paced = now, (0, 0.0)
        else:
            n0, t0, c0 = self._mark
            self._paced = (now[0] - n0, (now[1] - t0) - (now[2] - c0))

    def _timed(self) -> tuple[float, float]:
        """(steps, seconds) since the first update (or of whole rounds, once paced), less
        the seconds spent compiling."""
        if self._paced is not None:
            return self._paced
        if self._mark is None:
            return 0, 0.0
        n0, t0, c0 = self._mark
        return self.n - n0, (self._time() - t0) - (compile_seconds() - c0)

    @property
    def format_dict(self):
        d = super().format_dict
        steps, seconds = self._timed()
        if steps > 0 and seconds > 0:
            d["rate"] = steps / seconds
        else:
            total = "/{total_fmt}" if d.get("total") else ""
            d["bar_format"] = ("{l_bar}{bar}| {n_fmt}" + total + " [{elapsed}, timing the first "
                               "steps{postfix}]") if d.get("total") else ("{l_bar}{n_fmt} "
                                                                          "[{elapsed}{postfix}]")
        return d


def compile_seconds() -> float:
    """Seconds numba has spent compiling in this process since the first call (loading a
    compiled loop from the disk cache is not compiling), counting a compile under way."""
    return _compile_clock().seconds()


@functools.lru_cache(maxsize=None)
def _compile_clock():
    """The listener of numba's ``numba:compile`` events (registered once, at the first
    call); a compile within a compile counts once."""
    from numba.core import event

    class Clock(event.Listener):
        def __init__(self):
            self.done, self.depth, self.since = 0.0, 0, 0.0

        def on_start(self, _event):
            if self.depth == 0:
                self.since = _now()
            self.depth += 1

        def on_end(self, _event):
            self.depth -= 1
            if self.depth == 0:
                self.done += _now() - self.since

        def seconds(self) -> float:
            return self.done + (_now() - self.since if self.depth else 0.0)

    clock = Clock()
    event.register("numba:compile", clock)
    return clock


def simulator_compiled() -> bool:
    """Whether numba's cache holds the simulator's compiled loops: False when none of
    the serial builds of the loops of ``flockenv.sim.kernels`` has a valid cache index (a
    first run, or a new version of the source), True otherwise (or when numba's cache
    cannot be read)."""
    try:
        from numba.core.registry import CPUDispatcher

        from flockenv.sim import kernels

        loops = [f for f in kernels.BUILDS[0] if isinstance(f, CPUDispatcher)]
        return not loops or any(f._cache._cache_file._load_index() for f in loops)
    except Exception:   # numba's cache internals: never let them stop the work
        return True


def compile_notice(work: str = "flight", file=None) -> bool:
    """Print :data:`COMPILE_NOTICE` and how long ``work`` (a key of
    :data:`COMPILE_SECONDS`) takes to compile, to stderr, when the loops are not in the
    cache yet; returns whether it did."""
    seconds = COMPILE_SECONDS[work]
    if simulator_compiled():
        return False
    print(f"{COMPILE_NOTICE}: once, about {_about(seconds)} on 2 busy cores (less on idle "
          f"ones); later runs load them from numba's cache", file=file or sys.stderr, flush=True)
    return True


def _about(seconds: float) -> str:
    """``"20 s"``, ``"1 min"``, ``"2.5 min"``: a duration to the nearest 10 s, or from
    55 s on to the nearest half minute."""
    if seconds < 55:
        return f"{math.floor(seconds / 10 + 0.5) * 10} s"
    return f"{math.floor(seconds / 30 + 0.5) / 2:g} min"
