"""What ran an attempt: the checkout's commit, whether its tree was dirty, and the versions of
the packages that decide the bits. A pool records it with every claim (service/store.py), so a
run resumed on other code says so."""

from __future__ import annotations

import platform
import subprocess
from importlib.metadata import PackageNotFoundError, version
from pathlib import Path
from typing import Any

CHECKOUT = Path(__file__).resolve().parents[1]
PACKAGES = ("torch", "metaworld", "mujoco", "ray", "numpy")


def _git(checkout: Path, *args: str) -> str | None:
    try:
        done = subprocess.run(
            ["git", *args], capture_output=True, text=True, cwd=checkout, timeout=30
        )
    except (OSError, subprocess.TimeoutExpired):
        return None
    return done.stdout.strip() if done.returncode == 0 else None


def _version(package: str) -> str | None:
    try:
        return version(package)
    except PackageNotFoundError:
        return None


def provenance(checkout: Path = CHECKOUT) -> dict[str, Any]:
    """{commit, dirty, python, packages}; commit and dirty are None outside a git checkout
    (an image built without .git)."""
    commit = _git(checkout, "rev-parse", "HEAD")
    status = _git(checkout, "status", "--porcelain") if commit else None
    return {
        "commit": commit,
        "dirty": None if status is None else status != "",
        "python": platform.python_version(),
        "packages": {p: _version(p) for p in PACKAGES},
    }


def of_claim(at_start: dict[str, Any], checkout: Path = CHECKOUT) -> dict[str, Any]:
    """The provenance now, and the pool's own where its process loaded other code: new Ray
    actors import what the checkout holds now, the pool what it held when it started."""
    now = provenance(checkout)
    if (now["commit"], now["dirty"]) != (at_start["commit"], at_start["dirty"]):
        now["pool_started_on"] = {"commit": at_start["commit"], "dirty": at_start["dirty"]}
    return now
