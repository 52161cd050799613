"""Progress of long work: bars that show no time left before it can be known, and a
notice when the simulator's compiled loops are about to be compiled.

The first step of a run can take seconds (numba compiles the simulator once, and
loads it from its disk cache afterwards), so a bar that divides by it promises hours.
:class:`Bar` shows rate and time left only from steps timed after the first update.
"""

from __future__ import annotations

import sys

from tqdm import tqdm

__all__ = ["Bar", "COMPILE_NOTICE", "simulator_compiled", "compile_notice"]

COMPILE_NOTICE = "compiling the simulator (once, about 20 s)"


class Bar(tqdm):
    """``tqdm`` whose rate and time left count only the steps after its first update."""

    def __init__(self, *args, **kwargs):
        self._mark = None                     # (n, time) at the first update
        super().__init__(*args, **kwargs)

    def update(self, n=1):
        shown = super().update(n)
        if self._mark is None and not self.disable:
            self._mark = (self.n, self._time())
        return shown

    @property
    def format_dict(self):
        d = super().format_dict
        if self._mark is None or self.n <= self._mark[0]:
            total = "/{total_fmt}" if d.get("total") else ""
            d["bar_format"] = ("{l_bar}{bar}| {n_fmt}" + total + " [{elapsed}, timing the first "
                               "steps{postfix}]") if d.get("total") else ("{l_bar}{n_fmt} "
                                                                          "[{elapsed}{postfix}]")
        else:
            elapsed = self._time() - self._mark[1]
            if elapsed > 0:
                d["rate"] = (self.n - self._mark[0]) / elapsed
        return d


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


def compile_notice(file=None) -> bool:
    """Print :data:`COMPILE_NOTICE` (to stderr) when the loops are not in the cache yet;
    returns whether it did."""
    if simulator_compiled():
        return False
    print(COMPILE_NOTICE, file=file or sys.stderr, flush=True)
    return True
