"""Who may do what, route by route: every route the app serves x every kind of caller, on
SQLite and PostgreSQL. The routes come from the app itself, so a new route without an
access class here fails the test instead of skipping it."""

import re
import time

import httpx
import pytest

from service.cli.local import LocalService
from service.storage import users
from service.storage.db import make_engine, make_sessionmaker
from service.storage.models import Role
from tests.service.conftest import client_for
from tests.system.conftest import metarl
from tests.system.test_auth import SPEC, SWEEP, bearer

PUBLIC, READ, SUBMIT, OWN, ADMIN = "public", "read", "submit", "own", "admin"
UP = "up"  # public, but a key given is checked: it decides how much /health tells
ACCESS = {
    ("GET", "/health"): UP,
    ("GET", "/"): PUBLIC,
    ("GET", "/ui/{name}.js"): PUBLIC,
    ("GET", "/ui/experiments/{experiment_id}"): PUBLIC,
    ("GET", "/ui/compare"): PUBLIC,
    ("GET", "/openapi.json"): PUBLIC,
    ("GET", "/docs"): PUBLIC,
    ("GET", "/redoc"): PUBLIC,
    ("GET", "/ui/vendor/{name}"): PUBLIC,
    ("GET", "/favicon.ico"): PUBLIC,
    ("GET", "/experiments"): READ,
    ("GET", "/experiment-groups"): READ,
    ("GET", "/experiments/{experiment_id}"): READ,
    ("GET", "/experiments/{experiment_id}/metrics"): READ,
    ("GET", "/experiments/{experiment_id}/metrics.csv"): READ,
    ("GET", "/experiments/{experiment_id}/plot.{fmt}"): READ,
    ("GET", "/experiments/{experiment_id}/policy"): READ,
    ("GET", "/experiments/{experiment_id}/video"): READ,
    ("GET", "/sweeps"): READ,
    ("GET", "/sweeps/{sweep_id}"): READ,
    ("GET", "/sweeps/{sweep_id}/metrics.csv"): READ,
    ("GET", "/sweeps/{sweep_id}/plot.{fmt}"): READ,
    ("GET", "/sweeps/{sweep_id}/looks.{fmt}"): READ,
    ("GET", "/sweeps/{sweep_id}/report"): READ,
    ("GET", "/reports"): READ,
    ("POST", "/experiments"): SUBMIT,
    ("POST", "/sweeps"): SUBMIT,
    ("PATCH", "/experiments/{experiment_id}"): OWN,
    ("PATCH", "/sweeps/{sweep_id}"): OWN,
    ("POST", "/experiments/{experiment_id}/cancel"): OWN,
    ("POST", "/experiments/{experiment_id}/retry"): OWN,
    ("POST", "/sweeps/{sweep_id}/cancel"): OWN,
    ("GET", "/audit"): ADMIN,
}
CALLERS = ("anonymous", "revoked", "reader", "owner", "other", "admin")
REFUSED = {  # access class -> {caller: status}; every other caller is let through
    PUBLIC: {},
    UP: {"revoked": 401},
    READ: {"anonymous": 401, "revoked": 401},
    SUBMIT: {"anonymous": 401, "revoked": 401, "reader": 403},
    OWN: {"anonymous": 401, "revoked": 401, "reader": 403, "other": 403},
    ADMIN: {"anonymous": 401, "revoked": 401, "reader": 403, "owner": 403, "other": 403},
}
BODIES = {
    ("POST", "/experiments"): SPEC,
    ("POST", "/sweeps"): SWEEP,
    ("PATCH", "/experiments/{experiment_id}"): {"priority": 1},
    ("PATCH", "/sweeps/{sweep_id}"): {"name": "renamed"},
}


def served_routes(app) -> set[tuple[str, str]]:
    """(method, path template) of every route, those of included routers too."""
    found = set()
    for route in app.routes:
        candidates = (
            route.effective_candidates() if hasattr(route, "effective_candidates") else [route]
        )
        for candidate in candidates:
            for method in candidate.methods or ():
                if method != "HEAD":
                    found.add((method, candidate.path))
    return found


def test_every_route_admits_exactly_the_callers_its_access_class_allows(tmp_path, database_url):
    with client_for(tmp_path, database_url=database_url, read_auth=True) as api:
        assert served_routes(api.app) == set(ACCESS), "a route without an access class here"
        sessions = make_sessionmaker(make_engine(database_url))
        with sessions() as session:
            roles = dict(reader=Role.READ, owner=Role.SUBMIT, other=Role.SUBMIT)
            roles |= dict(admin=Role.ADMIN, revoked=Role.SUBMIT)
            headers = {name: bearer(users.add_user(session, name, r)) for name, r in roles.items()}
            users.revoke_user(session, "revoked")
        headers["anonymous"] = {}
        experiment = api.post("/experiments", json=SPEC, headers=headers["owner"]).json()
        sweep = api.post("/sweeps", json=SWEEP, headers=headers["owner"]).json()
        values = {"experiment_id": experiment["id"], "sweep_id": sweep["id"], "fmt": "svg"}
        values["name"] = "experiment"
        queries = {
            "/reports": f"?ids={experiment['id']}",
            "/ui/compare": f"?ids={experiment['id']}",
            "/experiment-groups": "?group_by=task",
        }

        answers = {}
        for (method, template), access in sorted(ACCESS.items()):
            path = template.format(**values) + queries.get(template, "")
            for caller in CALLERS:
                response = api.request(
                    method, path, json=BODIES.get((method, template)), headers=headers[caller]
                )
                expected = REFUSED[access].get(caller)
                got = response.status_code
                allowed = got not in (401, 403)
                if (expected is None and not allowed) or (expected is not None and got != expected):
                    answers[(method, template, caller)] = (got, expected or "allowed")
        assert answers == {}


# Safe on a lab network: each case below was seen to fail before its fix.


@pytest.fixture
def lab(tmp_path):
    """Authentication on (users), a quota of 2, the default priority ceiling (10)."""
    with client_for(tmp_path, user_quota=2, api_token=ADMIN_TOKEN) as api:
        sessions = make_sessionmaker(make_engine(f"sqlite:///{tmp_path / 'metarl.sqlite'}"))
        with sessions() as session:
            keys = {n: bearer(users.add_user(session, n, r)) for n, r in LAB_ROLES.items()}
        yield api, keys, tmp_path


ADMIN_TOKEN = "an-admin-token-" + "x7Qp2RtZ9kLm4VbN8cJw"
LAB_ROLES = {"alice": Role.SUBMIT, "bob": Role.SUBMIT, "boss": Role.ADMIN}


def database_bytes(data_dir) -> bytes:
    return b"".join(p.read_bytes() for p in data_dir.glob("metarl.sqlite*"))


def test_a_key_in_the_query_string_is_refused_and_stored_nowhere(lab):
    api, keys, data_dir = lab
    alice_key = keys["alice"]["Authorization"].removeprefix("Bearer ")
    for method in ("POST", "GET"):
        for query in ({"token": alice_key}, {"owner": alice_key}, {"key": "x"}):
            answer = api.request(method, "/experiments", params=query, json=SPEC)
            assert answer.status_code == 400, (method, query)
            assert "Authorization header" in answer.json()["detail"]
    api.post("/experiments", params={"access_token": ADMIN_TOKEN}, json=SPEC)
    assert api.get("/experiments", headers=keys["boss"]).json()["total"] == 0
    audit = api.get("/audit", headers=keys["boss"]).json()["items"]
    assert audit and all(e["status_code"] == 400 for e in audit)
    assert all("[redacted]" in e["path"] for e in audit if "owner" not in e["path"])
    stored = database_bytes(data_dir)
    assert alice_key.encode() not in stored and ADMIN_TOKEN.encode() not in stored


def test_the_access_log_and_the_audit_rows_keep_no_key_and_no_more_than_their_cap(lab):
    import logging

    from service.api.redaction import MAX_LOGGED_QUERY, AccessLogRedaction

    record = logging.LogRecord(
        "uvicorn.access", logging.INFO, "", 0, '%s - "%s %s HTTP/%s" %d',
        ("127.0.0.1:5", "POST", "/experiments?token=mrl_abc&task=reach-v3", "1.1", 400), None,
    )  # fmt: skip
    AccessLogRedaction(None).filter(record)
    assert "mrl_abc" not in record.getMessage() and "task=reach-v3" in record.getMessage()
    api, keys, _ = lab
    api.post("/experiments", params={"owner": "a" * 60_000}, json=SPEC, headers=keys["alice"])
    (row,) = api.get("/audit", headers=keys["boss"]).json()["items"]
    assert len(row["path"]) <= len("/experiments?") + MAX_LOGGED_QUERY + len("...[cut]")


def test_a_key_in_another_scheme_or_an_empty_bearer_is_refused_on_reads_too(lab):
    api, keys, _ = lab
    for header in ("Token junk", "Basic YWxpY2U6cHc=", "Bearer ", "Bearer"):
        answer = api.get("/experiments", headers={"Authorization": header})
        assert answer.status_code == 401, header
    assert api.get("/experiments").status_code == 200  # no header: an anonymous read
    assert api.get("/experiments", headers=keys["alice"]).status_code == 200


def test_a_retry_counts_against_the_quota(lab):
    api, keys, _ = lab  # quota 2
    ids = [api.post("/experiments", json=SPEC, headers=keys["alice"]).json()["id"] for _ in "ab"]
    for i in ids:
        assert api.post(f"/experiments/{i}/cancel", headers=keys["alice"]).status_code == 200
    assert api.post("/experiments", json=SPEC, headers=keys["alice"]).status_code == 201
    assert api.post(f"/experiments/{ids[0]}/retry", headers=keys["alice"]).status_code == 200
    refused = api.post(f"/experiments/{ids[1]}/retry", headers=keys["alice"])
    assert refused.status_code == 429 and "quota is 2" in refused.json()["detail"]
    assert api.get(f"/experiments/{ids[1]}").json()["status"] == "cancelled"


def test_idempotency_keys_live_in_each_users_namespace_and_replay_before_the_quota(lab):
    api, keys, _ = lab
    reuse = {"Idempotency-Key": "K"}
    bobs = api.post("/experiments", json=SPEC, headers={**keys["bob"], **reuse})
    alices = api.post("/experiments", json=SPEC, headers={**keys["alice"], **reuse})
    assert bobs.status_code == 201 and alices.status_code == 201
    assert (bobs.json()["owner"], alices.json()["owner"]) == ("bob", "alice")
    assert alices.json()["id"] != bobs.json()["id"]
    api.post("/experiments", json=SPEC, headers=keys["alice"])  # alice is at her quota (2)
    replay = api.post("/experiments", json=SPEC, headers={**keys["alice"], **reuse})
    assert replay.status_code == 200 and replay.json()["id"] == alices.json()["id"]
    assert api.post("/experiments", json=SPEC, headers=keys["alice"]).status_code == 429


def test_only_admins_give_a_priority_above_the_ceiling(lab):
    api, keys, _ = lab  # ceiling 10
    high = {"priority": 1000}
    refused = api.post("/experiments", json=SPEC, params=high, headers=keys["alice"])
    assert refused.status_code == 403 and "above 10" in refused.json()["detail"]
    sweep = api.post("/sweeps", json={**SWEEP, **high}, headers=keys["alice"])
    assert sweep.status_code == 403
    mine = api.post("/experiments", json=SPEC, params={"priority": 10}, headers=keys["alice"])
    assert mine.status_code == 201
    path = f"/experiments/{mine.json()['id']}"
    assert api.patch(path, json=high, headers=keys["alice"]).status_code == 403
    assert api.patch(path, json=high, headers=keys["boss"]).json()["priority"] == 1000


@pytest.mark.subprocess
def test_a_weak_admin_token_is_refused_on_a_network_address(tmp_path):
    for weak in ("a", " ", "x" * 40, "short-but-random-9f3K"):
        refused = metarl(
            "serve", "--host", "0.0.0.0", "--data-dir", str(tmp_path), "--no-workers",
            env={"METARL_API_TOKEN": weak},
        )  # fmt: skip
        assert refused.returncode != 0, weak
        assert "refusing METARL_API_TOKEN" in refused.stderr and "Traceback" not in refused.stderr


def test_the_cli_takes_its_key_from_a_file_or_the_environment_and_warns_on_the_command_line(
    tmp_path, monkeypatch, capsys
):
    import argparse

    from service.cli.remote import client_token

    key_file = tmp_path / "key"
    key_file.write_text("mrl_from_file\n")
    args = argparse.Namespace(token_file=str(key_file), token=None)
    assert client_token(args) == "mrl_from_file"
    monkeypatch.setenv("METARL_TOKEN", "mrl_from_env")
    assert client_token(argparse.Namespace(token_file=None, token=None)) == "mrl_from_env"
    assert capsys.readouterr().err == ""
    assert client_token(argparse.Namespace(token_file=None, token="mrl_typed")) == "mrl_typed"
    assert "visible to other users in `ps`" in capsys.readouterr().err


@pytest.mark.subprocess
def test_serve_starts_on_a_password_protected_postgresql_and_prints_no_password(tmp_path):
    from tests.service.postgres import binaries, new_database, temporary_server

    if binaries() is None:
        pytest.skip("PostgreSQL's binaries are not installed")
    password = "pg-pass-" + "Zq81xW"
    with temporary_server(password=password) as server_url:
        url = new_database(server_url)
        service = LocalService(tmp_path, {"DATABASE_URL": url}, serve_args=("--no-workers",))
        service.start(timeout=120)
        try:
            assert httpx.get(f"{service.url}/health").status_code == 200
        finally:
            service.stop()
        printed = service.log.read_text()
        assert "metarl serving on" in printed and password not in printed


def test_the_data_directory_and_database_it_makes_are_private_and_others_get_a_warning(
    tmp_path, caplog
):
    import stat

    fresh = tmp_path / "fresh"
    with client_for(fresh) as api:
        api.post("/experiments", json=SPEC)  # a write: the -wal and -shm files exist now
    assert stat.S_IMODE(fresh.stat().st_mode) == 0o700
    files = list(fresh.glob("metarl.sqlite*"))
    assert len(files) >= 1 and all(stat.S_IMODE(f.stat().st_mode) == 0o600 for f in files)
    shared = tmp_path / "shared"
    shared.mkdir(mode=0o755)
    (shared / "metarl.sqlite").touch(mode=0o644)
    shared.chmod(0o755)
    (shared / "metarl.sqlite").chmod(0o644)
    with caplog.at_level("WARNING"), client_for(shared):
        pass
    warned = " ".join(r.getMessage() for r in caplog.records)
    assert "can be read by other users" in warned and "chmod 600" in warned


def test_only_the_services_own_host_names_are_answered(tmp_path):
    with client_for(tmp_path, allowed_hosts=["lab-7.example"]) as api:
        for host in ("127.0.0.1:8000", "localhost", "[::1]:8000", "lab-7.example:8000"):
            assert api.get("/experiments", headers={"Host": host}).status_code == 200, host
        rebound = api.post("/experiments", json=SPEC, headers={"Host": "evil.example:8000"})
        assert rebound.status_code == 400 and "METARL_ALLOWED_HOSTS" in rebound.json()["detail"]
        assert api.get("/experiments").json()["total"] == 0


def test_a_cross_origin_write_is_refused_whatever_its_content_type(tmp_path):
    with client_for(tmp_path) as api:  # authentication off: the case that needs it most
        made = api.post("/experiments", json=SPEC).json()
        cancel = f"/experiments/{made['id']}/cancel"
        foreign = [
            {"Origin": "http://evil.example", "Content-Type": "text/plain"},
            {"Origin": "null"},
            {"Referer": "http://evil.example/page.html"},
            {"Origin": "http://127.0.0.1:9999"},  # another port is another origin
        ]
        for headers in foreign:
            assert api.post(cancel, headers=headers).status_code == 403, headers
        assert api.get(f"/experiments/{made['id']}").json()["status"] == "queued"
        assert api.post(cancel, headers={"Origin": "http://127.0.0.1"}).status_code == 200


def test_every_answer_carries_the_headers_that_keep_pages_unframed(tmp_path):
    with client_for(tmp_path) as api:
        for path in ("/", "/experiments", "/ui/compare", "/openapi.json"):
            headers = api.get(path).headers
            assert headers["x-frame-options"] == "DENY", path
            assert headers["x-content-type-options"] == "nosniff"
            assert headers["referrer-policy"] == "same-origin"
            assert "frame-ancestors 'none'" in headers["content-security-policy"]


def test_pages_run_no_inline_script_and_the_scripts_they_load_are_served(tmp_path):
    with client_for(tmp_path) as api:
        for path in ("/", "/ui/experiments/1", "/ui/compare?ids=1"):
            page = api.get(path)
            assert "script-src 'self'" in page.headers["content-security-policy"], path
            assert "<script>" not in page.text, path
            for script in re.findall(r'<script src="([^"]+)"', page.text):
                assert api.get(script).headers["content-type"].startswith("text/javascript")
        assert api.get("/ui/nothing.js").status_code == 404


def test_under_read_auth_the_shells_and_health_tell_an_anonymous_caller_nothing(tmp_path):
    with client_for(tmp_path, read_auth=True, api_token=ADMIN_TOKEN) as api:
        admin = {"Authorization": f"Bearer {ADMIN_TOKEN}"}
        ml10 = api.post("/experiments", json={**SPEC, "task": "ML10"}, headers=admin).json()
        sweep = api.post("/sweeps", json=SWEEP, headers=admin).json()
        members = [e["id"] for e in sweep["experiments"]]
        # The same shell for an experiment that exists and one that does not.
        shell = api.get(f"/ui/experiments/{ml10['id']}")
        assert shell.status_code == 200 and shell.text == api.get("/ui/experiments/999").text
        assert "pick-place" not in shell.text and "ML10" not in shell.text
        compare = api.get(f"/ui/compare?sweep={sweep['id']}")
        assert compare.status_code == 200 and compare.text == api.get("/ui/compare?sweep=999").text
        assert not any(f"[{i}" in compare.text or f"{i}]" in compare.text for i in members)
        anonymous = api.get("/health").json()
        assert anonymous["status"] == "ok"
        assert {k for k, v in anonymous.items() if v is not None} == {"status"}
        full = api.get("/health", headers=admin).json()
        assert full["queued"] == 1 + len(members) and full["versions"]["torch"]
        # ... and the key-holder's page gets the classes from the API.
        shown = api.get(f"/experiments/{ml10['id']}", headers=admin).json()
        assert "pick-place-v3" in shown["classes"]["train"] and shown["held_out_goals"] == 250


def test_a_refused_write_with_a_valid_key_names_its_sender_and_rows_keep_request_order(lab):
    api, keys, _ = lab
    alice = keys["alice"]
    api.post(
        "/experiments", content=b"{not json", headers={**alice, "Content-Type": "application/json"}
    )
    api.post("/experiments", content=b"x" * 70_000, headers=alice)  # over the body limit
    api.post("/no-such-route", json={}, headers=alice)
    api.post("/experiments", json=SPEC, headers=keys["bob"])
    rows = api.get("/audit", headers=keys["boss"]).json()["items"][::-1]  # oldest first
    assert [(r["actor"], r["status_code"]) for r in rows] == [
        ("alice", 422), ("alice", 413), ("alice", 404), ("bob", 201),
    ]  # fmt: skip
    assert [r["id"] for r in rows] == sorted(r["id"] for r in rows)


def test_a_flood_stays_within_the_rate_limit_the_row_cap_and_the_retention(tmp_path):
    from service.api.redaction import MAX_LOGGED_QUERY

    settings = dict(api_token=ADMIN_TOKEN, rate_limit_per_minute=20, audit_max_rows=30)
    admin = bearer(ADMIN_TOKEN)
    flood = {"params": {"owner": "a" * 60_000}, "json": SPEC}
    with client_for(tmp_path, **settings) as api:
        started = time.monotonic()
        answers = [api.post("/experiments", **flood) for _ in range(60)]
        elapsed = time.monotonic() - started
        codes = [a.status_code for a in answers]
        # The bucket refills one token every 3 s: a loaded host's slow flood earns a few more.
        refilled = codes[20:].count(401)
        assert codes[:20] == [401] * 20 and set(codes[20:]) <= {401, 429}
        assert refilled <= elapsed / 3 + 1, (refilled, elapsed)
        limited = [a for a in answers if a.status_code == 429]
        assert int(limited[-1].headers["Retry-After"]) >= 1
        # The address is out of tokens, but a valid key has a bucket of its own.
        assert api.get("/experiments", headers=admin).status_code == 200
        assert api.get("/experiments").status_code == 429
    with client_for(tmp_path, api_token=ADMIN_TOKEN, rate_limit_per_minute=20) as api:
        assert api.get("/experiments", headers=admin).status_code == 200  # reads take none
        refused = [api.get("/experiments/999", headers=admin).status_code for _ in range(21)]
        assert refused == [404] * 20 + [429]  # refused reads take tokens
    unlimited = dict(api_token=ADMIN_TOKEN, audit_max_rows=30, refusal_limit_per_minute=None)
    with client_for(tmp_path, **unlimited) as api:
        assert {api.post("/experiments", **flood).status_code for _ in range(40)} == {401}
        rows = api.get("/audit", headers=admin, params={"limit": 500}).json()["items"]
        assert len(rows) == 30
        assert all(len(r["path"]) <= 600 + MAX_LOGGED_QUERY for r in rows)


def test_the_rate_limit_forgets_callers_whose_buckets_are_full_again():
    from service.api.guards import RateLimit

    limit = RateLimit(app=None, per_minute=60, caller=None)  # type: ignore[arg-type]
    for who in range(RateLimit.PRUNE_ABOVE + 1):  # a flood of distinct keys, one request each
        assert limit._take(f"key {who}", now=0.0) == 0.0
    assert limit._take("address a", now=0.5) == 0.0
    assert len(limit.buckets) == RateLimit.PRUNE_ABOVE + 2  # none full yet: all kept
    assert limit._take("address a", now=120.0) == 0.0  # a minute on, they are full again
    assert list(limit.buckets) == ["address a"]
