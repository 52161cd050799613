"""numba's disk cache in the temporary directory is the user's alone.

With ``NUMBA_BOUNDSCHECK=1`` (or a read-only install and home) the compiled loops are
cached in ``$TMPDIR/flockenv-numba-cache-<uid>``.  numba's index files are pickles: a
folder there that another user made, can write to, or points to with a link would let
them run code as the user who steps the simulator.  Such a folder is never used (nothing
is cached on disk then); the one made is readable by its owner only.
"""

from __future__ import annotations

import json
import os
import pickle
import stat
import subprocess
import sys
from pathlib import Path

import pytest

from flockenv.jit import unsafe_reason

ROOT = Path(__file__).resolve().parents[1]
OTHER_UID = 65534  # "nobody": another user

KERNEL = """
import json
from numba.core import config
from flockenv.jit import fallback_cache_dir, jit

@jit
def triple(x):
    return 3 * x

print(json.dumps({"value": triple(14), "cache_dir": config.CACHE_DIR,
                  "fallback": fallback_cache_dir(), "cache": type(triple._cache).__name__,
                  "cache_path": getattr(triple._cache, "_cache_path", None)}))
"""

as_root = pytest.mark.skipif(not hasattr(os, "geteuid") or os.geteuid() != 0,
                             reason="another user's folder is made with chown (root only)")


class _Payload:
    """A pickle that, when loaded, writes a file: what a planted index would do."""

    def __init__(self, marker: Path):
        self.marker = marker

    def __reduce__(self):
        return exec, (f"open({str(self.marker)!r}, 'w').write('ran')",)


def _temp(tmp_path: Path, name: str = "tmp") -> Path:
    """A temporary directory like /tmp: anyone may add to it, only owners rename."""
    tmp = tmp_path / name
    tmp.mkdir()
    tmp.chmod(0o1777)
    return tmp


def _run(tmp_path: Path, tmp: Path):
    """The kernel run with checked loops (cached in the fallback folder under ``tmp``)."""
    module = tmp_path / "mod.py"
    module.write_text(KERNEL)
    env = {k: v for k, v in os.environ.items() if k != "NUMBA_CACHE_DIR"}
    env.update(TMPDIR=str(tmp), NUMBA_BOUNDSCHECK="1")
    r = subprocess.run([sys.executable, str(module)], capture_output=True, text=True, env=env,
                       cwd=ROOT)
    assert r.returncode == 0, r.stderr
    out = json.loads(r.stdout)
    assert out["value"] == 42
    return out, r.stderr


def _fallback(tmp: Path) -> Path:
    return tmp / f"flockenv-numba-cache-{os.getuid()}"


def _refused(tmp_path, tmp, reason: str, untouched: Path, marker: Path | None = None) -> None:
    before = sorted(untouched.rglob("*"))
    out, err = _run(tmp_path, tmp)
    assert marker is None or not marker.exists(), "the planted index was loaded"
    assert out["cache_dir"] == "" and out["cache"] == "NullCache", out
    assert err.count("\n") == 1 and "not cached on disk" in err and reason in err, err
    assert sorted(untouched.rglob("*")) == before, "numba wrote into a folder it was not given"


def test_a_fresh_fallback_folder_is_readable_by_its_owner_only(tmp_path):
    tmp = _temp(tmp_path)
    out, _ = _run(tmp_path, tmp)
    for folder in (_fallback(tmp), _fallback(tmp) / "boundscheck"):
        assert stat.S_IMODE(folder.stat().st_mode) == 0o700, folder


def test_numba_caches_in_the_folder_chosen(tmp_path):
    tmp = _temp(tmp_path)
    out, _ = _run(tmp_path, tmp)
    chosen = os.path.join(out["fallback"], "boundscheck")
    assert out["fallback"] == str(_fallback(tmp))
    assert out["cache_dir"] == chosen and out["cache"] == "_Cache"
    assert out["cache_path"].startswith(chosen + os.sep)
    assert list(Path(out["cache_path"]).glob("*.nbi")), "nothing was cached where numba was told"


def test_a_world_writable_folder_is_not_used(tmp_path):
    tmp = _temp(tmp_path)
    folder = _fallback(tmp)
    folder.mkdir()
    folder.chmod(0o777)
    _refused(tmp_path, tmp, "can be written by other users (mode 777)", folder)


@as_root
def test_a_folder_of_another_user_is_not_used_nor_its_index_loaded(tmp_path):
    # the cache's layout where a safe run puts it, then another user's folder with that
    # layout and a pickled index that runs code when loaded
    out, _ = _run(tmp_path, _temp(tmp_path, "learn"))
    index = next(Path(out["cache_path"]).glob("*.nbi"))
    relative = index.relative_to(Path(out["fallback"]))
    tmp = _temp(tmp_path)
    folder = _fallback(tmp)
    planted = folder / relative
    planted.parent.mkdir(parents=True)
    marker = tmp_path / "ran"
    planted.write_bytes(pickle.dumps(_Payload(marker)))
    for path in [folder, *folder.rglob("*")]:
        os.chown(path, OTHER_UID, OTHER_UID)
    folder.chmod(0o755)  # written by its owner only: the owner alone makes it unsafe
    _refused(tmp_path, tmp, f"belongs to another user (uid {OTHER_UID})", folder, marker)


def test_a_link_planted_at_the_path_is_not_followed(tmp_path):
    tmp = _temp(tmp_path)
    target = tmp_path / "elsewhere"
    target.mkdir(mode=0o700)
    _fallback(tmp).symlink_to(target)
    _refused(tmp_path, tmp, "is a symbolic link", target)


def test_an_own_folder_others_can_only_read_is_closed_to_them(tmp_path):
    folder = tmp_path / "cache"
    folder.mkdir()
    folder.chmod(0o755)  # as earlier versions left it
    assert unsafe_reason(str(folder)) is None
    assert stat.S_IMODE(folder.stat().st_mode) == 0o700


def test_a_folder_others_can_rename_is_not_used(tmp_path):
    parent = tmp_path / "open"
    parent.mkdir()
    parent.chmod(0o777)  # world-writable, not sticky: anyone can swap the folder for theirs
    assert "rename" in unsafe_reason(str(parent / "cache"))
