"""benchmarks/study.py through a real service: results written per run, a rerun skips them."""

import csv
import json
import os
import shutil
import subprocess
import sys

import pytest

from core.machine import numeric_platform
from tests.conftest import ROOT
from tests.system.conftest import Server

pytestmark = [pytest.mark.subprocess, pytest.mark.ray]


def study(tmp_path, *extra: str) -> subprocess.CompletedProcess:
    command = [sys.executable, "benchmarks/study.py", "--study", "smoke", "--poll", "0.5"]
    command += ["--results", str(tmp_path / "results"), "--data", str(tmp_path / "data"), *extra]
    # An identity for --commit's commits, whatever the machine's git configuration.
    who = {
        f"GIT_{role}_{field}": "t"
        for role in ("AUTHOR", "COMMITTER")
        for field in ("NAME", "EMAIL")
    }
    env = {**os.environ, **who}
    return subprocess.run(command, cwd=ROOT, capture_output=True, text=True, timeout=600, env=env)


def test_the_study_script_records_each_run_and_resumes_by_skipping_them(tmp_path):
    results = tmp_path / "results"
    results.mkdir()
    subprocess.run(["git", "init", "-q"], cwd=results, check=True)
    (results / "elsewhere.txt").write_text("staged, not the study's")
    subprocess.run(["git", "add", "elsewhere.txt"], cwd=results, check=True)
    first = study(tmp_path, "--seeds", "0", "--commit")
    assert first.returncode == 0, first.stderr
    out = results / "smoke"
    assert sorted(p.name for p in (out / "runs").glob("*.csv")) == ["maml-s0.csv", "tilted-s0.csv"]
    summary = (out / "STUDY.md").read_text()
    assert "UNFINISHED" not in summary
    # One machine ran every claim, and each claim names its CPU platform.
    assert f"on a {numeric_platform()} CPU" in summary
    assert "Seeds whose arms' claims ran on more than one CPU platform: none" in summary
    # Each recorded run was committed at once, with the study's files and nothing else.
    log = subprocess.run(["git", "log", "--format=%s"], cwd=results, capture_output=True, text=True)
    assert log.stdout.split("\n")[:2] == [
        "study smoke: tilted-s0 recorded",
        "study smoke: maml-s0 recorded",
    ]
    status = subprocess.run(
        ["git", "status", "--porcelain"], cwd=results, capture_output=True, text=True
    )
    assert status.stdout.strip() == "A  elsewhere.txt"

    # The next session: a service on the same data (here one started by the test, shared by
    # the two invocations below, instead of one each).
    server = Server(tmp_path / "data").start()
    try:
        resumed_and_adopted(tmp_path, out, ["--url", server.url])
    finally:
        server.stop()


def resumed_and_adopted(tmp_path, out, url: list[str]) -> None:
    second = study(tmp_path, *url)  # both seeds: only seed 1 is missing
    assert second.returncode == 0, second.stderr
    assert second.stdout.count("(queued)") == 2 and "maml-s0" not in second.stdout
    rows = list(csv.DictReader((out / "sweep.csv").open()))
    assert {(r["arm"], r["seed"]) for r in rows} == {
        (a, s) for a in ("maml", "tilted") for s in ("0", "1")
    }
    assert all(r["final_test_success"] for r in rows if r["epoch"] == "1")
    report = (out / "report.md").read_text()
    assert "| tilted |" in report and "(n=2)" in report
    assert (out / "curves.svg").read_text().lstrip().startswith("<?xml")

    # Results lost, the service's run is still there: adopted by its spec, not run again
    # (idempotency keys expire; a study spans sessions).
    (out / "runs" / "maml-s0.csv").unlink()
    third = study(tmp_path, "--seeds", "0", *url)
    assert third.returncode == 0, third.stderr
    assert "maml-s0: experiment 1 (succeeded)" in third.stdout, third.stdout
    assert (out / "runs" / "maml-s0.csv").exists()


def test_a_run_stored_before_a_spec_field_existed_is_adopted():
    """The service hands back specs as stored; one from an older release lacks later fields."""
    sys.path.insert(0, str(ROOT / "benchmarks"))
    from study import STUDIES, adopt, spec_of

    spec = spec_of(STUDIES["smoke"], "tilted", 1)
    stored = spec.model_dump(mode="json")
    del stored["test_episodes"]  # added after the study's first runs, its default unchanged
    older = {"id": 7, "status": "succeeded", "spec": stored}
    other = {"id": 8, "status": "succeeded", "spec": {**stored, "seed": 2}}
    assert adopt([other, older], spec) is older
    assert adopt([other], spec) is None
    leftover = {"id": 3, "status": "failed", "spec": stored}
    latest = {"id": 9, "status": "failed", "spec": stored}
    assert adopt([leftover, latest], spec) is latest  # the newest of equal status
    # One stored before `env_backend` and `curvature` existed ran metaworld's envs and the
    # exact curvature: not this run, whose spec takes today's defaults.
    unnamed = {k: v for k, v in stored.items() if k not in ("env_backend", "curvature")}
    assert adopt([{"id": 10, "status": "succeeded", "spec": unnamed}], spec) is None


def test_a_pre_registered_study_runs_only_from_its_plans_commit():
    sys.path.insert(0, str(ROOT / "benchmarks"))
    from study import STUDIES, Study, check_frozen, git, plan_commit

    unplanned = Study("no-such-plan", {}, {}, (0,), pre_registered=True)
    assert "PLAN.md is not committed" in check_frozen(unplanned)
    planned = STUDIES["reach-v3-direct-2e6"]
    frozen = plan_commit(planned)
    assert frozen, "the study's PLAN.md is committed"
    # PLAN.md's commit holds the study's code: a later checkout is refused and told where to go.
    if git("rev-parse", "HEAD") != frozen:
        refusal = check_frozen(planned)
        assert refusal is not None and f"git worktree add ../frozen {frozen[:12]}" in refusal


def test_a_seed_whose_arms_ran_on_two_cpu_platforms_is_named(tmp_path):
    sys.path.insert(0, str(ROOT / "benchmarks"))
    from study import (
        STUDIES,
        claims_by_run,
        platform_spread,
        platforms_by_seed,
        recorded_experiments,
    )

    def claimed(*cpus: str | None) -> dict:
        history = [{"reason": "submitted", "provenance": None}]
        history += [
            {"reason": "claimed", "provenance": None if cpu is None else {"cpu": cpu}}
            for cpu in cpus
        ]
        return {"experiment": {"history": history}}

    runs = tmp_path / "runs"
    runs.mkdir()
    written = {
        "maml-s0": claimed("GenuineIntel AVX512"),
        "tilted-s0": claimed("GenuineIntel AVX512", "GenuineIntel AVX512"),
        "maml-s1": claimed(None),  # recorded before claims named their platform
        "tilted-s1": claimed("AuthenticAMD AVX2"),
    }
    for name, run in written.items():
        (runs / f"{name}.json").write_text(json.dumps(run))
    spread = platforms_by_seed(claims_by_run(recorded_experiments(tmp_path)), STUDIES["smoke"])
    assert spread == {1: {"maml-s1": ["not recorded"], "tilted-s1": ["AuthenticAMD AVX2"]}}
    named = platform_spread(1, spread[1])
    assert named == "1 (maml-s1: not recorded, tilted-s1: AuthenticAMD AVX2)"


def test_a_study_is_reported_against_its_control_as_against_maml(tmp_path):
    """--versus ARM pairs every arm with ARM: maml's difference to the control is the
    control's difference to maml, negated; the committed report-vs file is what it writes,
    and nothing else in the study's folder is rewritten."""
    study_dir = tmp_path / "reach-v3-direct-2e6"
    shutil.copytree(ROOT / "results" / "reach-v3-direct-2e6", study_dir)
    written = study_dir / "report-vs-tilted-direct-permuted.md"
    committed = written.read_text()
    written.unlink()
    before = {p.name: p.read_bytes() for p in study_dir.iterdir() if p.is_file()}
    command = [sys.executable, "benchmarks/study.py", "--study", "reach-v3-direct-2e6"]
    command += ["--results", str(tmp_path)]
    refused = subprocess.run(
        [*command, "--versus", "nope"], cwd=ROOT, capture_output=True, text=True
    )
    assert refused.returncode == 2 and "--versus: unknown arm 'nope'" in refused.stderr
    done = subprocess.run(
        [*command, "--versus", "tilted-direct-permuted"], cwd=ROOT, capture_output=True, text=True
    )
    assert done.returncode == 0, done.stderr
    after = {p.name: p.read_bytes() for p in study_dir.iterdir() if p.is_file()}
    assert after.pop("report-vs-tilted-direct-permuted.md") and after == before

    def final_difference(report: str, arm: str) -> float:
        """The arm's paired difference on the final meta-test (the last column)."""
        row = next(
            line
            for line in report.splitlines()
            if line.startswith(f"| {arm} |") and "sign-flip" in line
        )
        return float(row.split("|")[-2].split()[0])

    versus = written.read_text()
    assert versus == committed
    assert "minus tilted-direct-permuted: mean [95 % t CI]" in versus
    control = final_difference(before["report.md"].decode(), "tilted-direct-permuted")
    assert final_difference(versus, "maml") == -control != 0


def test_a_suite_runs_every_run_of_its_studies_once_and_an_arm_may_run_fewer_seeds():
    sys.path.insert(0, str(ROOT / "benchmarks"))
    from study import STUDIES, study_command, suite_queue

    pick_place = STUDIES["paper-budget/pick-place-v3-600"]
    assert pick_place.runs() == [("maml", 0), ("paper-delta", 0), ("maml", 1)]
    assert pick_place.plan_path == "results/paper-budget/PLAN.md"
    queued = [(study.name, arm, seed) for study, arm, seed in suite_queue("paper-budget")]
    planned = [
        (study.name, arm, seed)
        for study in STUDIES.values()
        if study.plan == "paper-budget"
        for arm, seed in study.runs()
    ]
    assert len(queued) == len(set(queued)) and sorted(queued) == sorted(planned)
    assert study_command(pick_place) == "python benchmarks/study.py --suite paper-budget"
    assert study_command(STUDIES["smoke"]) == "python benchmarks/study.py --study smoke"


def test_a_resume_point_keeps_rows_and_checkpoints_but_not_the_kept_policies(tmp_path):
    """The copy a fresh machine resumes from: every metric row and the latest checkpoint, no
    kept policy (the size a study commits at each stop); restored only where no database
    survived."""
    import dataclasses
    import sqlite3

    from core.run.learner import MetaLearner
    from core.specs.model import ExperimentSpec
    from service.storage import queue, results
    from service.storage.db import make_engine, make_sessionmaker
    from tests.service.conftest import SPEC, client_for, epoch_zero

    sys.path.insert(0, str(ROOT / "benchmarks"))
    from study import restore_resume_point, save_resume_point

    data = tmp_path / "data"
    with client_for(data) as api:
        created = api.post("/experiments", json=SPEC).json()
    learner = MetaLearner(ExperimentSpec(**SPEC))
    with make_sessionmaker(make_engine(f"sqlite:///{data / 'metarl.sqlite'}"))() as session:
        assert queue.claim_next(session, "w", 60).id == created["id"]
        for epoch in range(3):  # each meta-tested: each policy kept
            row = dataclasses.replace(epoch_zero(), epoch=epoch, test_success=0.5)
            results.record_epoch(session, created["id"], "w", row, 60, learner.state_dict())

    def count(path, table):
        with sqlite3.connect(path) as db:
            return db.execute(f"SELECT count(*) FROM {table}").fetchone()[0]

    assert count(data / "metarl.sqlite", "policy_snapshots") == 3
    point = tmp_path / "results" / "resume" / "metarl.sqlite"
    save_resume_point(data, point)
    assert count(point, "policy_snapshots") == 0
    assert count(point, "metrics") == 3 and count(point, "checkpoints") == 1
    fresh = tmp_path / "fresh"
    restore_resume_point(fresh, point)
    assert count(fresh / "metarl.sqlite", "metrics") == 3
    restore_resume_point(data, point)  # a surviving database is not replaced
    assert count(data / "metarl.sqlite", "policy_snapshots") == 3


def test_a_sequential_study_runs_its_sweep_until_the_rule_answers_and_records_it(tmp_path):
    """Two tiny pairs through the service's sequential sweep: both pairs recorded, the
    answer (whatever it is) in sequential.json, SEQUENTIAL.md and looks.svg, and STUDY.md
    finished; a rerun adopts the sweep and runs nothing again."""
    command = [sys.executable, "benchmarks/study.py", "--study", "smoke-sequential"]
    command += ["--poll", "0.5", "--results", str(tmp_path / "results")]
    command += ["--data", str(tmp_path / "data")]
    done = subprocess.run(command, cwd=ROOT, capture_output=True, text=True, timeout=600)
    assert done.returncode == 0, done.stderr
    out = tmp_path / "results" / "smoke-sequential"
    state = json.loads((out / "sequential.json").read_text())
    assert state["state"] == "stopped" and state["looks"][-1]["pairs"] == 2, state
    recorded = sorted(p.name for p in (out / "runs").glob("*.csv"))
    assert recorded == ["delta-s0.csv", "delta-s1.csv", "maml-s0.csv", "maml-s1.csv"]
    assert (out / "SEQUENTIAL.md").read_text().startswith("### Stopping rule")
    assert (out / "looks.svg").read_text().lstrip().startswith("<?xml")
    summary = (out / "STUDY.md").read_text()
    assert "UNFINISHED" not in summary and state["summary"] in summary
    again = subprocess.run(command, cwd=ROOT, capture_output=True, text=True, timeout=600)
    assert again.returncode == 0, again.stderr
    assert "sweep 1\n" in again.stdout and "recorded" not in again.stdout, again.stdout
