"""Limits that hold under concurrency and against any input: the quota and the queue bound
against simultaneous requests, text no database stores, keys in paths, private files, a
bounded audit log, rate limits per caller, the admin token's strength; on SQLite and
PostgreSQL where a database is involved."""

import os
import re
import secrets
import stat
import threading
from concurrent.futures import ThreadPoolExecutor

import httpx
import pytest
from sqlalchemy import func, select

from service.storage import users
from service.storage.db import make_engine, make_sessionmaker, upgrade_to_head
from service.storage.models import AuditEntry, Experiment, Role
from tests.conftest import ROOT
from tests.service.conftest import client_for
from tests.system.conftest import Server, metarl
from tests.system.test_auth import SPEC, bearer

SIMULTANEOUS = 8


def simultaneously(requests: list) -> list[int]:
    """Send the requests at the same moment (each on its own connection); their statuses."""
    start = threading.Barrier(len(requests))

    def send(request) -> int:
        with httpx.Client(timeout=60) as client:
            start.wait()
            return request(client).status_code

    with ThreadPoolExecutor(len(requests)) as pool:
        return list(pool.map(send, requests))


@pytest.mark.subprocess
def test_simultaneous_submits_retries_and_sweeps_never_end_above_the_quota(tmp_path, database_url):
    upgrade_to_head(database_url)
    sessions = make_sessionmaker(make_engine(database_url))
    with sessions() as session:
        alice = bearer(users.add_user(session, "alice", Role.SUBMIT))

    def active() -> int:
        with sessions() as session:
            return session.scalar(
                select(func.count()).where(
                    Experiment.owner == "alice", Experiment.status.in_(["queued", "running"])
                )
            )

    env = {"METARL_DATABASE_URL": database_url, "METARL_USER_QUOTA": "2"}
    server = Server(tmp_path, env, serve_args=("--no-workers",)).start()
    url = server.url
    try:
        cancelled: list[int] = []
        for round_ in range(4):  # each round: two get in, the rest 429; then they are cancelled
            codes = simultaneously(
                [
                    lambda c, seed=10 * round_ + i: c.post(
                        f"{url}/experiments", json={**SPEC, "seed": seed}, headers=alice
                    )
                    for i in range(SIMULTANEOUS)
                ]
            )
            assert sorted(codes) == [201] * 2 + [429] * (SIMULTANEOUS - 2), codes
            assert active() == 2
            with sessions() as session:
                queued = session.scalars(
                    select(Experiment.id).where(Experiment.status == "queued")
                ).all()
            for experiment_id in queued:
                httpx.post(f"{url}/experiments/{experiment_id}/cancel", headers=alice)
                cancelled.append(experiment_id)
        assert active() == 0 and len(cancelled) == SIMULTANEOUS
        retries = [
            lambda c, i=i: c.post(f"{url}/experiments/{i}/retry", headers=alice) for i in cancelled
        ]
        codes = simultaneously(retries)
        assert sorted(codes) == [200] * 2 + [429] * (SIMULTANEOUS - 2), codes
        assert active() == 2
        for experiment_id in cancelled:
            httpx.post(f"{url}/experiments/{experiment_id}/cancel", headers=alice)
        sweep = {"tasks": ["reach-v3"], "algorithms": ["maml"], "settings": {"epochs": 1}}
        sweeps = [
            lambda c, i=i: c.post(f"{url}/sweeps", json={**sweep, "seeds": [i]}, headers=alice)
            for i in range(SIMULTANEOUS)
        ]
        codes = simultaneously(sweeps)
        assert sorted(codes) == [201] * 2 + [429] * (SIMULTANEOUS - 2), codes
        assert active() == 2
    finally:
        server.stop()


@pytest.mark.subprocess
def test_simultaneous_submits_never_take_the_queue_over_its_bound(tmp_path, database_url):
    env = {"METARL_DATABASE_URL": database_url, "METARL_MAX_QUEUED": "3"}
    server = Server(tmp_path, env, serve_args=("--no-workers",)).start()
    try:
        codes = simultaneously(
            [
                lambda c, i=i: c.post(f"{server.url}/experiments", json={**SPEC, "seed": i})
                for i in range(SIMULTANEOUS)
            ]
        )
        assert sorted(codes) == [201] * 3 + [429] * (SIMULTANEOUS - 3), codes
    finally:
        server.stop()
    with make_sessionmaker(make_engine(database_url))() as session:
        assert session.scalar(select(func.count()).select_from(Experiment)) == 3


# (method, path, query, JSON body text, where the 422 says the text is)
UNSTORABLE_INPUTS = [
    ("POST", "/experiments", {}, '{"task": "\\ud800"}', ["body", "task"]),
    ("POST", "/experiments", {}, '{"task": "reach-v3\\u0000"}', ["body", "task"]),
    ("POST", "/experiments", {"name": "a\x00b"}, '{"task": "reach-v3"}', ["query", "name"]),
    ("POST", "/experiments", {"note": "\x00"}, '{"task": "reach-v3"}', ["query", "note"]),
    ("POST", "/sweeps", {}, '{"tasks": ["reach-v3"], "name": "\\ud800"}', ["body", "name"]),
    ("POST", "/sweeps", {}, '{"tasks": ["reach-v3"], "note": "a\\u0000"}', ["body", "note"]),
    ("PATCH", "/experiments/1", {}, '{"note": "\\udfff x"}', ["body", "note"]),
    ("PATCH", "/experiments/1", {}, '{"tags": ["ok", "\\u0000"]}', ["body", "tags", 1]),
    ("POST", "/experiments/1%00/cancel", {}, None, ["path"]),
    ("GET", "/experiments", {"task": "a\x00"}, None, ["query", "task"]),
    ("GET", "/experiments", {"owner": "\x00"}, None, ["query", "owner"]),
    ("GET", "/experiment-groups", {"by": "task", "tag": "\x00"}, None, ["query", "tag"]),
]


def test_nul_and_lone_surrogates_are_a_422_naming_where_and_the_refusal_is_audited(
    tmp_path, database_url
):
    with client_for(tmp_path, database_url=database_url) as api:
        assert api.post("/experiments", json=SPEC).status_code == 201
        for method, path, query, body, where in UNSTORABLE_INPUTS:
            answer = api.request(
                method,
                path,
                params=query,
                content=body,
                headers={"content-type": "application/json"} if body else {},
            )
            assert answer.status_code == 422, (path, query, body, answer.text)
            (error,) = answer.json()["detail"]
            assert error["loc"] == where and "NUL" in error["msg"], error
        assert api.get("/experiments").json()["total"] == 1  # nothing stored
        experiment = api.get("/experiments/1").json()
        assert experiment["note"] is None and experiment["tags"] == []
        rows = api.get("/audit", params={"limit": 100}).json()["items"][::-1]
    writes = [i for i in UNSTORABLE_INPUTS if i[0] != "GET"]
    assert [(r["method"], r["status_code"]) for r in rows] == [("POST", 201)] + [
        (method, 422) for method, *_ in writes
    ]
    assert rows[-1]["path"] == "/experiments/1\\u0000/cancel"  # stored as an escape


def test_the_schema_says_which_text_is_refused_wherever_a_request_carries_free_text(tmp_path):
    """A schema-valid request is never the 422 above: every string a request may carry
    either has its own pattern or enum, or the one that keeps NUL (and, in a body, lone
    surrogates) out."""

    def strings(node, seen=()):
        if isinstance(node, list):
            for item in node:
                yield from strings(item, seen)
        elif isinstance(node, dict):
            if node.get("type") == "string":
                yield node
            name = node.get("$ref", "").rsplit("/", 1)[-1]
            if name and name not in seen:
                yield from strings(components[name], (*seen, name))
            for key, value in node.items():
                yield from strings(value, seen) if key != "$ref" else ()

    with client_for(tmp_path) as api:
        schema = api.get("/openapi.json").json()
    components = schema["components"]["schemas"]
    carried = []
    for operations in schema["paths"].values():
        for operation in operations.values():
            for parameter in operation.get("parameters", []):
                if parameter["in"] in ("query", "path"):
                    carried += [("parameter", s) for s in strings(parameter["schema"])]
            for content in operation.get("requestBody", {}).get("content", {}).values():
                carried += [("body", s) for s in strings(content["schema"])]
    free = [(where, s) for where, s in carried if not {"enum", "const", "format"} & set(s)]
    assert len(free) > 20, free  # names, notes, filters, where terms, tags
    for where, string in free:
        pattern = re.compile(string["pattern"])  # JSON Schema's \uXXXX is Python's too
        assert not pattern.fullmatch("a\x00"), (where, string)
        assert not (where == "body" and pattern.fullmatch("\ud800")), string


def test_a_refused_input_is_echoed_without_failing_the_error_handler():
    from service.api.app import json_safe

    echoed = json_safe({"input": "\ud800", "bound": float("inf"), "list": ["\x00"]})
    assert echoed == {"input": "\\ud800", "bound": "inf", "list": ["\\u0000"]}
    assert httpx.Response(422, json=echoed).json() == echoed  # encodes as UTF-8


def test_a_key_in_a_path_segment_is_refused_and_kept_in_no_log(tmp_path, database_url):
    import logging

    from service.api.redaction import AccessLogRedaction

    api_token = secrets.token_urlsafe(32)
    with client_for(tmp_path, database_url=database_url, api_token=api_token) as api:
        user_key = "mrl_" + secrets.token_urlsafe(32)
        for key in (user_key, api_token):
            answer = api.post(f"/experiments/{key}/cancel")
            assert answer.status_code == 400 and "Authorization header" in answer.json()["detail"]
        rows = api.get("/audit", headers=bearer(api_token)).json()["items"]
    assert [r["path"] for r in rows] == ["/experiments/[redacted]/cancel"] * 2
    record = logging.LogRecord(
        "uvicorn.access", logging.INFO, "", 0, '%s - "%s %s HTTP/%s" %d',
        ("127.0.0.1:5", "POST", f"/experiments/{user_key}/cancel?x=1", "1.1", 400), None,
    )  # fmt: skip
    AccessLogRedaction(api_token).filter(record)
    assert user_key not in record.getMessage() and "[redacted]/cancel?x=1" in record.getMessage()


def mode(path) -> int:
    return stat.S_IMODE(path.stat().st_mode)


def test_backups_videos_and_exports_are_0600_in_folders_made_0700(tmp_path):
    from service.api.videos import VideoRenderer
    from service.files import write_private

    with client_for(tmp_path / "data") as api:  # the service's data directory and database
        assert api.post("/experiments", json=SPEC).status_code == 201
    assert mode(tmp_path / "data") == 0o700 and mode(tmp_path / "data" / "metarl.sqlite") == 0o600

    backup = tmp_path / "backups" / "nightly" / "copy.sqlite"
    done = metarl("backup", "--data-dir", str(tmp_path / "data"), str(backup))
    assert done.returncode == 0, done.stderr
    assert mode(backup) == 0o600 and mode(backup.parent) == mode(backup.parent.parent) == 0o700

    renderer = VideoRenderer(tmp_path / "data" / "videos")
    try:
        video = None
        while video is None:  # rendered in the background
            video = renderer.ready("1-0-0.gif", lambda: b"GIF89a")
    finally:
        renderer.close()
    assert mode(video) == 0o600 and mode(video.parent) == 0o700

    export = tmp_path / "exports" / "exp1.csv"  # what `results --out`, `policy --out` use
    export.parent.mkdir(mode=0o755)  # a folder of the user's: left as it is
    export.write_text("old")
    os.chmod(export, 0o644)
    write_private(export, "epoch\n0\n")
    assert mode(export) == 0o600 and export.read_text() == "epoch\n0\n"
    assert mode(export.parent) == 0o755


def test_a_flood_of_anonymous_refusals_is_limited_by_default_and_never_refuses_a_key(tmp_path):
    from service.settings import Settings

    api_token = secrets.token_urlsafe(32)
    limit = Settings().refusal_limit_per_minute
    assert limit is not None  # on by default
    with client_for(tmp_path, api_token=api_token) as api:
        codes = [api.post("/experiments", json=SPEC).status_code for _ in range(limit + 20)]
        assert codes[:limit] == [401] * limit and set(codes[limit:]) <= {401, 429}
        assert codes[-1] == 429 and api.get("/experiments/99").status_code == 429
        # The same address, with a valid key: its own bucket, untouched by the flood.
        admin = bearer(api_token)
        assert api.post("/experiments", json=SPEC, headers=admin).status_code == 201
        assert api.get("/experiments", headers=admin).status_code == 200
        # A key that is not valid is no way out: it counts as the address.
        wrong = bearer("mrl_" + secrets.token_urlsafe(32))
        assert api.post("/experiments", json=SPEC, headers=wrong).status_code == 429
    engine = make_engine(f"sqlite:///{tmp_path / 'metarl.sqlite'}")
    with make_sessionmaker(engine)() as session:
        audited = session.scalars(select(AuditEntry.status_code)).all()
    assert 429 not in audited  # the limit's own refusals do not fill the log
    assert audited.count(401) <= limit + 2  # what refilled while the flood ran


def test_an_admin_token_is_judged_by_its_entropy_and_its_length():
    from service.cli.admin import refuse_weak_token, token_bits

    weak = ["abcdefgh" * 4, "a" * 64, "0123456789" * 4, "password" * 5, secrets.token_hex(8)]
    weak.append("short-but-random-9f3K")  # 84 bits by the estimate, but 21 characters
    for token in weak:
        with pytest.raises(ValueError, match="must be random"):
            refuse_weak_token(token)
    for _ in range(200):
        refuse_weak_token(secrets.token_urlsafe(32))
        refuse_weak_token(secrets.token_hex(16))
    assert token_bits("abcdefgh" * 4) < token_bits("abcdefgh") + 1  # a repeat adds nothing
    refused = metarl(
        "serve", "--host", "0.0.0.0", "--no-workers", env={"METARL_API_TOKEN": "abcdefgh" * 4}
    )
    assert refused.returncode == 2 and "must be random" in refused.stderr
    assert "Traceback" not in refused.stderr


def test_security_md_states_the_limits_the_service_applies():
    from service.settings import Settings

    text = " ".join((ROOT / "docs" / "SECURITY.md").read_text().split())
    defaults = Settings()
    assert f"`METARL_AUDIT_MAX_ROWS` (default {defaults.audit_max_rows:,}," in text
    assert f"`METARL_AUDIT_MAX_DAYS` (default {defaults.audit_max_days:g})" in text
    assert f"`METARL_REFUSAL_LIMIT_PER_MINUTE` (default {defaults.refusal_limit_per_minute})" in (
        text
    )
    from service.cli.admin import MIN_TOKEN_BITS

    assert f"{MIN_TOKEN_BITS} bits" in text
    assert "one namespace for all users" not in text
