"""The README's numbers and figures hold: every measured number it quotes has the command
that measured it and the place in that command's output where the value is
(``docs/quoted.json``), and the figures it shows are legible.

A *measured-looking* number is one with a unit of time, share, speed, size or ratio (s, ms,
min, %, ×, steps/s, m/s, GiB, kB, ...), a collision rate, a Φ value, or any decimal in a table
whose header names Φ.  Each one in README.md is either

- *quoted*: inside a ``quoted`` entry of docs/quoted.json, whose ``numbers`` give, for each
  number as the README writes it, a path into its source's output file (``a/b/0/c``, with an
  optional `` * k`` or `` / k``; ``@bytes`` is the file's size); the test holds the value
  there, rounded as the README rounds it, to the README's figure;
- in a *table* entry: a README table each of whose lines is a line of what the named
  function writes from the source's output file (the reproduction table is
  ``markdown_table`` of ``docs/reproduction.json``); or
- *not measured*: inside a ``not_measured`` entry, with the reason (a paper constant, a
  parameter default, a pass criterion, a version pin, a name); or
- *unrecorded*: measured by the entry's ``command`` with no output file kept, listed so that
  each such figure is seen and can be given a record.

An entry's ``text`` matches the README with any run of white space for each space, so a
quote may span a line break.

The test reads files only; it runs no simulation.
"""

from __future__ import annotations

import importlib
import json
import os
import re
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
README = ROOT / "README.md"
QUOTED = ROOT / "docs" / "quoted.json"

_NUM = r"[−-]?(?:\d{1,3}(?:,\d{3})+|\d+)(?:\.\d+)?"
_UNITS = ("ms", "s", "min", "%", "×", "agent-steps/s", "steps/s", "GiB", "MB", "kB",
          "M agent-steps", "M steps", "m/s", "collision events", "per copter-minute")
_UNIT = "|".join(re.escape(u) for u in sorted(_UNITS, key=len, reverse=True))
#: a number followed by a unit (a space, a thin or no-break space, or none between) that is
#: not the start of a longer word or unit (m/s², s⁻¹, seeds)
_WITH_UNIT = re.compile(rf"(?<![\w.]){_NUM}(?=[ \u202f\u00a0]?(?:{_UNIT})(?![\w/²³⁻¹]))|"
                        rf"(?<![\w.]){_NUM}(?=x(?!\w))")
#: a Φ value: "Φ 0.94", "Φ̄ = 0.87", "IQM Φ 0.82"
_PHI = re.compile(rf"Φ\u0304?[ \u00a0]?(?:=[ \u00a0]?)?({_NUM})")
_DECIMAL = re.compile(rf"(?<![\w.]){_NUM}(?![\w])")


def _number(text: str) -> float:
    return float(text.replace("−", "-").replace(",", ""))


def measured_looking(text: str) -> list[tuple[int, str]]:
    """(position, number as written) of every measured-looking number in markdown ``text``."""
    found = {m.start(): m.group(0) for m in _WITH_UNIT.finditer(text)}
    found.update({m.start(1): m.group(1) for m in _PHI.finditer(text)})
    for start, end in _tables(text):
        header = text[start:text.index("\n", start)]
        if "Φ" not in header:
            continue
        body = text.index("\n", text.index("\n", start) + 1)      # after the |---| line
        found.update({m.start(): m.group(0) for m in _DECIMAL.finditer(text, body, end)
                      if "." in m.group(0)})
    return sorted(found.items())


def _tables(text: str) -> list[tuple[int, int]]:
    """(start, end) of every markdown table: consecutive lines that start with ``|``."""
    return [m.span() for m in re.finditer(r"(?m)^\|.*\n(?:\|.*(?:\n|$))+", text)]


def _table_at(text: str, header: str) -> tuple[int, int]:
    for start, end in _tables(text):
        if text.startswith(header, start):
            return start, end
    raise AssertionError(f"README.md has no table whose header is {header!r}")


def _value(doc, where: str, path: Path) -> float:
    """The value at ``where`` (``a/b/0`` with an optional `` * k`` or `` / k``) of ``doc``;
    a key may hold spaces (a label), not a ``/``."""
    key, op, k = re.fullmatch(r"(.+?)(?: ([*/]) (\S+))?", where).groups()
    if key == "@bytes":
        value = os.path.getsize(path)
    else:
        value = doc
        for part in key.split("/"):
            value = value[int(part)] if isinstance(value, list) else value[part]
    if op is not None:
        value = value * float(k) if op == "*" else value / float(k)
    return float(value)


def _load(source: dict):
    path = ROOT / source["file"]
    if path.suffix == ".json":
        return json.loads(path.read_text(encoding="utf-8")), path
    return None, path


def _quote(text: str) -> re.Pattern:
    """``text`` as a pattern in which each space stands for any run of white space."""
    return re.compile(r"\s+".join(re.escape(word) for word in text.split()))


def _entries(quoted: dict) -> list[dict]:
    return quoted["quoted"] + quoted["not_measured"] + quoted["unrecorded"]


def _spans(text: str, quoted: dict) -> list[tuple[int, int, set | None]]:
    """(start, end, numbers it accounts for, or None for all) of every entry's README span."""
    spans = []
    for entry in _entries(quoted):
        numbers = {n for n, _ in entry["numbers"]} if "numbers" in entry else None
        spans += [(*m.span(), numbers) for m in _quote(entry["text"]).finditer(text)]
    for entry in quoted["tables"]:
        start, end = _table_at(text, entry["header"])
        spans.append((start, end, None))
    return spans


@pytest.fixture(scope="module")
def readme() -> str:
    return README.read_text(encoding="utf-8")


@pytest.fixture(scope="module")
def quoted() -> dict:
    return json.loads(QUOTED.read_text(encoding="utf-8"))


def test_the_detector_finds_measured_numbers():
    text = ("A frame takes 1.3 ms, 4,060 s in all, 95 % of it, 1.5× faster, 8,600 agent-steps/s; "
            "Φ̄ = 0.87 and IQM Φ −0.03; 0.012 collision events; not 5 seeds nor 6 m/s².\n\n"
            "| policy | IQM Φ |\n|---|---|\n| law | 0.56 [0.55, 0.58] |\n")
    assert [n for _, n in measured_looking(text)] == [
        "1.3", "4,060", "95", "1.5", "8,600", "0.87", "−0.03", "0.012", "0.56", "0.55", "0.58"]


def test_every_measured_number_in_the_readme_has_a_source(readme, quoted):
    spans = _spans(readme, quoted)
    loose = []
    for pos, number in measured_looking(readme):
        if not any(a <= pos < b and (numbers is None or number in numbers) for a, b, numbers in spans):
            line = readme.count("\n", 0, pos) + 1
            loose.append(f"README.md:{line}: {number!r} in "
                         f"{readme[max(0, pos - 40):pos + 30].replace(chr(10), ' ')!r}")
    assert not loose, ("measured-looking numbers with no entry in docs/quoted.json (quote them "
                       "with their command and output, or list why they are not "
                       "measurements):\n" + "\n".join(loose))


def test_every_entry_is_in_the_readme(readme, quoted):
    missing = [e["text"] for e in _entries(quoted) if not _quote(e["text"]).search(readme)]
    assert not missing, f"docs/quoted.json quotes text the README no longer has: {missing}"
    assert all(e["why"].strip() for e in quoted["not_measured"] + quoted["unrecorded"])
    assert all(e["command"].strip() for e in quoted["unrecorded"])


def test_quoted_numbers_equal_their_source(quoted):
    sources = quoted["sources"]
    wrong = []
    for entry in quoted["quoted"]:
        doc, path = _load(sources[entry["source"]])
        for number, where in entry["numbers"]:
            assert number in entry["text"], f"{number!r} is not in {entry['text']!r}"
            value = _value(doc, where, path)
            digits = len(number.split(".")[1]) if "." in number else 0
            if abs(value - _number(number)) > 0.5 * 10 ** -digits + 1e-9:
                wrong.append(f"{number!r} in {entry['text']!r}: {where} of {path.name} is {value:.6g}")
    assert not wrong, "README numbers that differ from their source:\n" + "\n".join(wrong)


def test_tables_are_what_their_source_writes(readme, quoted):
    for entry in quoted["tables"]:
        doc, _ = _load(quoted["sources"][entry["source"]])
        module, name = entry["generated_by"].split(":")
        written = set(getattr(importlib.import_module(module), name)(doc).splitlines())
        start, end = _table_at(readme, entry["header"])
        stale = [line for line in readme[start:end].splitlines() if line not in written]
        assert not stale, f"README table lines not written by {entry['generated_by']}: {stale}"


def test_every_source_has_its_command_and_output(quoted):
    used = {e["source"] for e in quoted["quoted"] + quoted["tables"]}
    assert used == set(quoted["sources"]), "sources no entry uses, or entries without a source"
    for name, source in quoted["sources"].items():
        assert source["command"].strip(), name
        assert (ROOT / source["file"]).is_file(), f"{name}: {source['file']} is missing"


def test_the_scorecard_says_how_long_the_episodes_and_the_run_were():
    from flockenv.benchmark.report import scorecard

    doc = json.loads((ROOT / "docs" / "benchmark" / "results.json").read_text(encoding="utf-8"))
    line = scorecard(doc).splitlines()[2]
    assert "episodes of 120 s of flight (long-flight 600 s, fig5-grid 270 s, fig6-ring 360 s)" in line
    assert "flying them took 5.8 min of wall-clock time on the ray backend" in line


def test_the_readme_reads_the_training_curve_as_it_is(readme):
    """Over the shipped run's last million steps the flock's Φ rose by more than 0.1 and less
    than 0.2, not steadily (its peak before the end), as the README says."""
    import csv

    with open(ROOT / "flockenv" / "pretrained" / "ppo-flocking" / "progress.csv", newline="") as f:
        phi = [(int(r["time/total_timesteps"]), float(r["flock/phi_mean"]))
               for r in csv.DictReader(f) if r["flock/phi_mean"]]
    end, last = phi[-1]
    before = [p for steps, p in phi if steps <= end - 1_000_000][-1]
    window = [p for steps, p in phi if steps >= end - 1_000_000]
    assert 0.1 < last - before < 0.2
    assert max(window) > last                               # it peaked before the end
    assert _quote("Over its last million steps the flock's Φ rose by more than 0.1 and less "
                  "than 0.2, not steadily: it peaked before the end and fell back").search(readme)


# ------------------------------------------------------------------ the figures


def _boxes(fig):
    fig.draw_without_rendering()
    renderer = fig.canvas.get_renderer()
    return renderer, [ax.get_window_extent(renderer) for ax in fig.axes]


@pytest.fixture(scope="module")
def sweep_figures():
    """The three sweep figures of docs/benchmark/results.json, as figures (not saved)."""
    from flockenv.benchmark import figure

    doc = json.loads((ROOT / "docs" / "benchmark" / "results.json").read_text(encoding="utf-8"))
    drawn, save = {}, figure._save
    figure._save = lambda fig, path: drawn.__setitem__(path, fig)
    try:
        for name in figure.SWEEPS:
            assert figure.sweep_figure(doc, name, name)
    finally:
        figure._save = save
    yield drawn
    import matplotlib.pyplot as plt

    for fig in drawn.values():
        plt.close(fig)


@pytest.mark.parametrize("name", ["sweep_delay.png", "sweep_size.png", "sweep_noise.png"])
def test_a_sweep_figure_s_labels_and_legend_cover_no_panel(sweep_figures, name):
    fig = sweep_figures[name]
    renderer, boxes = _boxes(fig)
    for ax in fig.axes:
        label = ax.yaxis.label
        if label.get_text():
            extent = label.get_window_extent(renderer)
            others = [b for a, b in zip(fig.axes, boxes) if a is not ax]
            assert not any(extent.overlaps(b) for b in others), f"{name}: {label.get_text()!r}"
    legends = fig.legends + [ax.get_legend() for ax in fig.axes if ax.get_legend()]
    assert legends, name
    for legend in legends:
        extent = legend.get_window_extent(renderer)
        assert not any(extent.overlaps(b) for b in boxes), f"{name}: the legend covers a panel"


def test_fig5_s_phi_panel_covers_no_track():
    import matplotlib.pyplot as plt
    import numpy as np

    from flockenv.plots import trajectories_with_phi

    t = np.linspace(0.0, 100.0, 101)
    tracks = np.stack([np.cos(t / 16), np.sin(t / 16)], axis=-1)[:, None, :] * np.arange(1, 4)[:, None] * 10
    fig = trajectories_with_phi(tracks, t, np.cos(t / 20), leader=tracks[:, 0], marks=(20.0, 60.0),
                                window=(25.0, 90.0))
    try:
        _, boxes = _boxes(fig)
        assert len(boxes) == 2
        assert not boxes[0].overlaps(boxes[1]), "the Φ(t) panel covers the tracks"
    finally:
        plt.close(fig)
