"""A small hostile file is refused before it costs anything: a run folder or a recipe
that asks for huge networks, decompresses into gigabytes, never ends, or nests without
end is a ValueError naming the file, before the memory or the time is spent."""

import contextlib
import json
import os
import re
import shutil
import signal
import sys
import tracemalloc
import zipfile

import numpy as np
import pytest

pytest.importorskip("stable_baselines3")

import flockenv  # noqa: E402
from flockenv.training import runfolder  # noqa: E402
from flockenv.training.common import TrainArgs, prepare_run_folder, recipe_args  # noqa: E402
from flockenv.training.policy import (PRETRAINED, LearnedPolicy, load_policy,  # noqa: E402
                                      policy_label, read_run)
from flockenv.training.recipe import RECIPES, recipe_names  # noqa: E402

#: a flat (mlp) run folder and a set (attention) one, both of the safe format
MLP_RUN = PRETRAINED.parent / "shortcut-ppo-flocking"
SET_RUN = PRETRAINED
CFG = flockenv.make_config("flocking")
SET_CFG = flockenv.make_config("flocking", obs_contract=True)
unix = pytest.mark.skipif(sys.platform == "win32", reason="named pipes and /dev/zero")


def _folder(tmp_path, template, **policy):
    """A copy of ``template`` whose run.json's ``policy`` has ``policy`` changed (a key
    ``features_extractor`` is merged into the recorded extractor)."""
    out = tmp_path / template.name
    shutil.copytree(template, out)
    record = json.loads((out / "run.json").read_text())
    ext = policy.pop("features_extractor", None)
    record["policy"].update(policy)
    if ext:
        record["policy"]["features_extractor"].update(ext)
    (out / "run.json").write_text(json.dumps(record))
    return out


@pytest.fixture
def no_layers(monkeypatch):
    """Building any torch layer fails the test: what must be refused before it."""
    import torch

    def refuse(self, *args, **kwargs):
        raise AssertionError(f"a torch module ({type(self).__name__}) was built")

    monkeypatch.setattr(torch.nn.Module, "__init__", refuse)


@pytest.fixture
def layer_devices(monkeypatch):
    """The devices of every torch.nn.Linear built while the test runs."""
    import torch

    seen, init = [], torch.nn.Linear.__init__

    def record(self, *args, **kwargs):
        init(self, *args, **kwargs)
        seen.append(self.weight.device.type)

    monkeypatch.setattr(torch.nn.Linear, "__init__", record)
    return seen


# ------------------------------------------------------------ networks run.json asks for
@pytest.mark.parametrize("template, policy, match", [
    (SET_RUN, {"features_extractor": {"hidden": 8192}}, r"hidden must be an integer in \[1, 1024\]"),
    (SET_RUN, {"features_extractor": {"heads": 4096}}, "heads must be an integer"),
    (MLP_RUN, {"net_arch": [10000, 10000]}, "net_arch must be a list of 1 to 8 layer sizes"),
    (MLP_RUN, {"net_arch": [64] * 100}, "net_arch must be a list of 1 to 8 layer sizes"),
    (MLP_RUN, {"observation_shape": [10**7]}, "observation_shape must be"),
])
def test_a_network_beyond_the_caps_is_refused_before_any_layer_is_built(
        tmp_path, no_layers, template, policy, match):
    run = _folder(tmp_path, template, **policy)
    with pytest.raises(ValueError, match=match):
        LearnedPolicy(run, SET_CFG if template is SET_RUN else CFG)


@pytest.mark.parametrize("template, policy", [
    (SET_RUN, {"features_extractor": {"hidden": 1024}}),
    (MLP_RUN, {"net_arch": [1024] * 8}),
])
def test_a_network_the_weights_do_not_have_is_refused_before_a_real_layer_is_built(
        tmp_path, layer_devices, template, policy):
    """Within the caps, the architecture is compared with the arrays' npy headers; the
    only layers built before the refusal are shapes on the meta device (no memory)."""
    run = _folder(tmp_path, template, **policy)
    with pytest.raises(ValueError, match="policy.npz: .*the architecture in run.json needs|"
                                         "policy.npz: the weights do not fit the architecture"):
        LearnedPolicy(run, SET_CFG if template is SET_RUN else CFG)
    assert layer_devices and set(layer_devices) == {"meta"}


# ------------------------------------------------------------ policy.npz
def _bomb(path, template, name: str, values: int) -> None:
    """``template``'s policy.npz with the array ``name`` replaced by ``values`` float64
    zeros, which deflate to a small fraction of their size."""
    with zipfile.ZipFile(template) as src, zipfile.ZipFile(path, "w", zipfile.ZIP_DEFLATED,
                                                           compresslevel=1) as out:
        for info in src.infolist():
            if info.filename != f"{name}.npy":
                out.writestr(info.filename, src.read(info), zipfile.ZIP_DEFLATED)
        with out.open(f"{name}.npy", "w", force_zip64=True) as f:
            np.lib.format.write_array_header_1_0(
                f, {"descr": "<f8", "fortran_order": False, "shape": (values,)})
            chunk = bytes(2**22)
            left = values * 8
            while left:
                f.write(chunk[:min(left, len(chunk))])
                left -= min(left, len(chunk))


@pytest.mark.parametrize("name", ["normalize/obs_mean", "policy/log_std", "optimizer/0.exp_avg"])
def test_a_compressed_array_larger_than_its_record_is_refused_before_decompressing(tmp_path, name):
    run = _folder(tmp_path, MLP_RUN)
    _bomb(run / "policy.npz", MLP_RUN / "policy.npz", name, values=8_000_000)   # 64 MB
    assert (run / "policy.npz").stat().st_size < 2_000_000
    tracemalloc.start()
    try:
        with pytest.raises(ValueError, match="policy.npz: .* has shape"):
            LearnedPolicy(run, CFG)
        peak = tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()
    assert peak < 16e6, f"{peak / 1e6:.0f} MB were allocated before the refusal"


def test_an_archive_over_the_caps_is_refused_from_its_directory(tmp_path, monkeypatch):
    monkeypatch.setattr(runfolder, "MAX_ARRAY_BYTES", 4096)
    with pytest.raises(ValueError, match=r"bytes, more than the 4096 an array may"):
        runfolder.read_snapshot(MLP_RUN / "policy.npz")
    monkeypatch.undo()
    monkeypatch.setattr(runfolder, "MAX_SNAPSHOT_BYTES", 2**16)
    with pytest.raises(ValueError, match="bytes, more than the 65536 a policy.npz may"):
        runfolder.read_snapshot(MLP_RUN / "policy.npz")


def test_an_npy_header_that_disagrees_with_the_archive_is_refused(tmp_path):
    """A header may not promise more data than the archive declares for it."""
    path = tmp_path / "policy.npz"
    with zipfile.ZipFile(path, "w") as z:
        with z.open("format.npy", "w") as f:
            np.lib.format.write_array_header_1_0(
                f, {"descr": "<f8", "fortran_order": False, "shape": (10**12,)})
            f.write(bytes(8))
    with pytest.raises(ValueError, match="its header describes 8000000000000 bytes"):
        runfolder.read_snapshot(path)


# ------------------------------------------------------------ run.json and recipes
@contextlib.contextmanager
def _bounded(seconds: int = 30):
    """Fail (not hang) when the block blocks for ``seconds``."""
    def stop(*_):
        raise TimeoutError(f"blocked for {seconds} s")

    old = signal.signal(signal.SIGALRM, stop)
    signal.alarm(seconds)
    try:
        yield
    finally:
        signal.alarm(0)
        signal.signal(signal.SIGALRM, old)


def _every_reader(run, match):
    """Every command's way of reading ``run``'s run.json refuses it with ``match``."""
    with pytest.raises(ValueError, match=match):
        read_run(run)
    with pytest.raises(ValueError, match=match):
        load_policy(str(run), CFG)
    with pytest.raises(ValueError, match=match):
        prepare_run_folder(TrainArgs(out=str(run), resume=True))
    assert policy_label(str(run)) == f"ppo:{run.name}"


@unix
def test_a_named_pipe_is_refused_without_blocking(tmp_path):
    run = _folder(tmp_path, MLP_RUN)
    (run / "run.json").unlink()
    os.mkfifo(run / "run.json")
    os.mkfifo(tmp_path / "recipe.json")
    with _bounded():
        _every_reader(run, "run.json is not a valid run record.*: it is a named pipe")
        with pytest.raises(ValueError, match="recipe.json is not a valid recipe: it is a named pipe"):
            recipe_args(str(tmp_path / "recipe.json"))
        (run / "run.json").unlink()
        shutil.copy(MLP_RUN / "run.json", run / "run.json")
        (run / "policy.npz").unlink()
        os.mkfifo(run / "policy.npz")
        with pytest.raises(ValueError, match="policy.npz is not a valid policy.npz: it is a named pipe"):
            load_policy(str(run), CFG)


@unix
def test_a_device_or_an_endless_file_is_never_read_to_its_end(tmp_path):
    run = _folder(tmp_path, MLP_RUN)
    (run / "run.json").unlink()
    os.symlink("/dev/zero", run / "run.json")
    _every_reader(run, "run.json is not a valid run record.*: it is a character device")
    (run / "run.json").unlink()
    record = json.loads((MLP_RUN / "run.json").read_text())
    record["padding"] = " " * runfolder.MAX_RECORD_BYTES
    (run / "run.json").write_text(json.dumps(record))
    _every_reader(run, "larger than 8 MiB")


@pytest.mark.parametrize("depth", [200_000, 100])
def test_deep_nesting_is_a_value_error_naming_the_file(tmp_path, depth):
    run = _folder(tmp_path, MLP_RUN)
    (run / "run.json").write_text("[" * depth + "]" * depth)
    _every_reader(run, r"run.json is not a valid run record.*nests lists and objects")
    recipe = tmp_path / "deep.json"
    recipe.write_text('{"args": {"overrides": {"r0": ' + "[" * depth + "]" * depth + "}}}")
    with pytest.raises(ValueError, match="deep.json is not a valid recipe: it nests"):
        recipe_args(str(recipe))


@pytest.mark.parametrize("field, value, match", [
    ("gamma", 5, r"gamma must be a number in \(0, 1\] \(got 5\)"),
    ("gamma", 0, r"gamma must be a number in \(0, 1\]"),
    ("clip_range", -1, "clip_range must be a number > 0"),
    ("learning_rate", 0, "learning_rate must be a number > 0"),
    ("learning_rate", "fast", "learning_rate must be a number > 0"),
    ("gae_lambda", 1.5, r"gae_lambda must be a number in \[0, 1\]"),
    ("ent_coef", -0.1, "ent_coef must be a number >= 0"),
    ("log_std_init", 1e6, r"log_std_init must be a number in \[-20, 20\]"),
    ("batch_size", 1, "batch_size must be an integer >= 2"),
    ("n_steps", 1.5, "n_steps must be an integer >= 1"),
    ("timesteps", "many", "timesteps must be an integer >= 1"),
    ("seed", -1, r"seed must be an integer in \[0, 4294967295\]"),
    ("net_arch", [10000, 10000], r"net_arch must be a list of 1 to 8 layer sizes, each an integer in \[1, 1024\]"),
    ("net_arch", "abc", "net_arch must be a list of 1 to 8 layer sizes"),
    ("net_arch", [64, 0], "net_arch must be a list"),
    ("hidden", 8192, r"hidden must be an integer in \[1, 1024\]"),
    ("heads", 3, "heads must divide hidden=64"),
    ("normalize", "yes", "normalize must be true or false"),
    ("arch", ["mlp"], "arch must be a string"),
    ("scenario", 5, "scenario must be a string"),
    ("overrides", [1], r"overrides must be an object"),
    ("overrides", {"gamma": 5}, "unknown config parameter 'gamma'"),
    ("overrides", {"n_agents": "x"}, "n_agents must be a number"),
])
def test_every_recipe_field_out_of_range_is_a_value_error_naming_it(tmp_path, field, value, match):
    recipe = json.loads((RECIPES / "flocking-v3.json").read_text())
    recipe["args"][field] = value
    path = tmp_path / "bad.json"
    path.write_text(json.dumps(recipe))
    with pytest.raises(ValueError, match=rf"recipe {re.escape(str(path))}: {match}"):
        recipe_args(str(path))


def test_the_shipped_recipes_are_within_every_range():
    for name in recipe_names():
        assert recipe_args(name).recipe == name
