"""The command line's output paths: checked before the work, written whole after it.

Rules (the same for every ``flockenv`` command):

- a file output (``--json``, ``--plot``, ``--gif``, ``--mp4``, ``--trace``) goes into
  a folder that must exist already (a missing folder is a typo more often than a
  wish); the path must not be a folder; an existing file is replaced only with
  ``--force``;
- a folder output (``--out``) must not be a file; it is created, with its parents, only
  when the run starts writing there (:func:`flockenv.provenance.locked_folder`), so a
  command refused before that leaves no empty folder behind;
- the place must be writable (tried by creating a temporary file there, or in the
  nearest existing folder above a folder still to be created);
- every file is written under a temporary name beside it and renamed when complete
  (:func:`flockenv.provenance.staged`), the files of a folder output all together
  (:func:`flockenv.provenance.staged_folder`), so an interrupted command leaves the old
  files or none, never half of them; what a killed command left is removed here
  (:func:`flockenv.provenance.remove_stale`).

Every violation is a ``ValueError`` with one line naming the option and the path.
"""

from __future__ import annotations

import os
import tempfile
from pathlib import Path

from flockenv.provenance import remove_stale, staged

__all__ = ["check_file", "check_folder", "check_distinct", "staged"]


def _probe(folder: Path, option: str, path) -> None:
    try:
        fd, tmp = tempfile.mkstemp(prefix=f".probe.flockenv-{os.getpid()}-", dir=folder)
        os.close(fd)
        os.unlink(tmp)
    except OSError as e:
        raise ValueError(f"{option} {path}: cannot write in {folder} ({e.strerror})") from None


def _nearest_folder(path: Path, option: str, shown) -> Path:
    """The nearest existing ancestor of ``path``, which must be a folder."""
    for parent in path.parents:
        if parent.exists():
            if not parent.is_dir():
                raise ValueError(f"{option} {shown}: {parent} is a file, not a folder")
            return parent
    return Path.cwd()


def check_file(path, option: str, force: bool = False) -> Path | None:
    """Check the file output ``path`` of ``option`` (None: not asked for)."""
    if path is None:
        return None
    p = Path(path)
    if str(path).endswith(os.sep) or p.is_dir():
        raise ValueError(f"{option} {path} is a folder; give a file name")
    parent = p.parent
    if not parent.is_dir():
        _nearest_folder(p, option, path)
        raise ValueError(f"{option} {path}: the folder {parent} does not exist (create it first)")
    if p.exists() and not force:
        raise ValueError(f"{option} {path} exists (use --force to overwrite)")
    _probe(parent, option, path)
    remove_stale(parent)
    return p


def check_folder(path, option: str) -> Path:
    """Check the folder output ``path`` of ``option`` (created later, when written)."""
    p = Path(path)
    if p.exists() and not p.is_dir():
        raise ValueError(f"{option} {path} is a file, not a folder")
    if p.is_dir():
        _probe(p, option, path)
        remove_stale(p)
    else:
        _probe(_nearest_folder(p, option, path), option, path)
    return p


def check_distinct(**paths) -> None:
    """Two options naming one file would overwrite each other."""
    seen: dict[Path, str] = {}
    for option, p in paths.items():
        if p is None:
            continue
        key = Path(p).resolve()
        if key in seen:
            raise ValueError(f"{seen[key]} and {option} name the same file {p}")
        seen[key] = option
