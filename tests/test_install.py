"""The package works where users install it: a read-only install run by a user without a
writable home, and a disk cache of compiled loops that a killed process left truncated."""

from __future__ import annotations

import os
import shutil
import stat
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]


def _read_only_copy(dest: Path) -> Path:
    """The installed layout (flockenv with baselines and training inside) under ``dest``,
    without any cache, every file and folder read-only."""
    pkg = dest / "flockenv"
    ignore = shutil.ignore_patterns("__pycache__", "*.nbi", "*.nbc")
    shutil.copytree(ROOT / "flockenv", pkg, ignore=ignore)
    shutil.copytree(ROOT / "baselines", pkg / "baselines", ignore=ignore)
    shutil.copytree(ROOT / "training", pkg / "training", ignore=ignore)
    for path in [dest, *dest.rglob("*")]:
        mode = path.stat().st_mode
        path.chmod(mode & ~(stat.S_IWUSR | stat.S_IWGRP | stat.S_IWOTH))
    return dest


def _as_unprivileged(cmd: list[str]) -> list[str]:
    """``cmd`` run so that file permissions bind (root ignores them): in a user namespace
    when this is root; skip where that is not allowed."""
    if os.geteuid() != 0:
        return cmd
    if shutil.which("unshare") is None or subprocess.run(
            ["unshare", "-U", "true"], capture_output=True).returncode != 0:
        pytest.skip("running as root without user namespaces: cannot make files read-only")
    return ["unshare", "-U", *cmd]


def test_a_read_only_install_without_a_writable_home_works(tmp_path):
    ro = _read_only_copy(tmp_path / "site")
    tmp, home = tmp_path / "tmp", tmp_path / "home"
    tmp.mkdir()
    home.mkdir()
    home.chmod(0o555)  # a home folder nothing can be written to
    code = ("import flockenv, flockenv.engine, numpy as np; "
            "from flockenv.app.cli import main; "
            "a = flockenv.make_config('flocking').make_arena(); "
            "sd, _ = a.wall(np.zeros((1, 3, 2))); print('wall', sd.ravel()[0])")
    env = {k: v for k, v in os.environ.items()
           if k not in ("NUMBA_CACHE_DIR", "XDG_CACHE_HOME", "PYTHONPATH")}
    env.update(HOME=str(home), PYTHONPATH=str(ro), TMPDIR=str(tmp))
    for _ in range(2):  # the second run finds what the first cached
        r = subprocess.run(_as_unprivileged([sys.executable, "-c", code]), capture_output=True,
                           text=True, env=env, cwd=tmp)
        assert r.returncode == 0, r.stderr
        assert "wall 100.0" in r.stdout
        assert f"cached in {tmp}" in r.stderr and r.stderr.count("\n") == 1, r.stderr
    assert list((tmp).rglob("*.nbi")), "nothing was cached in the fallback folder"
    assert not list(ro.rglob("*.nbi"))


KERNEL = """
from flockenv.jit import jit

@jit
def triple(x):
    return 3 * x

print(triple(14))
"""


def test_a_truncated_cache_file_is_discarded_and_compiled_again(tmp_path):
    (tmp_path / "mod.py").write_text(KERNEL)
    env = {**os.environ, "NUMBA_CACHE_DIR": str(tmp_path / "cache")}

    def run():
        return subprocess.run([sys.executable, str(tmp_path / "mod.py")], capture_output=True,
                              text=True, env=env, cwd=ROOT)

    assert run().stdout.strip() == "42"
    files = list((tmp_path / "cache").rglob("*.nb[ic]"))
    assert {f.suffix for f in files} == {".nbi", ".nbc"}
    for broken in ("index", "data"):
        for f in (tmp_path / "cache").rglob("*.nbi" if broken == "index" else "*.nbc"):
            f.write_bytes(f.read_bytes()[:7])  # as a killed writer leaves it
        r = run()
        assert r.returncode == 0 and r.stdout.strip() == "42", r.stderr
        assert "unreadable" in r.stderr and "compiled again" in r.stderr
        r = run()  # and the new cache is good
        assert r.returncode == 0 and r.stdout.strip() == "42" and "unreadable" not in r.stderr
