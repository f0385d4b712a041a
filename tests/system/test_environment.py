"""The same numbers on every machine: the installed packages are the locked ones, and
`metarl doctor` and /health say so, or say what differs."""

import re
import subprocess
import sys

import pytest

from service.environment import lock_file, locked_versions, pins
from tests.service.conftest import client_for
from tests.system.conftest import metarl

pytestmark = pytest.mark.subprocess


def test_this_environment_is_exactly_the_lock():
    """What `./dev` (and `.ci/run`) installed: every locked version, nothing else but pip."""
    freeze = subprocess.run(
        [sys.executable, "-m", "pip", "freeze", "--all", "--exclude-editable"],
        capture_output=True,
        text=True,
        check=True,
    ).stdout
    installed = pins(freeze)
    installed.pop("pip")
    assert installed == locked_versions(lock_file())


def test_doctor_passes_on_the_lock_and_reproduces_the_golden_run():
    done = metarl("doctor")
    assert done.returncode == 0, done.stdout + done.stderr
    from core.run.golden import golden_runs, recorded

    # Every paper algorithm's run, and each backend run this platform has a record of.
    checked = [run for run in golden_runs() if run in (recorded() or {})]
    assert done.stdout.count(": reproduces (") == len(checked) >= 3
    assert "FAIL" not in done.stdout


def test_doctor_fails_loudly_on_a_package_that_is_not_the_locked_one(tmp_path):
    pins = lock_file().read_text()
    numpy = locked_versions(lock_file())["numpy"]
    other = tmp_path / "requirements.lock"
    other.write_text(pins.replace(f"numpy=={numpy}", "numpy==1.0.0"))
    done = metarl("doctor", "--lock", str(other), "--skip-golden")
    assert done.returncode == 1
    assert f"FAIL: numpy {numpy} is installed, the lock has 1.0.0" in done.stdout
    assert done.stdout.strip().splitlines()[-1].startswith("FAILED")
    missing = tmp_path / "nowhere.lock"
    done = metarl("doctor", "--lock", str(missing), "--skip-golden")
    assert done.returncode == 1 and f"no lock file at {missing}" in done.stdout


def test_health_and_version_say_which_code_and_packages_answer(tmp_path):
    with client_for(tmp_path) as api:
        health = api.get("/health").json()
    assert health["lock"] == "matches"
    assert health["versions"]["torch"] == locked_versions(lock_file())["torch"]
    assert health["version"] == api.app.version
    version = metarl("--version")
    assert version.returncode == 0
    assert version.stdout.strip() == f"metarl {health['version']}"
    assert re.fullmatch(r"metarl \d+\.\d+\.\d+ \(commit [0-9a-f]{12}(, dirty)?\)\n", version.stdout)
