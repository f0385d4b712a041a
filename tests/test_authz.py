"""Who may do what, route by route: every route the app serves x every kind of caller, on
SQLite and PostgreSQL. The routes come from the app itself, so a new route without an
access class here fails the test instead of skipping it."""

from service.storage import store
from service.storage.db import make_engine, make_sessionmaker
from service.storage.models import Role
from tests.test_api import client_for
from tests.test_auth import SPEC, SWEEP, bearer

PUBLIC, READ, SUBMIT, OWN, ADMIN = "public", "read", "submit", "own", "admin"
ACCESS = {
    ("GET", "/health"): PUBLIC,
    ("GET", "/"): PUBLIC,
    ("GET", "/ui/key.js"): PUBLIC,
    ("GET", "/ui/experiments/{experiment_id}"): PUBLIC,
    ("GET", "/ui/compare"): PUBLIC,
    ("GET", "/openapi.json"): PUBLIC,
    ("GET", "/docs"): PUBLIC,
    ("GET", "/docs/oauth2-redirect"): PUBLIC,
    ("GET", "/redoc"): PUBLIC,
    ("GET", "/experiments"): READ,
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
    ("GET", "/sweeps/{sweep_id}/report"): READ,
    ("GET", "/reports"): READ,
    ("POST", "/experiments"): SUBMIT,
    ("POST", "/sweeps"): SUBMIT,
    ("PATCH", "/experiments/{experiment_id}"): OWN,
    ("POST", "/experiments/{experiment_id}/cancel"): OWN,
    ("POST", "/experiments/{experiment_id}/retry"): OWN,
    ("GET", "/audit"): ADMIN,
}
CALLERS = ("anonymous", "revoked", "reader", "owner", "other", "admin")
REFUSED = {  # access class -> {caller: status}; every other caller is let through
    PUBLIC: {},
    READ: {"anonymous": 401, "revoked": 401},
    SUBMIT: {"anonymous": 401, "revoked": 401, "reader": 403},
    OWN: {"anonymous": 401, "revoked": 401, "reader": 403, "other": 403},
    ADMIN: {"anonymous": 401, "revoked": 401, "reader": 403, "owner": 403, "other": 403},
}
BODIES = {
    ("POST", "/experiments"): SPEC,
    ("POST", "/sweeps"): SWEEP,
    ("PATCH", "/experiments/{experiment_id}"): {"priority": 1},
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
            headers = {name: bearer(store.add_user(session, name, r)) for name, r in roles.items()}
            store.revoke_user(session, "revoked")
        headers["anonymous"] = {}
        experiment = api.post("/experiments", json=SPEC, headers=headers["owner"]).json()
        sweep = api.post("/sweeps", json=SWEEP, headers=headers["owner"]).json()
        values = {"experiment_id": experiment["id"], "sweep_id": sweep["id"], "fmt": "svg"}
        queries = {
            "/reports": f"?ids={experiment['id']}",
            "/ui/compare": f"?ids={experiment['id']}",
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
