"""What every result file records beside its numbers (package versions and the machine),
and how it is written: to a temporary name in its own folder, then renamed over the
target, so that an interrupted write leaves the old file or the new one, never half."""

from __future__ import annotations

import contextlib
import json
import os
import platform
import tempfile
from importlib import metadata
from pathlib import Path

__all__ = ["versions", "atomic_write", "write_text", "write_json", "file_mode"]

_PACKAGES = ("flockenv", "numpy", "gymnasium", "pettingzoo", "matplotlib", "torch",
             "stable-baselines3", "ray", "numba")


def versions() -> dict:
    """Installed versions of the packages results depend on (absent ones are skipped)."""
    out = {"python": platform.python_version(), "platform": platform.platform()}
    for name in _PACKAGES:
        try:
            out[name] = metadata.version(name)
        except metadata.PackageNotFoundError:
            pass
    return out


@contextlib.contextmanager
def atomic_write(path, mode: str = "w", **open_kwargs):
    """``with atomic_write(path) as f: f.write(...)``: ``path`` appears complete (flushed
    and synced, then ``os.replace``d) when the block ends, and is left untouched when it
    raises; the temporary file (``.NAME.*.tmp`` beside it) is removed either way."""
    path = Path(path)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    try:
        with os.fdopen(fd, mode, **open_kwargs) as f:
            yield f
            f.flush()
            os.fsync(f.fileno())
        os.chmod(tmp, file_mode())
        os.replace(tmp, path)
    except BaseException:
        with contextlib.suppress(FileNotFoundError):
            os.unlink(tmp)
        raise


def file_mode() -> int:
    """The mode a plain ``open(path, "w")`` gives a new file (0o666 less the umask)."""
    mask = os.umask(0o022)
    os.umask(mask)
    return 0o666 & ~mask


def write_text(path, text: str) -> None:
    with atomic_write(path, "w", encoding="utf-8") as f:
        f.write(text)


def write_json(path, doc, **dump_kwargs) -> None:
    """``doc`` as indented JSON (``dump_kwargs`` go to :func:`json.dumps`)."""
    write_text(path, json.dumps(doc, indent=2, **dump_kwargs))
