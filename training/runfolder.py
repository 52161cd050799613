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
import re
import shutil
import warnings
import zipfile
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from flockenv.provenance import atomic_write

__all__ = ["FORMAT", "POLICY_FILE", "RUN_JSON", "CHECKPOINTS", "PROGRESS", "Snapshot",
           "ObsNormalization", "PickleWarning", "write_snapshot", "read_snapshot",
           "checkpoint_path", "latest_snapshot", "truncate_progress", "clear_run_folder",
           "holds_a_run", "untrusted", "warn_pickle"]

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


def read_snapshot(path) -> Snapshot:
    """Read ``path`` without pickle; every defect is a ValueError naming the file."""
    path = Path(path)
    if not path.is_file():
        raise ValueError(f"{path} is missing")
    try:
        archive = np.load(path, allow_pickle=False)
        if not isinstance(archive, np.lib.npyio.NpzFile):
            raise ValueError("it is a single array, not an archive of arrays")
        with archive:
            flat = {name: archive[name] for name in archive.files}
    except ValueError as e:
        why = ("it holds pickled data, which is never loaded (a run folder holds plain arrays)"
               if "pickle" in str(e) else str(e))
        raise ValueError(f"{path} is not a readable {POLICY_FILE}: {why}") from None
    except (OSError, EOFError, zipfile.BadZipFile, KeyError, RuntimeError) as e:
        raise ValueError(f"{path} is not a readable {POLICY_FILE} (corrupt or truncated): "
                         f"{type(e).__name__}: {e}") from None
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

    def to_group(self) -> dict:
        return {"obs_mean": self.mean, "obs_var": self.var, "obs_count": self.count,
                "clip_obs": self.clip, "epsilon": self.epsilon}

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
