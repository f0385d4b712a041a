"""A service a lab can share: users with keys, roles, owners, read access, quotas, the audit
log. Real HTTP handling (in-process ASGI) on a real SQLite file; users made by the real CLI
where the CLI is what is tested."""

import contextlib
import hashlib
import sqlite3

import pytest

from core.specs.presets import TINY_FIELDS
from service.storage import users
from service.storage.db import make_engine, make_sessionmaker
from service.storage.models import Role
from tests.service.conftest import SPEC, client_for
from tests.system.conftest import metarl

SWEEP = {"tasks": ["reach-v3"], "algorithms": ["maml"], "seeds": [0, 1], "settings": TINY_FIELDS}


def bearer(key: str) -> dict[str, str]:
    return {"Authorization": f"Bearer {key}"}


def add_users(data_dir, **roles: Role) -> dict[str, dict[str, str]]:
    """{name: its Authorization header}, written by the store as `metarl users add` does."""
    sessions = make_sessionmaker(make_engine(f"sqlite:///{data_dir / 'metarl.sqlite'}"))
    with sessions() as session:
        return {name: bearer(users.add_user(session, name, role)) for name, role in roles.items()}


@pytest.fixture
def lab(tmp_path):
    """A service with four users; yields (client, {name: headers}, data dir)."""
    with client_for(tmp_path, user_quota=3) as api:  # migrates the database
        keys = add_users(
            tmp_path, reader=Role.READ, alice=Role.SUBMIT, bob=Role.SUBMIT, boss=Role.ADMIN
        )
        yield api, keys, tmp_path


@pytest.mark.subprocess
def test_the_cli_prints_a_key_once_and_the_database_holds_only_its_hash(tmp_path):
    data = ["--data-dir", str(tmp_path)]
    added = metarl("users", *data, "add", "alice", "--role", "submit")
    assert added.returncode == 0, added.stderr
    key = added.stdout.strip().splitlines()[-1]
    assert key.startswith("mrl_") and len(key) > 40
    with contextlib.closing(sqlite3.connect(tmp_path / "metarl.sqlite")) as db:
        [(stored,)] = db.execute("SELECT key_hash FROM users WHERE name = 'alice'").fetchall()
    assert stored == hashlib.sha256(key.encode()).hexdigest()
    assert key.encode() not in (tmp_path / "metarl.sqlite").read_bytes()
    listed = metarl("users", *data, "list")
    assert "alice\tsubmit\tactive" in listed.stdout and key not in listed.stdout
    taken = metarl("users", *data, "add", "alice", "--role", "admin")
    assert taken.returncode == 2 and "exists already" in taken.stderr

    with client_for(tmp_path) as api:
        assert api.post("/experiments", json=SPEC, headers=bearer(key)).status_code == 201
        rotated = metarl("users", *data, "rotate", "alice").stdout.strip().splitlines()[-1]
        assert api.post("/experiments", json=SPEC, headers=bearer(key)).status_code == 401
        assert api.post("/experiments", json=SPEC, headers=bearer(rotated)).status_code == 201
        assert metarl("users", *data, "revoke", "alice").returncode == 0
        assert api.post("/experiments", json=SPEC, headers=bearer(rotated)).status_code == 401
        assert api.get("/experiments").json()["total"] == 2  # revoked: still alice's
    assert "alice\tsubmit\trevoked" in metarl("users", *data, "list").stdout
    unknown = metarl("users", *data, "revoke", "nobody")
    assert unknown.returncode == 2 and "no user 'nobody'" in unknown.stderr


def test_roles_and_owners_decide_who_may_submit_and_change_what(lab):
    api, keys, _ = lab
    assert api.post("/experiments", json=SPEC).status_code == 401
    refused = api.post("/experiments", json=SPEC, headers=keys["reader"])
    assert refused.status_code == 403 and "role read" in refused.json()["detail"]
    assert api.get("/experiments").json()["total"] == 0  # refusals store nothing

    mine = api.post("/experiments", json=SPEC, headers=keys["alice"]).json()
    assert mine["owner"] == "alice"
    sweep = api.post("/sweeps", json=SWEEP, headers=keys["bob"]).json()
    assert sweep["owner"] == "bob" and {e["owner"] for e in sweep["experiments"]} == {"bob"}

    cancel = f"/experiments/{mine['id']}/cancel"
    taken = api.post(cancel, headers=keys["bob"])
    assert taken.status_code == 403 and "belongs to alice" in taken.json()["detail"]
    assert api.post(cancel, headers=keys["reader"]).status_code == 403
    assert api.post(cancel).status_code == 401
    assert api.get(f"/experiments/{mine['id']}").json()["cancel_requested"] is False
    assert api.post(cancel, headers=keys["alice"]).status_code == 200

    bobs = sweep["experiments"][0]["id"]
    assert (
        api.patch(f"/experiments/{bobs}", json={"priority": 5}, headers=keys["alice"]).status_code
        == 403
    )
    assert (
        api.patch(f"/experiments/{bobs}", json={"priority": 5}, headers=keys["bob"]).status_code
        == 200
    )
    assert (
        api.patch(f"/experiments/{bobs}", json={"priority": 7}, headers=keys["boss"]).status_code
        == 200
    )
    assert api.get(f"/experiments/{bobs}").json()["priority"] == 7

    owned = api.get("/experiments", params={"owner": "bob"}).json()
    assert owned["total"] == 2 and {e["owner"] for e in owned["items"]} == {"bob"}
    header = api.get(f"/sweeps/{sweep['id']}/metrics.csv").text.splitlines()[0]
    assert header.startswith("experiment_id,owner,task")


def test_the_api_token_is_an_admin_key_beside_the_users(tmp_path):
    with client_for(tmp_path, api_token="s3cret") as api:
        keys = add_users(tmp_path, alice=Role.SUBMIT)
        mine = api.post("/experiments", json=SPEC, headers=keys["alice"]).json()
        changed = api.patch(
            f"/experiments/{mine['id']}", json={"priority": 3}, headers=bearer("s3cret")
        )
        assert changed.status_code == 200
        mine = api.post("/experiments", json=SPEC, headers=bearer("s3cret")).json()
        assert mine["owner"] == users.API_TOKEN_ACTOR


def test_with_read_auth_every_read_needs_a_key(tmp_path):
    with client_for(tmp_path, read_auth=True) as api:
        keys = add_users(tmp_path, reader=Role.READ, alice=Role.SUBMIT)
        made = api.post("/experiments", json=SPEC, headers=keys["alice"]).json()
        sweep = api.post("/sweeps", json=SWEEP, headers=keys["alice"]).json()
        reads = [
            "/experiments",
            f"/experiments/{made['id']}",
            f"/experiments/{made['id']}/metrics",
            f"/experiments/{made['id']}/metrics.csv",
            f"/experiments/{made['id']}/plot.svg",
            f"/experiments/{made['id']}/policy",
            f"/experiments/{made['id']}/video",
            "/sweeps",
            f"/sweeps/{sweep['id']}",
            f"/sweeps/{sweep['id']}/metrics.csv",
            f"/sweeps/{sweep['id']}/report",
            f"/reports?ids={made['id']}",
        ]
        for path in reads:
            assert api.get(path).status_code == 401, path
            assert api.get(path, headers=bearer("mrl_wrong")).status_code == 401, path
            assert api.get(path, headers=keys["reader"]).status_code != 401, path
        assert api.get("/experiments", headers=keys["reader"]).json()["total"] == 3
        assert api.get("/health").status_code == 200  # for load balancers: no key
        assert api.get("/").status_code == 200  # the page asks for the key itself


def test_a_user_over_their_quota_gets_429_with_retry_after_and_nothing_is_stored(lab):
    api, keys, _ = lab  # quota: 3 queued or running per user
    assert api.post("/sweeps", json=SWEEP, headers=keys["alice"]).status_code == 201
    assert api.post("/experiments", json=SPEC, headers=keys["alice"]).status_code == 201
    full = api.post("/experiments", json=SPEC, headers=keys["alice"])
    assert full.status_code == 429 and full.headers["Retry-After"] == "60"
    assert "quota is 3" in full.json()["detail"]
    assert api.post("/sweeps", json=SWEEP, headers=keys["alice"]).status_code == 429
    assert api.get("/experiments", params={"owner": "alice"}).json()["total"] == 3
    assert api.post("/experiments", json=SPEC, headers=keys["bob"]).status_code == 201
    first = api.get("/experiments", params={"owner": "alice"}).json()["items"][0]
    api.post(f"/experiments/{first['id']}/cancel", headers=keys["alice"])
    # A cancel request stops a queued experiment at once: alice has room for one more.
    assert api.post("/experiments", json=SPEC, headers=keys["alice"]).status_code == 201


def test_every_write_is_in_the_audit_log_and_only_admins_read_it(lab):
    api, keys, _ = lab
    made = api.post("/experiments", json=SPEC, headers=keys["alice"]).json()
    api.post(f"/experiments/{made['id']}/cancel", headers=keys["bob"])  # 403
    api.post("/experiments", json=SPEC)  # 401
    api.post("/experiments", json={"task": "nope"}, headers=keys["alice"])  # 422
    assert api.get("/audit", headers=keys["alice"]).status_code == 403
    assert api.get("/audit").status_code == 401
    log = api.get("/audit", headers=keys["boss"]).json()
    entries = [(e["actor"], e["method"], e["path"], e["status_code"]) for e in log["items"]]
    assert entries == [
        ("alice", "POST", "/experiments", 422),
        (None, "POST", "/experiments", 401),
        ("bob", "POST", f"/experiments/{made['id']}/cancel", 403),
        ("alice", "POST", "/experiments", 201),
    ]
    assert {e["address"] for e in log["items"]} == {"testclient"}
    only_bob = api.get("/audit", params={"actor": "bob"}, headers=keys["boss"]).json()
    assert only_bob["total"] == 1
