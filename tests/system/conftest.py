"""Real processes: `metarl` and the service as subprocesses on loopback, a real Ray, Chromium,
PostgreSQL. The service tier's database fixtures are shared from its conftest."""

import json
import os
import subprocess
import sys
from datetime import datetime
from pathlib import Path

import pytest

from core.specs.presets import TINY_FIELDS
from service.cli.local import LocalService
from tests.conftest import ROOT
from tests.service.conftest import database_url, postgres_server  # noqa: F401 (fixtures)


def metarl(
    *args: str, timeout: float = 300, env: dict | None = None
) -> subprocess.CompletedProcess:
    """The installed console script's code, run as a real subprocess."""
    return subprocess.run(
        [sys.executable, "-m", "service.cli", *args],
        capture_output=True,
        text=True,
        timeout=timeout,
        cwd=ROOT,
        env={**os.environ, **(env or {})},
    )


@pytest.fixture(scope="session")
def local_ray():
    """One local Ray for the whole session, always shut down."""
    import ray

    from workers.cluster import connect_ray

    connect_ray(num_cpus=2)
    yield
    ray.shutdown()


# Fast polling and heartbeats, a 2-CPU local Ray: for every service process a test starts.
FAST = {
    "METARL_RAY_NUM_CPUS": "2",
    "METARL_POLL_SECONDS": "0.2",
    "METARL_HEARTBEAT_SECONDS": "1",
}


class Server(LocalService):
    """`metarl serve` as a real process on a loopback port, with its own data directory,
    polling and heartbeating fast, on a 2-CPU local Ray."""

    def __init__(
        self,
        data_dir: Path,
        env: dict | None = None,
        port: int | None = None,
        serve_args: tuple[str, ...] = (),
        own_ray: bool = True,
    ) -> None:
        env = {**FAST, **(env or {})}
        super().__init__(data_dir, env, port, own_ray=own_ray, serve_args=serve_args)

    def start(self, timeout: float = 120) -> "Server":
        super().start(timeout)
        return self


def most_at_once(intervals: list[tuple[datetime, datetime]]) -> int:
    """The largest number of [start, end] intervals that overlap at one instant."""
    edges = sorted([(start, 1) for start, _ in intervals] + [(end, -1) for _, end in intervals])
    running = peak = 0
    for _, step in edges:  # at a tie an end (-1) sorts first: touching is not overlapping
        running += step
        peak = max(peak, running)
    return peak


def tiny_flags(max_steps: int = 30, eval_every: int = 0) -> list[str]:
    """`metarl run|submit` flags of TINY_FIELDS on reach-v3: a spec flag where the field has
    one, `--set` for the rest."""
    from core.specs.model import SWEEP_LISTS
    from service.cli.spec_flags import SPEC_FLAGS

    fields = {
        **TINY_FIELDS,
        "task": "reach-v3",
        "max_episode_steps": max_steps,
        "eval_every": eval_every,
    }
    flags: list[str] = []
    for name, value in fields.items():
        if name in (*SWEEP_LISTS, *SPEC_FLAGS):
            flags += ["--" + name.replace("_", "-"), str(value)]
        else:
            flags += ["--set", f"{name}={json.dumps(value)}"]
    return flags
