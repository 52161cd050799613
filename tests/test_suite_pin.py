"""A published suite never changes: its conditions' resolved configs are pinned by digest."""

import json
from pathlib import Path

import pytest

from flockenv.benchmark import pin
from flockenv.benchmark.suites import SUITES, get_suite

PUBLISHED = Path(__file__).resolve().parents[1] / "docs" / "benchmark"


@pytest.mark.parametrize("version", sorted(SUITES))
def test_every_published_suite_flies_what_its_pin_holds(version):
    now, then = pin.digests(get_suite(version)), pin.pinned(version)
    changed = sorted(name for name in set(now) | set(then) if now.get(name) != then.get(name))
    assert not changed, (
        f"suite {version} would fly other configs, seeds or lengths in {changed}: a default or a "
        f"scenario changed under it. Keep the published suite as it was (pin the value in its "
        f"table), or add the change as a new suite version")


@pytest.mark.parametrize("folder, quick", [("", False), ("quick", True), ("v2", False),
                                           ("v2/quick", True)])
def test_the_pin_is_what_the_published_results_flew(folder, quick):
    """docs/benchmark/ holds v1's published runs and docs/benchmark/v2/ v2's; each
    condition's config and seeds there are the ones the pin resolves today."""
    doc = json.loads((PUBLISHED / folder / "results.json").read_text())
    suite = get_suite(doc["suite"]["version"])
    assert doc["conditions"]
    for c in doc["conditions"]:
        now = json.loads(json.dumps(pin.resolved(suite, c["name"], quick)))
        assert now["config"] == c["config"], c["name"]
        assert now["seeds"] == c["seeds"], c["name"]


def test_a_changed_default_changes_the_digests(monkeypatch):
    """The pin sees a default that moves under a condition, not only an edit of the table."""
    suite = get_suite("v1")
    before = pin.digests(suite)
    make = pin.make_config
    monkeypatch.setattr(pin, "make_config",
                        lambda scenario, **kw: make(scenario, **{"gps_sigma": 1.5, **kw}))
    after = pin.digests(suite)
    untouched = [c.name for c in suite.conditions if "gps_sigma" in c.overrides]
    moved = [name for name in before if before[name] != after[name]]
    assert moved and sorted(moved + untouched) == sorted(before)


def test_a_suite_without_a_pin_file_is_a_clear_error():
    with pytest.raises(ValueError, match="suite v0 has no pin file"):
        pin.pinned("v0")
