"""The chaos benchmark, short: repeated faults of every kind during a sweep lose nothing.

Slow (left out of CI): each fault kind it draws from has its own test in CI, the actor and
the learner in test_workers, the worker, the service, the Ray runtime and a frozen pool in
test_faults; this one adds their combination, at 1.5-2 minutes."""

import subprocess
import sys

import pytest

from tests.conftest import ROOT

pytestmark = [pytest.mark.subprocess, pytest.mark.ray, pytest.mark.slow]


def test_a_sweep_under_repeated_faults_succeeds_with_every_epoch_once_and_equal_metrics():
    command = [sys.executable, "benchmarks/chaos.py", "--experiments", "2", "--epochs", "4"]
    command += ["--faults", "4", "--seed", "1", "--budget", "900"]
    result = subprocess.run(command, cwd=ROOT, capture_output=True, text=True, timeout=1200)
    assert result.returncode == 0, result.stdout + result.stderr[-3000:]
    assert "rows lost 0, doubled 0" in result.stdout
    assert "metrics equal to an uninterrupted run: 2/2" in result.stdout
    assert "faults injected: {}" not in result.stdout
