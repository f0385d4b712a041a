import os
import subprocess
import sys
from pathlib import Path

import pytest

from core.spec import ExperimentSpec

ROOT = Path(__file__).resolve().parents[1]


def tiny_spec(**overrides) -> ExperimentSpec:
    """2 epochs, 2 tasks, 1 episode of 50 steps: seconds on a real Meta-World task."""
    values = dict(
        task="reach-v3",
        epochs=2,
        meta_batch_size=2,
        episodes_per_task=1,
        max_episode_steps=50,
        eval_every=1,
        n_test_tasks=2,
        hidden_sizes=(16,),
        spsa_warmup_epochs=0,
    )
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


@pytest.fixture
def spec_factory():
    return tiny_spec
