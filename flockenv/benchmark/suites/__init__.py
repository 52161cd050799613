"""The benchmark suites, one module a suite, and their registry.

A suite module holds one :class:`~flockenv.benchmark.suite.Suite`, named ``SUITE``; listing
the module in ``_MODULES`` makes its version a ``--suite`` of every command
(:func:`register_suite` does it from your own code).  A published
suite is pinned (``python -m flockenv.benchmark.pin vN > flockenv/benchmark/pins/vN.json``)
and never edited: a change is a new version, a new module.
"""

from __future__ import annotations

from flockenv.benchmark.suite import Suite
from flockenv.benchmark.suites import v1, v2

__all__ = ["SUITES", "DEFAULT_SUITE", "get_suite", "register_suite", "V1", "V2"]

_MODULES = (v1, v2)

#: version -> suite, in the order of registration
SUITES: dict[str, Suite] = {}


def register_suite(suite: Suite) -> None:
    """Make ``suite`` a ``--suite`` of every command (the built-in ones are the modules of
    ``_MODULES``; this is for a suite of your own code)."""
    if not isinstance(suite, Suite):
        raise ValueError(f"suite must be a flockenv.benchmark.suite.Suite (got {type(suite).__name__})")
    if suite.version in SUITES:
        raise ValueError(f"suite {suite.version!r} is already registered")
    SUITES[suite.version] = suite


for _m in _MODULES:
    register_suite(_m.SUITE)

V1, V2 = v1.SUITE, v2.SUITE
#: The suite ``flockenv benchmark`` flies unless told otherwise.
DEFAULT_SUITE = V2.version


def get_suite(version: str = DEFAULT_SUITE) -> Suite:
    """The suite of ``version`` (``"v1"``, ``"v2"``)."""
    if version not in SUITES:
        raise ValueError(f"--suite must be one of {list(SUITES)} (got {version!r})")
    return SUITES[version]
