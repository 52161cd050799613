"""A published suite is pinned: the digest of every condition's resolved config.

A suite's table names each condition by a scenario and the overrides in which it differs
from it, so a new default, or a change to a scenario, would change what a published
condition flies without a line of the table changing.  :func:`digests` resolves every
condition as the benchmark flies it (:meth:`Suite.overrides_of` over its scenario, the
full run and the ``--quick`` one) and hashes the validated config with the seeds and the
episode length; ``pins/<version>.json`` holds the digests of each published suite, and
the tests hold the two equal.  A change that alters a published suite is therefore a new
suite version, never a silent edit of the old one.

``python -m flockenv.benchmark.pin v1`` prints a suite's digests as that file holds them
(for a new suite's pin file; a published one is never rewritten).
"""

from __future__ import annotations

import argparse
import hashlib
import json
from pathlib import Path

from flockenv.benchmark.suite import Suite
from flockenv.benchmark.suites import get_suite
from flockenv.config import make_config

__all__ = ["resolved", "digests", "pinned", "PIN_FOLDER"]

#: Where the digests of the published suites are kept (installed with the package).
PIN_FOLDER = Path(__file__).with_name("pins")


def resolved(suite: Suite, name: str, quick: bool = False) -> dict:
    """What condition ``name`` of ``suite`` flies: its validated config (as
    ``FlockConfig.to_dict`` gives it), its evaluation seeds and its episode length."""
    condition = suite.conditions[suite.index(name)]
    cfg = make_config(condition.scenario, **suite.overrides_of(condition, quick))
    return {"config": cfg.to_dict(), "seeds": suite.seeds_of(condition, quick),
            "seconds": suite.seconds_of(condition, quick)}


def _digest(doc: dict) -> str:
    text = json.dumps(doc, sort_keys=True, separators=(",", ":"), allow_nan=False)
    return hashlib.sha256(text.encode()).hexdigest()


def digests(suite: Suite) -> dict:
    """``{condition: {"full": sha256, "quick": sha256}}``; ``"quick"`` only for the
    conditions of the ``--quick`` subset and the controls, which it always flies."""
    out = {}
    for c in suite.conditions:
        out[c.name] = {"full": _digest(resolved(suite, c.name))}
        if c.quick or c.control:
            out[c.name]["quick"] = _digest(resolved(suite, c.name, quick=True))
    return out


def pinned(version: str) -> dict:
    """The digests recorded for suite ``version`` when it was published."""
    path = PIN_FOLDER / f"{version}.json"
    if not path.is_file():
        raise ValueError(f"suite {version} has no pin file ({path})")
    return json.loads(path.read_text())["digests"]


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m flockenv.benchmark.pin",
                                description="print a suite's digests as its pin file holds them")
    p.add_argument("version", help="the suite version, e.g. v1")
    args = p.parse_args(argv)
    suite = get_suite(args.version)
    print(json.dumps({"suite": suite.label, "digests": digests(suite)}, indent=1))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
