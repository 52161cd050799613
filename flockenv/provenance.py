"""What every result file records beside its numbers: package versions and the machine."""

from __future__ import annotations

import platform
from importlib import metadata

__all__ = ["versions"]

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
