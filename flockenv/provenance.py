"""What every result file records beside its numbers (package versions and the machine),
and how results are written, so that neither an interrupted run nor a neighbour writing
the same place can leave a mixture.

- One file (:func:`staged`, :func:`atomic_write`): written under a temporary name beside
  it, then renamed over the target, so that a reader sees the old file or the new one,
  never half of one.
- A folder of outputs (:func:`staged_folder`): the files are written into a stage, a
  hidden folder inside the target folder, and moved into place only when every one of
  them is complete.  The stage is first renamed from ``.stage.*`` to ``.commit.*`` (one
  atomic rename: the run has decided to publish), then each file is renamed into the
  folder.  A run killed before that rename leaves no output; one killed between the
  renames of its files leaves a ``.commit.*`` folder, which the next run into that folder
  completes, so the outputs appear all together or not at all.
- The lock (:func:`locked_folder`): a run holds an exclusive ``flock`` on
  ``.flockenv.lock`` in its output folder while it writes there; a second run into the
  same folder is refused at once, with the first run's process id.  The lock file is
  removed when the run ends; the kernel releases the lock of a killed run.
- Clean-up: every temporary name carries the writer's process id
  (``.NAME.flockenv-PID-XXXXXXXX``).  An exception removes its temporaries on the way
  out; those of a killed process are removed by the next run that checks or writes that
  folder (:func:`remove_stale`), once that process id is no longer running.

Where the platform has no ``fcntl`` (Windows), folders are not locked; the rest holds.
"""

from __future__ import annotations

import contextlib
import json
import os
import platform
import re
import shutil
import tempfile
from importlib import metadata
from pathlib import Path

__all__ = ["versions", "atomic_write", "staged", "write_text", "write_json", "file_mode",
           "locked_folder", "staged_folder", "refuse_existing", "remove_stale", "LOCK_FILE"]

_PACKAGES = ("flockenv", "numpy", "gymnasium", "pettingzoo", "matplotlib", "torch",
             "stable-baselines3", "ray", "numba")
#: The lock file of an output folder that a run is writing.
LOCK_FILE = ".flockenv.lock"
#: A temporary name: ``.NAME.flockenv-PID-XXXXXXXX`` and any suffix (tempfile's 8 characters).
_TEMPORARY = re.compile(r"\.(.+?)\.flockenv-(\d+)-[a-z0-9_]{8}")


def versions() -> dict:
    """Installed versions of the packages results depend on (absent ones are skipped)."""
    out = {"python": platform.python_version(), "platform": platform.platform()}
    for name in _PACKAGES:
        try:
            out[name] = metadata.version(name)
        except metadata.PackageNotFoundError:
            pass
    return out


def file_mode() -> int:
    """The mode a plain ``open(path, "w")`` gives a new file (0o666 less the umask)."""
    mask = os.umask(0o022)
    os.umask(mask)
    return 0o666 & ~mask


def _prefix(name: str) -> str:
    return f".{name}.flockenv-{os.getpid()}-"


# ------------------------------------------------------------------ one file
@contextlib.contextmanager
def staged(path, replace: bool = True):
    """A temporary path beside ``path`` with the same suffix (for a writer that opens
    files by name, or picks their format by the suffix); renamed over ``path`` when the
    block ends, removed when it raises.  ``replace=False``: a ``path`` that has appeared
    in the meantime is kept, and the block ends in a ValueError."""
    path = Path(path)
    fd, tmp = tempfile.mkstemp(prefix=_prefix(path.stem), suffix=path.suffix or ".tmp",
                               dir=path.parent)
    os.close(fd)
    try:
        yield Path(tmp)
        if not replace and path.exists():
            raise ValueError(f"{path} appeared while this run was writing it; it was kept "
                             f"(use --force to overwrite)")
        os.chmod(tmp, file_mode())
        os.replace(tmp, path)
    except BaseException:
        with contextlib.suppress(FileNotFoundError):
            os.unlink(tmp)
        raise


@contextlib.contextmanager
def atomic_write(path, mode: str = "w", replace: bool = True, **open_kwargs):
    """``with atomic_write(path) as f: f.write(...)``: ``path`` appears complete (flushed
    and synced, then renamed into place, :func:`staged`) when the block ends, and is left
    untouched when it raises."""
    with staged(path, replace) as tmp, open(tmp, mode, **open_kwargs) as f:
        yield f
        f.flush()
        os.fsync(f.fileno())


def write_text(path, text: str) -> None:
    with atomic_write(path, "w", encoding="utf-8") as f:
        f.write(text)


def write_json(path, doc, **dump_kwargs) -> None:
    """``doc`` as indented JSON (``dump_kwargs`` go to :func:`json.dumps`)."""
    write_text(path, json.dumps(doc, indent=2, **dump_kwargs))


# ------------------------------------------------------------------ stale temporaries
def _running(pid: int) -> bool:
    if pid == os.getpid():
        return True
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except (PermissionError, OSError):
        return True     # someone else's process, or a platform that cannot tell: keep
    return True


def _publish(commit: Path, folder: Path) -> None:
    for f in sorted(commit.iterdir()):
        if f.is_file():
            with contextlib.suppress(FileNotFoundError):
                os.replace(f, folder / f.name)
    shutil.rmtree(commit, ignore_errors=True)


def remove_stale(folder) -> None:
    """Remove the temporaries that killed processes left in ``folder``; complete the
    publication a killed run had begun (its ``.commit.*`` folder)."""
    folder = Path(folder)
    try:
        entries = list(folder.iterdir())
    except OSError:
        return
    for p in entries:
        m = _TEMPORARY.match(p.name)
        if m is None or _running(int(m.group(2))):
            continue
        with contextlib.suppress(OSError):
            if p.is_dir() and not p.is_symlink():
                if m.group(1) == "commit" and m.end() == len(p.name):
                    _publish(p, folder)
                else:
                    shutil.rmtree(p)
            else:
                p.unlink()


# ------------------------------------------------------------------ the lock
def _holder(path: Path) -> str:
    try:
        pid = path.read_text().strip()
    except OSError:
        pid = ""
    return f"pid {pid}" if pid.isdigit() else "its pid not yet recorded"


def _lock(folder: Path, option: str) -> int | None:
    """Lock ``folder`` (the file descriptor of its lock file), or a ValueError."""
    try:
        import fcntl
    except ImportError:
        return None
    path = folder / LOCK_FILE
    while True:
        fd = os.open(path, os.O_RDWR | os.O_CREAT, file_mode())
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            os.close(fd)
            raise ValueError(f"{option} {folder} is being written by another flockenv run "
                             f"({_holder(path)}): wait for it to end, or choose another "
                             f"folder") from None
        try:   # a run that ends removes its lock file: the one locked must be the one there
            same = os.path.samestat(os.fstat(fd), os.stat(path))
        except FileNotFoundError:
            same = False
        if same:
            os.ftruncate(fd, 0)
            os.write(fd, f"{os.getpid()}\n".encode())
            return fd
        os.close(fd)


def _unlock(folder: Path, fd: int | None) -> None:
    if fd is None:
        return
    with contextlib.suppress(FileNotFoundError):
        os.unlink(folder / LOCK_FILE)
    os.close(fd)


def _make(folder: Path, option: str) -> list[Path]:
    """Create ``folder`` and its missing parents; returns those created, deepest last."""
    missing = [p for p in (folder, *folder.parents) if not p.exists()][::-1]
    try:
        folder.mkdir(parents=True, exist_ok=True)
    except FileExistsError:
        raise ValueError(f"{option} {folder} is a file, not a folder") from None
    except OSError as e:
        raise ValueError(f"{option} {folder}: cannot create it ({e.strerror})") from None
    return missing


def _remove_empty(created: list[Path]) -> None:
    for p in reversed(created):
        with contextlib.suppress(OSError):
            p.rmdir()


@contextlib.contextmanager
def locked_folder(folder, option: str = "--out"):
    """Hold the lock of the output folder ``folder`` for the block (created, with its
    parents, when missing).  Another run holding it is a ValueError naming the folder
    and that run's pid.  When the block raises, folders created here that are still
    empty are removed again, so a run that fails leaves no trace."""
    folder = Path(folder)
    created = _make(folder, option)
    try:
        fd = _lock(folder, option)
    except BaseException:
        _remove_empty(created)
        raise
    try:
        remove_stale(folder)
        yield folder
    except BaseException:
        _unlock(folder, fd)
        _remove_empty(created)
        raise
    _unlock(folder, fd)


def refuse_existing(folder, names, option: str = "--out") -> None:
    """A ValueError when ``folder`` holds any of the files ``names``."""
    existing = [n for n in names if (Path(folder) / n).exists()]
    if existing:
        raise ValueError(f"{option} {folder} already holds {', '.join(existing)} "
                         f"(use --force to overwrite)")


@contextlib.contextmanager
def staged_folder(folder, option: str = "--out", force: bool = False, replaceable=()):
    """``with staged_folder(out) as stage:`` write the run's files into ``stage`` (files,
    not folders); when the block ends they are moved into ``out`` together, under its lock
    (:func:`locked_folder`).
    Existing files of the same names are replaced only with ``force`` or when named in
    ``replaceable``: that is checked again just before the move, so a file that appeared
    there during the run is kept (a ValueError, and nothing of this run is written).  When
    the block raises, nothing is moved and the stage is removed."""
    with locked_folder(folder, option) as out:
        stage = Path(tempfile.mkdtemp(prefix=_prefix("stage"), dir=out))
        try:
            yield stage
            clash = [f.name for f in sorted(stage.iterdir())
                     if not force and f.name not in replaceable and (out / f.name).exists()]
            if clash:
                raise ValueError(f"{option} {out} holds {', '.join(clash)}, written there "
                                 f"while this run was working: kept, and nothing of this run "
                                 f"was written (use --force to overwrite)")
            commit = stage.with_name(stage.name.replace(".stage.", ".commit.", 1))
            os.replace(stage, commit)
            stage = commit
            _publish(commit, out)
        finally:
            shutil.rmtree(stage, ignore_errors=True)
