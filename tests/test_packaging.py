"""The package as a user installs it: a wheel built from the tracked files, installed into a
fresh environment, runs ``flockenv compare`` from a folder outside the repository.

The fresh environment holds nothing but the wheel; a ``.pth`` file puts this environment's
site-packages (numpy, numba, gymnasium, ...) after it on the path, so nothing is
downloaded, and this environment's own flockenv (an editable install of the repository)
is not seen: its import hook is in a ``.pth`` file of that folder, and ``.pth`` files of a
folder named in a ``.pth`` file are not read.  The compiled loops are compiled anew for
the installed copy (about 20 s of the run).
"""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
import zipfile
from pathlib import Path

import pytest

import flockenv

pytestmark = pytest.mark.packaging

ROOT = Path(__file__).resolve().parents[1]


def _tracked_copy(dest: Path) -> Path:
    """The repository's tracked and new, not ignored, files (what a clean clone holds)."""
    if not (ROOT / ".git").exists() or shutil.which("git") is None:
        pytest.skip("needs the repository's git metadata to list its files")
    files = subprocess.run(["git", "ls-files", "-co", "--exclude-standard", "-z"], cwd=ROOT,
                           capture_output=True, check=True).stdout.decode().split("\0")
    for name in filter(None, files):
        src = ROOT / name
        if src.is_file():
            (dest / name).parent.mkdir(parents=True, exist_ok=True)
            shutil.copy2(src, dest / name)
    return dest


@pytest.fixture(scope="module")
def wheel(tmp_path_factory) -> Path:
    src = _tracked_copy(tmp_path_factory.mktemp("src"))
    dist = tmp_path_factory.mktemp("dist")
    # As pip builds it for a user: in an isolated environment with the setuptools that
    # [build-system] asks for (from the package index, or pip's cache).
    r = subprocess.run([sys.executable, "-m", "pip", "wheel", "--no-deps", ".", "-w", str(dist)],
                       cwd=src, capture_output=True, text=True)
    assert r.returncode == 0, r.stdout + r.stderr
    # nothing setuptools warns of (deprecated settings, folders it would leave out)
    for warning in ("SetuptoolsDeprecationWarning", "BuildBackendWarning"):
        assert warning not in r.stdout + r.stderr, r.stdout + r.stderr
    (path,) = dist.glob("flockenv-*.whl")
    return path


@pytest.fixture(scope="module")
def venv(wheel, tmp_path_factory) -> Path:
    """A fresh environment with the wheel, and this environment's packages after it."""
    env = tmp_path_factory.mktemp("venv")
    subprocess.run([sys.executable, "-m", "venv", "--without-pip", "--clear", str(env)],
                   check=True)
    python = env / "bin" / "python"
    r = subprocess.run([sys.executable, "-m", "pip", "--python", str(python), "install",
                        "--no-deps", "--no-index", str(wheel)], capture_output=True, text=True)
    assert r.returncode == 0, r.stdout + r.stderr
    site = subprocess.run([str(python), "-c", "import sysconfig; print(sysconfig.get_paths()"
                           "['purelib'])"], capture_output=True, text=True, check=True)
    ours = [p for p in dict.fromkeys(sys.path)                 # also folders added by .pth
            if Path(p).name in ("site-packages", "dist-packages") and Path(p).is_dir()]
    (Path(site.stdout.strip()) / "zz_current_env.pth").write_text("\n".join(ours) + "\n")
    return env


def test_the_wheel_holds_the_license_and_declares_its_dependencies(wheel):
    with zipfile.ZipFile(wheel) as z:
        names = z.namelist()
        meta = z.read(next(n for n in names if n.endswith(".dist-info/METADATA"))).decode()
    assert any(n.endswith(".dist-info/licenses/LICENSE") for n in names)
    assert "License-Expression: MIT" in meta and "License-File: LICENSE" in meta
    assert f"\nVersion: {flockenv.__version__}\n" in meta  # the package's own, one place
    assert "Requires-Dist: pillow" in meta          # flockenv.render imports PIL
    for data in ("flockenv/pretrained/ppo-flocking/policy.npz",
                 "flockenv/pretrained/ppo-flocking/run.json", "flockenv/scenarios/__init__.py",
                 "flockenv/benchmark/pins/v1.json",
                 "flockenv/task/__init__.py", "flockenv/baselines/vasarhelyi.py",
                 "flockenv/training/sb3.py"):
        assert data in names, f"{data} is missing from the wheel"


def test_flockenv_compare_runs_from_the_installed_wheel(venv, tmp_path):
    where = tmp_path / "elsewhere"      # not the repository: nothing found by accident
    where.mkdir()
    env = {k: v for k, v in os.environ.items() if k not in ("PYTHONPATH", "NUMBA_CACHE_DIR")}
    code = ("import flockenv, flockenv.baselines, flockenv.training, flockenv.scenarios; "
            "print(*(m.__file__ for m in (flockenv, flockenv.baselines, flockenv.training, "
            "flockenv.scenarios)))")
    r = subprocess.run([str(venv / "bin" / "python"), "-c", code], cwd=where, env=env,
                       capture_output=True, text=True)
    assert r.returncode == 0, r.stderr
    assert all(Path(f).is_relative_to(venv) for f in r.stdout.split()), r.stdout
    r = subprocess.run([str(venv / "bin" / "flockenv"), "compare", "pretrained", "vasarhelyi",
                        "random", "vasarhelyi-tuned", "vasarhelyi2018-tuned", "--episodes", "2"],
                       cwd=where, env=env, capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stdout + r.stderr
    # the shipped model and tuned parameter sets are in the wheel
    for policy in ("pretrained", "vasarhelyi", "random", "vasarhelyi-tuned", "vasarhelyi2018-tuned"):
        assert f"| {policy} |" in r.stdout, r.stdout
    assert not list(where.iterdir()), "flockenv compare without --json wrote files"
    # util-linux's flock(1) is a core tool: the package installs nothing of that name
    assert not (venv / "bin" / "flock").exists()
    r = subprocess.run([str(venv / "bin" / "python"), "-m", "flockenv", "--version"], cwd=where,
                       env=env, capture_output=True, text=True, timeout=60)
    assert r.returncode == 0 and r.stdout.strip() == f"flockenv {flockenv.__version__}", r
