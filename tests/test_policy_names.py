"""A policy is named the same way everywhere: every command takes a built-in name, a tuned
folder, a run folder and ``package.module:factory``."""

import json
from pathlib import Path

import pytest

import flockenv
from flockenv.app.cli import POLICY_HELP, main
from flockenv.baselines import built_in_names, policy_help
from flockenv.engine import BatchedFlock
from flockenv.training.policy import is_outside, load_policy, policy_label

ROOT = Path(__file__).resolve().parents[1]
OUTSIDE = "my_policy:make"
SMALL = ["--set", "n_agents=4", "--set", "max_seconds=2", "--set", "obs_contract=True"]
#: the example reads the commands, which the observation contract carries


@pytest.fixture
def outside(monkeypatch):
    monkeypatch.syspath_prepend(str(ROOT / "examples" / "outside_policy"))


def test_an_outside_policy_loads_where_a_built_in_does(outside):
    cfg = flockenv.make_config("flocking", n_agents=4, obs_contract=True)
    policy = load_policy(OUTSIDE, cfg)
    assert policy.act_batch(BatchedFlock(cfg).reset([0]).reshape(4, -1)).shape == (4, 2)
    assert is_outside(OUTSIDE) and policy_label(OUTSIDE) == OUTSIDE
    assert not is_outside("vasarhelyi") and not is_outside(str(ROOT))
    with pytest.raises(ValueError, match="cannot import no_such_module_x"):
        load_policy("no_such_module_x:make", cfg)
    with pytest.raises(ValueError, match="nor package.module:factory"):
        load_policy("nothing-of-the-kind", cfg)
    assert "package.module:factory" in POLICY_HELP and POLICY_HELP == policy_help()
    assert all(name in POLICY_HELP for name in built_in_names())


@pytest.mark.parametrize("command", [
    ["compare", OUTSIDE, "vasarhelyi2018", "--episodes", "1"],
    ["evaluate", OUTSIDE, "--episodes", "1"],
    ["sweep", OUTSIDE, "--episodes", "1", "--param", "comm_delay=0.0,0.4"],
    ["simulate", "--policy", OUTSIDE],
])
def test_every_command_flies_an_outside_policy(outside, command, tmp_path, capsys):
    extra = ["--json", str(tmp_path / "r.json")] if command[0] != "simulate" else \
        ["--trace", str(tmp_path / "t.csv")]
    assert main([*command, *SMALL, *extra]) == 0, capsys.readouterr().err
    if command[0] != "simulate":
        doc = json.loads((tmp_path / "r.json").read_text())
        assert OUTSIDE in json.dumps(doc)
    else:
        assert (tmp_path / "t.csv").stat().st_size > 0
