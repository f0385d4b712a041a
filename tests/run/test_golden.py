"""Golden metrics: a seconds-long run of each paper algorithm must give the recorded numbers
(core/run/golden.py says what they pin and how to record them again, on purpose)."""

import json
import os
import subprocess
import sys
import tomllib

import pytest

from core import NUMERIC_PINS
from core.machine import numeric_platform
from core.run.golden import (
    UNNAMED,
    VARIANT_RUNS,
    golden_rows,
    golden_runs,
    recorded,
    records,
)
from core.specs.model import ALGORITHMS
from tests.conftest import ROOT


@pytest.mark.parametrize("run", golden_runs())
def test_the_golden_metrics_hold(run):
    rows = recorded()  # this platform's record, else the unnamed one
    assert rows is not None, f"none for {numeric_platform()}: python -m core.run.golden --record"
    if run in VARIANT_RUNS and run not in rows:
        pytest.skip(
            f"{run} is not recorded for {numeric_platform()} (python -m core.run.golden --record)"
        )
    expected = rows[run]
    assert golden_rows(run, list(expected[0])) == expected


def test_every_platforms_record_has_every_algorithm_and_the_same_columns():
    platforms = records()
    assert UNNAMED in platforms
    columns = {tuple(rows[run][0]) for rows in platforms.values() for run in rows}
    assert len(columns) == 1
    assert all(set(ALGORITHMS) <= set(rows) <= set(golden_runs()) for rows in platforms.values())
    assert any(set(rows) == set(golden_runs()) for rows in platforms.values())


def platform_of_a_fresh_process(**env: str) -> str:
    base = {k: v for k, v in os.environ.items() if k not in NUMERIC_PINS}
    code = "from core.machine import numeric_platform; print(numeric_platform())"
    done = subprocess.run(
        [sys.executable, "-c", code], env={**base, **env}, capture_output=True, text=True
    )
    assert done.returncode == 0, done.stderr
    return done.stdout.strip()


@pytest.mark.skipif(not NUMERIC_PINS, reason="a CPU without AVX2 runs unpinned")
def test_a_process_of_ours_runs_the_pinned_kernels_unless_its_caller_set_other_ones():
    assert platform_of_a_fresh_process().endswith(" AVX2 pinned")
    # MKL's default branch: the process is named by the kernels it runs, not as pinned.
    assert platform_of_a_fresh_process(MKL_CBWR="").endswith(" AVX2")
    assert platform_of_a_fresh_process(ATEN_CPU_CAPABILITY="default").endswith(" DEFAULT")


def git(*args: str) -> str | None:
    done = subprocess.run(["git", *args], capture_output=True, text=True, cwd=ROOT)
    return done.stdout if done.returncode == 0 else None


def version_tuple(text: str) -> tuple[int, ...]:
    return tuple(int(part) for part in text.lstrip("v").split("."))


def project_version(pyproject: str) -> str:
    return tomllib.loads(pyproject)["project"]["version"]


# Where the golden record lived at a commit: core/run/ since the rooms by concern.
RECORD_PATHS = ("core/run/golden_metrics.json", "core/golden_metrics.json")


def test_numbers_that_change_for_a_recorded_platform_come_with_a_new_release():
    """A release is the commit that sets the version in pyproject.toml, with its section in
    CHANGELOG.md; found in the history (tags do not travel with a clone). A platform that
    release recorded, whose rows differ now, needs a newer version (a new platform's record
    needs none)."""
    if git("rev-parse", "--git-dir") is None:
        pytest.skip("not a git checkout: no release history to hold the numbers against")
    if git("rev-parse", "--is-shallow-repository") == "true\n":
        pytest.skip("a shallow clone: the release commit may be outside it")
    release = git("log", "-1", "--format=%H", "-G", "^version = ", "--", "pyproject.toml")
    assert release, "no commit in the history sets the version in pyproject.toml"
    release = release.strip()
    released_version = project_version(git("show", f"{release}:pyproject.toml") or "")
    section = f"## {released_version} "
    released_changelog = git("show", f"{release}:CHANGELOG.md") or ""
    assert any(line.startswith(section) for line in released_changelog.splitlines()), (
        f"release {released_version} ({release[:12]}) has no CHANGELOG.md section"
    )
    shown = (git("show", f"{release}:{path}") for path in RECORD_PATHS)
    released = json.loads(next((text for text in shown if text), "{}"))
    assert released, f"release {released_version} ({release[:12]}) holds no golden record"
    version = project_version((ROOT / "pyproject.toml").read_text())
    moved = [p for p, rows in records().items() if p in released and released[p] != rows]
    if moved:
        assert version_tuple(version) > version_tuple(released_version), (
            f"the golden numbers of {moved} differ from release {released_version}'s "
            f"({release[:12]}): bump the version in pyproject.toml and say why in CHANGELOG.md"
        )
    else:
        assert version_tuple(version) >= version_tuple(released_version)
