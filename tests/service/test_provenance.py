"""Provenance per attempt: each claim records the code that ran it, read back over the API."""

import subprocess

from core.machine import numeric_platform
from service import provenance
from service.storage import queue
from service.storage.db import make_engine, make_sessionmaker
from tests.service.conftest import SPEC, client_for
from workers.versions import BIT_DECIDING


def git(checkout, *args: str) -> str:
    done = subprocess.run(["git", *args], cwd=checkout, capture_output=True, text=True, check=True)
    return done.stdout.strip()


def commit_all(checkout, message: str) -> str:
    git(checkout, "add", "-A")
    git(checkout, "-c", "user.name=t", "-c", "user.email=t@t", "commit", "-q", "-m", message)
    return git(checkout, "rev-parse", "HEAD")


def test_a_run_resumed_on_another_commit_records_both_and_a_dirty_tree(tmp_path):
    checkout = tmp_path / "checkout"
    checkout.mkdir()
    git(checkout, "init", "-q")
    (checkout / "core.py").write_text("LR = 0.1\n")
    first = commit_all(checkout, "first")
    started = provenance.provenance(checkout)
    assert started["commit"] == first and started["dirty"] is False
    assert set(started["packages"]) == set(BIT_DECIDING)
    assert started["cpu"] == numeric_platform()

    data = tmp_path / "data"
    data.mkdir()
    with client_for(data) as api:
        created = api.post("/experiments", json=SPEC).json()
        sessions = make_sessionmaker(make_engine(f"sqlite:///{data / 'metarl.sqlite'}"))
        with sessions() as session:
            assert queue.claim_next(session, "pool-a", 60, provenance.of_claim(started, checkout))
            queue.release(session, created["id"], "pool-a", "the pool shut down")
        # The checkout moves on and is edited while the next pool runs.
        (checkout / "core.py").write_text("LR = 0.2\n")
        second = commit_all(checkout, "second")
        (checkout / "core.py").write_text("LR = 0.3\n")
        with sessions() as session:
            claim = provenance.of_claim(started, checkout)
            assert queue.claim_next(session, "pool-b", 60, claim)

        body = api.get(f"/experiments/{created['id']}").json()
    claims = [e for e in body["history"] if e["reason"] == "claimed"]
    assert body["claims"] == 2 and body["attempts"] == 1  # the release handed its attempt back
    assert [c["provenance"]["commit"] for c in claims] == [first, second]
    assert [c["provenance"]["dirty"] for c in claims] == [False, True]
    # The second pool's own process still ran the first commit's code.
    assert "pool_started_on" not in claims[0]["provenance"]
    assert claims[1]["provenance"]["pool_started_on"] == {"commit": first, "dirty": False}
    assert all(e["provenance"] is None for e in body["history"] if e["reason"] != "claimed")
