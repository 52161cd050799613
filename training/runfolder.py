"""The run folder as data: what ``flockenv train`` writes, and how it is read back safely.

A run folder holds

- ``run.json``: the arguments, the flock config, package versions, and under
  ``policy`` the architecture of the network, so that it can be rebuilt from data;
  ``timesteps`` is the agent-steps of ``policy.npz``;
- ``policy.npz``: a numpy archive of plain arrays, read with ``allow_pickle=False``
  (nothing in it can run code): ``format``, ``timesteps``, and groups of arrays named
  ``GROUP/KEY``: ``policy/*`` the network's state dict, ``optimizer/*`` the optimiser's
  state (to resume), ``normalize/*`` the observation (and reward) statistics;
- ``checkpoints/policy_<STEPS>_steps.npz``: earlier snapshots in the same format;
- ``progress.csv`` (one row per update, appended on resume), TensorBoard event files
  and ``curve.png``.

Files another program wrote with pickle (stable-baselines3's ``model.zip`` and
``vecnormalize.pkl``, RLlib checkpoints) can run any code when they are loaded; they
are loaded only when the caller says it trusts them (``trust=True``,
``--trust-pickles``), with a warning.  Every file is written to a temporary name and
renamed (:func:`flockenv.provenance.atomic_write`).
"""

from __future__ import annotations

import csv
import io
import json
import os
import re
import shutil
import stat
import warnings
import zipfile
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from flockenv.provenance import atomic_write
from flockenv.training.limits import (MAX_ARRAY_BYTES, MAX_RECORD_BYTES, MAX_RECORD_DEPTH,
                                      MAX_SNAPSHOT_BYTES)

__all__ = ["FORMAT", "POLICY_FILE", "RUN_JSON", "CHECKPOINTS", "PROGRESS", "Snapshot",
           "ObsNormalization", "PickleWarning", "write_snapshot", "read_snapshot",
           "checkpoint_path", "latest_snapshot", "truncate_progress", "clear_run_folder",
           "holds_a_run", "untrusted", "warn_pickle", "open_regular", "read_json",
           "snapshot_headers"]

FORMAT = 1
POLICY_FILE = "policy.npz"
RUN_JSON = "run.json"
CHECKPOINTS = "checkpoints"
PROGRESS = "progress.csv"
STEP_COLUMN = "time/total_timesteps"
_CHECKPOINT = re.compile(r"policy_(\d+)_steps\.npz")
#: What a run of either trainer leaves in its folder: removed by ``--force``.
RUN_FILES = (RUN_JSON, POLICY_FILE, PROGRESS, "curve.png", "model.zip", "vecnormalize.pkl")
RUN_FOLDERS = (CHECKPOINTS, "checkpoint")
RUN_GLOBS = ("events.out.tfevents.*",)


class PickleWarning(UserWarning):
    """A file is being unpickled because the caller trusts it."""


def untrusted(files, what: str) -> ValueError:
    """The error for pickled ``files`` (``what`` names their kind) loaded without trust."""
    names = " and ".join(str(f) for f in files)
    return ValueError(f"{names} {'is' if len(files) == 1 else 'are'} {what}, stored with pickle: "
                      f"loading {'it' if len(files) == 1 else 'them'} can run any code its author "
                      f"put there. Load only files you trust: pass --trust-pickles (API: "
                      f"trust=True)")


def warn_pickle(files, why: str) -> None:
    names = " and ".join(str(f) for f in files)
    warnings.warn(f"unpickling {names} as asked (trust): {why}; pickles can run any code, so "
                  f"do this only with files you trust", PickleWarning, stacklevel=3)


# ------------------------------------------------------------------ reading files
_KINDS = ((stat.S_ISDIR, "a folder"), (stat.S_ISFIFO, "a named pipe"),
          (stat.S_ISCHR, "a character device"), (stat.S_ISBLK, "a block device"),
          (stat.S_ISSOCK, "a socket"))


def open_regular(path, what: str):
    """``path`` opened for binary reading, if it is a regular file (a symbolic link to one
    is followed).  A named pipe, a device, a socket or a folder is opened without
    blocking and refused before any read: a ValueError ``PATH is not a valid WHAT: ...``."""
    try:
        fd = os.open(path, os.O_RDONLY | getattr(os, "O_NONBLOCK", 0) | getattr(os, "O_BINARY", 0))
    except FileNotFoundError:
        raise ValueError(f"{path} is missing") from None
    except OSError as e:
        raise ValueError(f"{path} is not a valid {what}: it cannot be read ({e.strerror})") from None
    try:
        mode = os.fstat(fd).st_mode
        if not stat.S_ISREG(mode):
            kind = next((name for test, name in _KINDS if test(mode)), "not a regular file")
            raise ValueError(f"{path} is not a valid {what}: it is {kind}, not a regular file")
        if hasattr(os, "O_NONBLOCK"):
            os.set_blocking(fd, True)
        return os.fdopen(fd, "rb")
    except BaseException:
        os.close(fd)
        raise


def _depth(doc) -> int:
    """How deeply lists and objects nest in the JSON document ``doc`` (without recursion)."""
    deepest, stack = 0, [(doc, 1)]
    while stack:
        node, level = stack.pop()
        children = node.values() if isinstance(node, dict) else node if isinstance(node, list) else None
        if children is not None:
            deepest = max(deepest, level)
            if level <= MAX_RECORD_DEPTH:
                stack.extend((c, level + 1) for c in children)
    return deepest


def read_json(path, what: str, max_bytes: int | None = None):
    """The JSON document in ``path``, ``what`` naming the record (``run record``, ``recipe``).
    At most ``max_bytes`` (default :data:`~flockenv.training.limits.MAX_RECORD_BYTES`) are
    read, nesting is at most :data:`~flockenv.training.limits.MAX_RECORD_DEPTH` deep, and
    only a regular file is read (:func:`open_regular`); every defect is a ValueError naming
    the file."""
    limit = MAX_RECORD_BYTES if max_bytes is None else max_bytes
    with open_regular(path, what) as f:
        data = f.read(limit + 1)
    if len(data) > limit:
        raise ValueError(f"{path} is not a valid {what}: it is larger than "
                         f"{limit / 2**20:g} MiB, the most one may be")
    too_deep = ValueError(f"{path} is not a valid {what}: it nests lists and objects more "
                          f"than {MAX_RECORD_DEPTH} deep")
    try:
        doc = json.loads(data.decode("utf-8"))
    except RecursionError:
        raise too_deep from None
    except (UnicodeDecodeError, ValueError) as e:   # JSONDecodeError, over-long integers
        raise ValueError(f"{path} is not a valid {what}: it is not readable JSON ({e})") from None
    if _depth(doc) > MAX_RECORD_DEPTH:
        raise too_deep
    return doc


# ------------------------------------------------------------------ policy.npz
@dataclass(frozen=True)
class Snapshot:
    """A ``policy.npz`` as read: its path, its agent-steps and its groups of arrays."""

    path: Path
    timesteps: int
    groups: dict

    def group(self, name: str) -> dict:
        if name not in self.groups:
            raise ValueError(f"{self.path} is not a complete {POLICY_FILE}: it has no "
                             f"{name}/* arrays (it has {sorted(self.groups) or 'none'})")
        return self.groups[name]


def write_snapshot(path, *, timesteps: int, **groups) -> None:
    """``policy.npz`` at ``path``: ``groups`` are {name: {key: array}}."""
    flat = {"format": np.int64(FORMAT), "timesteps": np.int64(timesteps)}
    for name, arrays in groups.items():
        for key, value in arrays.items():
            flat[f"{name}/{key}"] = np.asarray(value)
    with atomic_write(path, "wb") as f:
        np.savez(f, **flat)


_PICKLED = "it holds pickled data, which is never loaded (a run folder holds plain arrays)"


def _member_header(archive: zipfile.ZipFile, info: zipfile.ZipInfo) -> tuple:
    """(shape, dtype) of the array ``info`` of ``archive``, from its npy header alone,
    which must agree with the size the archive declares for it."""
    fmt = np.lib.format
    with archive.open(info) as f:
        version = fmt.read_magic(f)
        if version == (1, 0):
            shape, _, dtype = fmt.read_array_header_1_0(f)
        elif version == (2, 0):
            shape, _, dtype = fmt.read_array_header_2_0(f)
        else:
            raise ValueError(f"{info.filename} is npy format {version}, not 1.0 or 2.0")
        offset = f.tell()
    if dtype.hasobject:
        raise ValueError(_PICKLED)
    if dtype.kind not in "fiub":
        raise ValueError(f"{info.filename} has dtype {dtype}, not numbers")
    nbytes = int(np.prod(shape, dtype=object)) * dtype.itemsize
    if nbytes != info.file_size - offset:
        raise ValueError(f"{info.filename}: its header describes {nbytes} bytes of shape "
                         f"{shape}, the archive declares {info.file_size - offset}")
    return tuple(int(n) for n in shape), dtype


def snapshot_headers(archive: zipfile.ZipFile) -> dict:
    """{array name: (shape, dtype)} of an open ``policy.npz``, read from the archive's
    directory and each array's npy header, nothing else decompressed.  The declared sizes
    must be within :data:`~flockenv.training.limits.MAX_ARRAY_BYTES` each and
    :data:`~flockenv.training.limits.MAX_SNAPSHOT_BYTES` together, and every array plain
    numbers (no objects, nothing pickled)."""
    infos = archive.infolist()
    names = [i.filename for i in infos]
    if len(set(names)) != len(names) or not all(n.endswith(".npy") for n in names):
        raise ValueError("its members must be distinct .npy arrays")
    big = [i.filename for i in infos if i.file_size > MAX_ARRAY_BYTES]
    if big:
        raise ValueError(f"{big[0]} would take {infos[names.index(big[0])].file_size} bytes, more "
                         f"than the {MAX_ARRAY_BYTES} an array may")
    total = sum(i.file_size for i in infos)
    if total > MAX_SNAPSHOT_BYTES:
        raise ValueError(f"its arrays would take {total} bytes, more than the "
                         f"{MAX_SNAPSHOT_BYTES} a {POLICY_FILE} may")
    return {i.filename[:-4]: _member_header(archive, i) for i in infos}


def _headers_of(fid) -> dict:
    if not zipfile.is_zipfile(fid):
        fid.seek(0)
        if fid.read(6) == b"\x93NUMPY":
            raise ValueError("it is a single array, not an archive of arrays")
        raise zipfile.BadZipFile("not a zip archive")
    fid.seek(0)
    with zipfile.ZipFile(fid) as archive:
        return snapshot_headers(archive)


def _arrays_of(fid) -> dict:
    with np.load(fid, allow_pickle=False) as archive:
        return {name: archive[name] for name in archive.files}


def _guarded(path, read):
    """``read()``, its failures a ValueError naming ``path``."""
    try:
        return read()
    except ValueError as e:
        why = _PICKLED if "pickle" in str(e) else str(e)
        raise ValueError(f"{path} is not a readable {POLICY_FILE}: {why}") from None
    except (OSError, EOFError, zipfile.BadZipFile, KeyError, RuntimeError) as e:
        raise ValueError(f"{path} is not a readable {POLICY_FILE} (corrupt or truncated): "
                         f"{type(e).__name__}: {e}") from None


def read_snapshot(path, check=None) -> Snapshot:
    """Read ``path`` without pickle; every defect is a ValueError naming the file.

    Before any array is decompressed, its declared size and npy header are checked
    (:func:`snapshot_headers`) and, when given, ``check(headers)`` is called with them
    ({name: (shape, dtype)}): it raises a ValueError for arrays that do not fit the
    record they belong to."""
    path = Path(path)
    with open_regular(path, POLICY_FILE) as fid:
        headers = _guarded(path, lambda: _headers_of(fid))
        if check is not None:
            check(headers)
        fid.seek(0)
        flat = _guarded(path, lambda: _arrays_of(fid))
    version, steps = flat.pop("format", None), flat.pop("timesteps", None)
    if version is None or version.shape != () or version.dtype.kind not in "iu":
        raise ValueError(f"{path} is not a {POLICY_FILE} of flockenv train: it has no format number")
    if int(version) != FORMAT:
        raise ValueError(f"{path} has format {int(version)}; this flockenv reads format {FORMAT}")
    if steps is None or steps.shape != () or steps.dtype.kind not in "iu" or int(steps) < 0:
        raise ValueError(f"{path} has no valid timesteps (an integer >= 0)")
    groups: dict[str, dict] = {}
    for name, value in flat.items():
        group, sep, key = name.partition("/")
        if not sep or not key:
            raise ValueError(f"{path} has an array {name!r} outside the groups GROUP/KEY")
        if value.dtype.kind not in "fiub":
            raise ValueError(f"{path}: {name} has dtype {value.dtype}, not numbers")
        if value.dtype.kind == "f" and not np.isfinite(value).all():
            raise ValueError(f"{path}: {name} holds NaN or infinite values")
        groups.setdefault(group, {})[key] = value
    return Snapshot(path, int(steps), groups)


@dataclass(frozen=True)
class ObsNormalization:
    """Running observation statistics and the one formula both trainers normalise with:
    ``clip((x - mean) / sqrt(var + epsilon), -clip, clip)`` as float32 (that of
    stable-baselines3's VecNormalize and of the RLlib path's SharedObsFilter)."""

    mean: np.ndarray
    var: np.ndarray
    count: float
    clip: float
    epsilon: float

    KEYS = ("obs_mean", "obs_var", "obs_count", "clip_obs", "epsilon")

    @classmethod
    def from_group(cls, arrays: dict, source, size: int) -> "ObsNormalization":
        missing = [k for k in cls.KEYS if k not in arrays]
        if missing:
            raise ValueError(f"{source}: the normalisation lacks {missing}")
        mean, var = np.asarray(arrays["obs_mean"], np.float64), np.asarray(arrays["obs_var"], np.float64)
        if mean.shape != (size,) or var.shape != (size,):
            raise ValueError(f"{source}: the normalisation statistics have shapes {mean.shape} "
                             f"and {var.shape}, but the policy takes {size} inputs: the files do "
                             f"not belong together")
        if (var < 0).any():
            raise ValueError(f"{source}: normalize/obs_var has negative entries")
        clip, eps = float(arrays["clip_obs"]), float(arrays["epsilon"])
        if not clip > 0 or not eps > 0:
            raise ValueError(f"{source}: clip_obs and epsilon must be > 0 (got {clip}, {eps})")
        return cls(mean, var, float(arrays["obs_count"]), clip, eps)

    def normalize(self, x: np.ndarray) -> np.ndarray:
        y = (x - self.mean) / np.sqrt(self.var + self.epsilon)
        return np.clip(y, -self.clip, self.clip).astype(np.float32)


# ------------------------------------------------------------------ the folder
def checkpoint_path(folder, steps: int) -> Path:
    return Path(folder) / CHECKPOINTS / f"policy_{int(steps)}_steps.npz"


def latest_snapshot(folder) -> Snapshot | None:
    """The snapshot of ``folder`` with the most agent-steps: ``policy.npz`` or one of
    ``checkpoints/`` (``policy.npz`` on a tie); None when there is none."""
    folder = Path(folder)
    candidates = []
    if (folder / POLICY_FILE).exists():
        candidates.append((-1, folder / POLICY_FILE))
    for p in (folder / CHECKPOINTS).glob("policy_*_steps.npz"):
        m = _CHECKPOINT.fullmatch(p.name)
        if m:
            candidates.append((int(m.group(1)), p))
    if not candidates:
        return None
    snapshots = [read_snapshot(p) for _, p in candidates]
    for s in snapshots:
        m = _CHECKPOINT.fullmatch(s.path.name)
        if m and int(m.group(1)) != s.timesteps:
            raise ValueError(f"{s.path} holds {s.timesteps} agent-steps, not the "
                             f"{int(m.group(1))} its name says")
    return max(snapshots, key=lambda s: (s.timesteps, s.path.name == POLICY_FILE))


def truncate_progress(path, steps: int) -> int:
    """Drop the rows of ``progress.csv`` logged after ``steps`` agent-steps (those of
    training that was lost, e.g. after an interrupt); returns the rows kept."""
    path = Path(path)
    if not path.exists():
        return 0
    text = path.read_text()
    rows = list(csv.reader(io.StringIO(text)))
    if not rows:
        return 0
    header, body = rows[0], rows[1:]
    if STEP_COLUMN not in header:
        raise ValueError(f"{path} has no {STEP_COLUMN} column: it is not a progress log of "
                         f"flockenv train")
    col = header.index(STEP_COLUMN)

    def step(row):
        try:
            return float(row[col])
        except (IndexError, ValueError):
            return float("inf")   # a torn last line: drop it

    kept = [r for r in body if len(r) == len(header) and step(r) <= steps]
    if len(kept) != len(body) or not text.endswith("\n"):
        out = io.StringIO()
        csv.writer(out, lineterminator="\n").writerows([header, *kept])
        with atomic_write(path, "w", newline="") as f:
            f.write(out.getvalue())
    return len(kept)


def holds_a_run(folder) -> list[str]:
    """The run files (names) in ``folder``."""
    folder = Path(folder)
    found = [n for n in (*RUN_FILES, *RUN_FOLDERS) if (folder / n).exists()]
    return found + sorted(p.name for g in RUN_GLOBS for p in folder.glob(g))


def clear_run_folder(folder) -> None:
    """Remove a previous run's files (only those a run writes; anything else stays)."""
    folder = Path(folder)
    for name in holds_a_run(folder):
        p = folder / name
        if p.is_dir() and not p.is_symlink():
            shutil.rmtree(p)
        else:
            p.unlink()
