"""This machine's packages against requirements.lock: what `metarl doctor` and /health say.

The lock (written by `./dev lock`) names every package and version the project is tested
with; a fresh `./dev`, `.ci/run` or Docker image installs exactly those. A machine that
differs may compute other numbers, so it is told before a study, not after.
"""

from __future__ import annotations

import functools
import os
import re
from dataclasses import dataclass
from importlib.metadata import distributions
from pathlib import Path

from service.provenance import CHECKOUT
from workers.versions import bit_deciding_versions

PROJECT = "metarl"
# pip is the installer, not an input of any run: `./dev` upgrades it before installing.
UNLOCKED = {PROJECT, "pip"}
PIN = re.compile(r"^([A-Za-z0-9][A-Za-z0-9._-]*)==([^\s;\\]+)", re.MULTILINE)


def normalized(name: str) -> str:
    """A distribution name as PEP 503 compares them (Foo_Bar.baz -> foo-bar-baz)."""
    return re.sub(r"[-_.]+", "-", name).lower()


def lock_file() -> Path:
    """METARL_LOCK_FILE, else the checkout's requirements.lock (the Docker image sets it)."""
    return Path(os.environ.get("METARL_LOCK_FILE") or CHECKOUT / "requirements.lock")


def pins(text: str) -> dict[str, str]:
    """{normalized name: version} of every `name==version` line: a pip requirements file,
    or what `pip freeze` prints."""
    return {normalized(name): version for name, version in PIN.findall(text)}


def locked_versions(path: Path) -> dict[str, str]:
    return pins(path.read_text())


def installed_versions() -> dict[str, str]:
    """{normalized name: version} of every distribution this interpreter sees."""
    found = {normalized(d.metadata["Name"]): d.version for d in distributions()}
    return {name: v for name, v in found.items() if name not in UNLOCKED}


@dataclass(frozen=True)
class Drift:
    """A package whose installed version is not the locked one (None: absent on that side)."""

    package: str
    locked: str | None
    installed: str | None

    @property
    def extra(self) -> bool:
        """Installed beside the locked set: no run imports it, so it warns, never fails."""
        return self.locked is None

    def describe(self) -> str:
        if self.installed is None:
            return f"{self.package} {self.locked} is locked but not installed"
        if self.locked is None:
            return f"{self.package} {self.installed} is installed but not in the lock"
        return f"{self.package} {self.installed} is installed, the lock has {self.locked}"


def drift(locked: dict[str, str], installed: dict[str, str]) -> list[Drift]:
    """Every locked package missing or at another version, then every unlocked extra."""
    names = sorted(locked.keys() | installed.keys())
    return [
        Drift(name, locked.get(name), installed.get(name))
        for name in names
        if locked.get(name) != installed.get(name)
    ]


def lock_state(path: Path | None = None) -> str:
    """ "matches", "differs (N packages)" or "no lock file", for this interpreter; extras
    alone still match."""
    path = path or lock_file()
    if not path.is_file():
        return "no lock file"
    differing = sum(not d.extra for d in drift(locked_versions(path), installed_versions()))
    return f"differs ({differing} packages)" if differing else "matches"


@functools.cache
def checked_at_start() -> tuple[str, dict[str, str | None]]:
    """(the lock state, the bit-deciding versions), read once per process for /health:
    packages do not change under a running service."""
    return lock_state(), bit_deciding_versions()
