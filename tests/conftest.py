import contextlib
import os
import subprocess
import sys
from pathlib import Path

import pytest

from core.spec import ExperimentSpec

ROOT = Path(__file__).resolve().parents[1]


# A seconds-long experiment on a real Meta-World task (spec fields, as sent over HTTP).
TINY_FIELDS = dict(
    epochs=2,
    meta_batch_size=2,
    episodes_per_task=1,
    max_episode_steps=30,
    eval_every=1,
    n_test_tasks=2,
    final_test_tasks=2,
    hidden_sizes=[16],
)


def tiny_spec(**overrides) -> ExperimentSpec:
    """TINY_FIELDS with 50-step episodes and SPSA active from the first epoch."""
    values = {**TINY_FIELDS, "task": "reach-v3", "max_episode_steps": 50, "spsa_warmup_epochs": 0}
    values.update(overrides)
    return ExperimentSpec(**values)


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


def free_port() -> int:
    import socket

    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


class Server:
    """`metarl serve` as a real process on a loopback port, with its own data directory."""

    def __init__(self, data_dir: Path, env: dict | None = None, port: int | None = None) -> None:
        self.data_dir = data_dir
        self.port = port or free_port()
        self.url = f"http://127.0.0.1:{self.port}"
        self.env = {
            **os.environ,
            "METARL_RAY_NUM_CPUS": "2",
            "METARL_POLL_SECONDS": "0.2",
            "METARL_HEARTBEAT_SECONDS": "1",
            **(env or {}),
        }
        self.env.pop("RAY_ADDRESS", None)
        self.process: subprocess.Popen | None = None
        self.log = data_dir / f"server-{self.port}.log"

    def start(self, timeout: float = 120) -> "Server":
        import httpx

        self.data_dir.mkdir(parents=True, exist_ok=True)
        self.process = subprocess.Popen(
            [
                sys.executable,
                "-m",
                "service.cli",
                "serve",
                "--port",
                str(self.port),
                "--data-dir",
                str(self.data_dir),
            ],
            cwd=ROOT,
            env=self.env,
            stdout=self.log.open("a"),
            stderr=subprocess.STDOUT,
            start_new_session=True,
        )
        import time

        deadline = time.time() + timeout
        while time.time() < deadline:
            assert self.process.poll() is None, self.log.read_text()[-3000:]
            try:
                if httpx.get(f"{self.url}/health", timeout=2).status_code == 200:
                    return self
            except httpx.TransportError:
                pass
            time.sleep(0.3)
        raise AssertionError(f"server did not start: {self.log.read_text()[-3000:]}")

    def signal_group(self, sig: int) -> None:
        """The server, its worker process and their local Ray."""
        import os

        assert self.process is not None
        os.killpg(self.process.pid, sig)

    def stop(self, sig: int = 15, timeout: float = 120) -> int:
        import signal

        assert self.process is not None
        if self.process.poll() is None:
            self.process.send_signal(sig)
        try:
            return self.process.wait(timeout)
        finally:
            if sig == signal.SIGKILL or self.process.returncode is None:
                # SIGKILL leaves the local Ray processes of the server behind: end them too.
                with contextlib.suppress(ProcessLookupError):
                    os.killpg(self.process.pid, signal.SIGKILL)


def wait_for(predicate, timeout: float = 300, interval: float = 0.3, what: str = "condition"):
    import time

    deadline = time.time() + timeout
    while time.time() < deadline:
        value = predicate()
        if value:
            return value
        time.sleep(interval)
    raise AssertionError(f"timed out waiting for {what}")


def tiny_flags(max_steps: int = 30, eval_every: int = 0) -> list[str]:
    """`metarl run|submit` flags of a seconds-long experiment: 2 epochs, 2 tasks, 1 episode."""
    return [
        "--task",
        "reach-v3",
        "--epochs",
        "2",
        "--meta-batch-size",
        "2",
        "--episodes-per-task",
        "1",
        "--max-episode-steps",
        str(max_steps),
        "--eval-every",
        str(eval_every),
    ]
