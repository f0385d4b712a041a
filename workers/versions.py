"""The versions that decide a run's bits, as one machine (a driver or a Ray node) has them.

Every node of a cluster rolls out episodes and computes updates, so a node with another torch,
mujoco or metaworld, or another kind of CPU, gives other numbers for the same spec and seed;
Ray itself also needs the same Ray and Python on every node. This module imports no Ray, so
the service's provenance and `metarl doctor` read the same list as the cluster check.
"""

from __future__ import annotations

import platform
from importlib.metadata import PackageNotFoundError, version

from core.machine import numeric_platform

BIT_DECIDING = ("torch", "metaworld", "mujoco", "gymnasium", "numpy", "ray")


def package_version(package: str) -> str | None:
    try:
        return version(package)
    except PackageNotFoundError:
        return None


def bit_deciding_versions() -> dict[str, str | None]:
    """{"python": ..., "cpu": ..., "torch": ..., ...}; None for a package that is not installed.
    `cpu` is the numeric platform (core/machine.py): the same packages on another CPU give
    other last digits."""
    return {"python": platform.python_version(), "cpu": numeric_platform()} | {
        p: package_version(p) for p in BIT_DECIDING
    }


def version_differences(
    ours: dict[str, str | None], theirs: dict[str, str | None]
) -> dict[str, tuple[str | None, str | None]]:
    """{name: (ours, theirs)} for every entry on which the two disagree."""
    return {
        name: (ours.get(name), theirs.get(name))
        for name in sorted(set(ours) | set(theirs))
        if ours.get(name) != theirs.get(name)
    }


class ClusterRefusedError(RuntimeError):
    """Joining the Ray cluster failed for a reason the user must fix: a missing or wrong
    RAY_AUTH_TOKEN, or a node with other versions."""


class VersionMismatchError(ClusterRefusedError):
    """A node of the cluster runs other versions than this driver: its numbers would differ."""
