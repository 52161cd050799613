"""An RLlib run folder flies without RLlib: its ``policy.npz`` and ``run.json`` are rebuilt
with torch alone (``training/rllib_files.py``).

``data/rllib-tiny/`` is a tiny ``--algo rllib-ppo`` run (``run.json`` and ``policy.npz``)
and ``data/rllib-tiny-actions.npz`` the actions RLlib's own module gave for a batch of
observations; both are written by ``data/make_rllib_tiny.py``, and ``test_rllib.py``
checks them against RLlib again where it is installed.
"""

import json
import shutil
import sys
from pathlib import Path

import numpy as np
import pytest

import flockenv
from flockenv.app.cli import main
from flockenv.training.policy import RLlibPolicy, load_policy, policy_label

DATA = Path(__file__).resolve().parent / "data"
FOLDER = DATA / "rllib-tiny"
N, SECONDS = 4, 6.0
SETS = ["--set", f"n_agents={N}", "--set", f"max_seconds={SECONDS:g}"]


def _cfg():
    return flockenv.make_config("flocking", n_agents=N, max_seconds=SECONDS)


@pytest.fixture
def no_rllib(monkeypatch):
    """Ray and RLlib cannot be imported, as in an install without the rllib extra."""
    for name in ["ray", "flockenv.training.rllib",
                 *(m for m in list(sys.modules) if m.startswith("ray."))]:
        monkeypatch.setitem(sys.modules, name, None)


def test_an_rllib_run_folder_flies_without_rllib_as_rllib_does(no_rllib):
    pol = load_policy(str(FOLDER), _cfg())
    assert isinstance(pol, RLlibPolicy) and policy_label(str(FOLDER)) == "rllib:rllib-tiny"
    ref = np.load(DATA / "rllib-tiny-actions.npz")
    assert ref["obs"].shape == (3 * 3 * N, pol.obs_dim)
    np.testing.assert_allclose(pol.act_batch(ref["obs"]), ref["actions"], rtol=0, atol=1e-6)
    assert pol.filter is not None and pol.filter.count > 0     # it flies behind its filter


def test_the_command_line_compares_it_without_rllib(no_rllib, capsys):
    assert main(["compare", str(FOLDER), "vasarhelyi", "--episodes", "1", *SETS]) == 0
    out = capsys.readouterr().out
    assert "| rllib:rllib-tiny |" in out and "| vasarhelyi |" in out


def test_weights_that_do_not_fit_the_record_get_clear_errors(no_rllib, tmp_path):
    bad = tmp_path / "bad"
    shutil.copytree(FOLDER, bad)
    record = json.loads((bad / "run.json").read_text())
    record["policy"]["fcnet_hiddens"] = [16, 8]
    (bad / "run.json").write_text(json.dumps(record))
    with pytest.raises(ValueError, match="policy.npz: the weights do not fit the architecture "
                                         ".*'encoder.actor_encoder.net.mlp.2.weight'.* do not "
                                         "belong together"):
        load_policy(str(bad), _cfg())
    record["policy"]["fcnet_activation"] = "__import__('os').system('true')"
    (bad / "run.json").write_text(json.dumps(record))
    with pytest.raises(ValueError, match="run.json: invalid policy architecture"):
        load_policy(str(bad), _cfg())
    del record["policy"]
    (bad / "run.json").write_text(json.dumps(record))
    with pytest.raises(ValueError, match="run.json: the policy architecture must have"):
        load_policy(str(bad), _cfg())


def test_a_checkpoint_without_policy_npz_says_what_to_install(no_rllib, tmp_path, capsys):
    old = tmp_path / "old"
    shutil.copytree(FOLDER, old)
    (old / "policy.npz").unlink()
    with pytest.raises(ValueError, match=r'without policy.npz; loading its checkpoint needs '
                                         r'RLlib: pip install "flockenv\[rllib\]"'):
        load_policy(str(old), _cfg())
    assert main(["convert", str(old), "--trust-pickles"]) == 2
    assert "reads its RLlib checkpoint, which needs RLlib" in capsys.readouterr().err
