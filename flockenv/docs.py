"""The documentation's tables, made from the registries: observation fields, reward terms,
scenarios.  The README and the env's docstring show these, so each fact is written once.

    python -m flockenv.docs README.md           rewrite the README's generated tables
    python -m flockenv.docs README.md --check   exit 1 if they are out of date
"""

from __future__ import annotations

import argparse
import dataclasses
import re
import sys
from pathlib import Path

from flockenv.config import RewardConfig
from flockenv.scenarios import (list_scenarios, param_specs, scenario_defaults, scenario_description,
                                scenario_task)
from flockenv.task.fields import FIELDS
from flockenv.task.terms import TERMS

__all__ = ["observation_table", "reward_table", "scenario_table", "TABLES", "update"]


def _size(size) -> str:
    return str(size).replace("*", "·")


def _own(kind: str) -> list:
    """The scenarios' own fields or terms, each with the scenarios that have it."""
    seen: dict[str, tuple] = {}
    for name in list_scenarios():
        for item in getattr(scenario_task(name), kind):
            seen.setdefault(item.name, (item, []))[1].append(name)
    return list(seen.values())


def observation_table() -> str:
    rows = ["| field | size | present | content / scale |", "|---|---|---|---|"]
    for f in FIELDS:
        rows.append(f"| `{f.name}` | {_size(f.size)} | {f.when or 'always'} | {f.doc} |")
    for f, names in _own("fields"):
        rows.append(f"| `{f.name}` | {_size(f.size)} | scenario {', '.join(f'`{n}`' for n in names)}"
                    f" | {f.doc} |")
    return "\n".join(rows)


def _number(x) -> str:
    return f"{x:g}"


def _default_weight(term) -> str:
    defaults = {f.name: f.default for f in dataclasses.fields(RewardConfig)}
    if term.weight in defaults:
        base = defaults[term.weight]
        other: dict[float, list] = {}
        for name in list_scenarios():
            w = scenario_defaults(name).get(term.weight, base)
            if w != base:
                other.setdefault(w, []).append(name)
        notes = "; ".join(f"{_number(w)} in {', '.join(f'`{n}`' for n in names)}"
                          for w, names in other.items())
        return _number(base) + (f" ({notes})" if notes else "")
    for name in list_scenarios():
        specs = param_specs(name)
        if term.weight in specs:
            return f"{_number(specs[term.weight]['default'])} (scenario `{name}`)"
    return "?"


def reward_table() -> str:
    rows = ["| term | value | default weight |", "|---|---|---|"]
    for t in TERMS:
        rows.append(f"| `{t.name}` | {t.doc} | {_default_weight(t)} |")
    for t, _ in _own("terms"):
        rows.append(f"| `{t.name}` | {t.doc} | {_default_weight(t)} |")
    return "\n".join(rows)


def scenario_table() -> str:
    rows = ["| name | what |", "|---|---|"]
    for name in list_scenarios():
        first = " ".join(scenario_description(name).split("\n\n")[0].split())
        rows.append(f"| `{name}` | {first} |")
    return "\n".join(rows)


#: marker name -> the function that makes the table between its markers
TABLES = {"observation": observation_table, "reward": reward_table, "scenarios": scenario_table}


def update(text: str) -> str:
    """``text`` with every ``<!-- table:NAME -->`` ... ``<!-- /table -->`` block remade."""
    def fill(m):
        return f"{m.group(1)}\n{TABLES[m.group(2)]()}\n{m.group(3)}"

    return re.sub(r"(<!-- table:(\w+) -->)\n(?:(?!<!-- table:).)*?(<!-- /table -->)", fill, text,
                  flags=re.S)


def main(argv=None) -> int:
    p = argparse.ArgumentParser(prog="python -m flockenv.docs", description=__doc__.split("\n")[0])
    p.add_argument("files", nargs="+", type=Path)
    p.add_argument("--check", action="store_true", help="only check; exit 1 if out of date")
    args = p.parse_args(argv)
    stale = []
    for path in args.files:
        old = path.read_text()
        new = update(old)
        if new != old:
            stale.append(str(path))
            if not args.check:
                path.write_text(new)
    if args.check and stale:
        print(f"out of date: {', '.join(stale)} (run python -m flockenv.docs {' '.join(stale)})")
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
