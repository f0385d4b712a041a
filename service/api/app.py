"""The FastAPI application: migrations at start-up, the routers, the worker pool."""

from __future__ import annotations

import logging
import math
import re
from collections.abc import AsyncIterator, Awaitable, Callable
from contextlib import asynccontextmanager
from typing import Any

import anyio.to_thread
from fastapi import FastAPI, Request
from fastapi.encoders import jsonable_encoder
from fastapi.exceptions import RequestValidationError
from fastapi.openapi.utils import get_openapi
from fastapi.responses import JSONResponse
from starlette.datastructures import Headers
from starlette.types import ASGIApp, Message, Receive, Scope, Send

from service import provenance
from service.api.guards import (
    Guards,
    RateLimit,
    StorableText,
    bearer_key,
    declare_storable_text,
    read_whole,
    replaying,
)
from service.api.links import Links
from service.api.redaction import printable, redact_target
from service.api.routers import audit, dashboard, docs, experiments, health, results, sweeps
from service.api.videos import VideoRenderer
from service.settings import Settings
from service.storage import audit as audit_log
from service.storage import submissions, users
from service.storage.db import (
    make_engine,
    make_sessionmaker,
    prepare_data_dir,
    upgrade_to_head,
)

log = logging.getLogger(__name__)


class BodySizeLimit:
    """413 for request bodies over the limit, declared or streamed, before any handler runs."""

    def __init__(self, app: ASGIApp, max_bytes: int) -> None:
        self.app = app
        self.max_bytes = max_bytes

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        if scope["type"] != "http":
            await self.app(scope, receive, send)
            return
        declared = dict(scope["headers"]).get(b"content-length")
        if declared is not None and declared.isdigit() and int(declared) > self.max_bytes:
            await self._reject(scope, receive, send)
            return
        # A streamed body is read here first (it is small by then, or rejected), then replayed.
        messages = await read_whole(receive, self.max_bytes)
        if messages is None:
            await self._reject(scope, receive, send)
            return
        await self.app(scope, replaying(messages, receive), send)

    async def _reject(self, scope: Scope, receive: Receive, send: Send) -> None:
        response = JSONResponse(
            {"detail": f"request body over {self.max_bytes} bytes"}, status_code=413
        )
        await response(scope, receive, send)


# Where a request's resolved actor is kept in its ASGI scope: looked up once, used by the
# rate limits and the audit log.
ACTOR = "metarl.actor"


async def actor_of_request(scope: Scope) -> str | None:
    """The name the request's key acts as (a user, or the admin token's), None without a
    valid key; resolved before any handler, so refusals by the size limit or the JSON
    parser name their sender too."""
    if ACTOR not in scope:
        key = bearer_key(Headers(scope=scope))
        scope[ACTOR] = None if key is None else await anyio.to_thread.run_sync(_actor, scope, key)
    return scope[ACTOR]


def _actor(scope: Scope, key: str) -> str | None:
    app: FastAPI = scope["app"]
    try:
        with app.state.sessions() as session:
            return audit_log.actor_of(session, key, app.state.settings.api_token)
    except Exception:  # a failing database: no actor (the route's own check answers)
        log.exception("could not look up the key of a request")
        return None


class AuditLog:
    """Every write request (POST, PUT, PATCH, DELETE) lands in the audit log, allowed or
    refused (but by a rate limit, which logs once as a caller runs out): who (the user of a
    valid key), what, the answer's status and the client's address. The row is written as
    the request arrives, so rows are in request order, and completed with the answer."""

    WRITES = frozenset({"POST", "PUT", "PATCH", "DELETE"})

    def __init__(self, app: ASGIApp) -> None:
        self.app = app

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        if scope["type"] != "http" or scope["method"] not in self.WRITES:
            await self.app(scope, receive, send)
            return
        answered: list[int] = []

        async def send_and_note(message: Message) -> None:
            if message["type"] == "http.response.start":
                answered.append(message["status"])
            await send(message)

        app: FastAPI = scope["app"]
        settings: Settings = app.state.settings
        query = scope.get("query_string", b"").decode("latin-1")
        target = scope["path"] + (f"?{query}" if query else "")
        entry = dict(
            actor=await actor_of_request(scope),
            method=scope["method"],
            path=redact_target(target, settings.api_token),
            address=(scope.get("client") or (None,))[0],
        )
        entry_id = await anyio.to_thread.run_sync(self._open, app, entry)
        try:
            await self.app(scope, receive, send_and_note)
        finally:
            status_code = answered[0] if answered else 500
            await anyio.to_thread.run_sync(self._close, app, entry_id, status_code)

    @staticmethod
    def _open(app: FastAPI, entry: dict[str, Any]) -> int | None:
        settings: Settings = app.state.settings
        try:
            with app.state.sessions() as session:
                retention = (settings.audit_max_rows, settings.audit_max_days)
                return audit_log.open_write(session, retention=retention, **entry)
        except Exception:  # a failing database must not refuse the request
            log.exception("could not write the audit entry %s", entry)
            return None

    @staticmethod
    def _close(app: FastAPI, entry_id: int | None, status_code: int) -> None:
        if entry_id is None:
            return
        try:
            with app.state.sessions() as session:
                audit_log.close_write(session, entry_id, status_code)
        except Exception:  # the answer is sent; a failing database must not turn it into a 500
            log.exception("could not complete the audit entry %s (%s)", entry_id, status_code)


def json_safe(value: Any) -> Any:
    """Echoed inputs may hold Infinity or NaN (Python's JSON reads them), which JSON cannot,
    or a lone surrogate, which UTF-8 cannot: both are echoed as text."""
    if isinstance(value, float) and not math.isfinite(value):
        return str(value)
    if isinstance(value, str):
        return printable(value)
    if isinstance(value, dict):
        return {k: json_safe(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [json_safe(v) for v in value]
    return value


async def validation_error(request: Request, error: Exception) -> JSONResponse:
    assert isinstance(error, RequestValidationError)  # registered for it alone
    return JSONResponse({"detail": json_safe(jsonable_encoder(error.errors()))}, status_code=422)


async def method_not_allowed(request: Request, error: Exception) -> JSONResponse:
    """405 with every method the path has in Allow (Starlette names only one route's)."""
    allowed: set[str] = set()
    for template, operations in request.app.openapi()["paths"].items():
        pattern = re.sub(r"\\\{[^/]+?\\\}", "[^/]+", re.escape(template))
        if re.fullmatch(pattern, request.url.path):
            allowed |= {method.upper() for method in operations}
    headers = {"Allow": ", ".join(sorted(allowed))}
    return JSONResponse({"detail": "Method Not Allowed"}, status_code=405, headers=headers)


def refusal(
    status_code: int, headers: dict[str, str] | None = None
) -> Callable[[Request, Exception], Awaitable[JSONResponse]]:
    async def handler(request: Request, error: Exception) -> JSONResponse:
        return JSONResponse({"detail": str(error)}, status_code=status_code, headers=headers)

    return handler


# A user's quota frees up as their experiments finish: minutes, not seconds.
QUOTA_RETRY_AFTER_SECONDS = 60


def create_app(settings: Settings | None = None) -> FastAPI:
    settings = settings or Settings()

    @asynccontextmanager
    async def lifespan(app: FastAPI) -> AsyncIterator[None]:
        url = settings.resolved_database_url
        for warning in prepare_data_dir(settings.data_dir, url):
            log.warning(warning)
        upgrade_to_head(url)
        engine = make_engine(url)
        app.state.sessions = make_sessionmaker(engine)
        with app.state.sessions() as session:
            submissions.fill_arms(session)
        app.state.pool = None
        if settings.runs_experiments:
            from service.execution.process import WorkerSupervisor

            app.state.pool = WorkerSupervisor(settings, app.state.sessions)
            app.state.pool.start()
        try:
            yield
        finally:
            if app.state.pool is not None:
                log.info("stopping the worker process: finishing running epochs")
                app.state.pool.stop()
            app.state.videos.close()
            engine.dispose()

    app = FastAPI(
        title="metarl",
        version=provenance.release(),
        lifespan=lifespan,
        docs_url=None,  # routers/docs.py serves both, from local files
        redoc_url=None,
        description="Meta-RL experiments (MAML-TRPO, MAML SPSA-Delta, MAML SPSA-Track) "
        "on Meta-World ML1, queued and run on Ray.",
    )
    app.state.settings = settings
    app.state.videos = VideoRenderer(settings.data_dir / "videos")
    app.add_exception_handler(RequestValidationError, validation_error)
    app.add_exception_handler(405, method_not_allowed)
    app.add_exception_handler(submissions.QueueFullError, refusal(429))
    retry_later = {"Retry-After": str(QUOTA_RETRY_AFTER_SECONDS)}
    app.add_exception_handler(users.QuotaExceededError, refusal(429, retry_later))
    app.add_exception_handler(submissions.IdempotencyConflictError, refusal(409))
    # The first added runs last, next to the routes.
    app.add_middleware(StorableText)
    app.add_middleware(BodySizeLimit, max_bytes=settings.max_body_bytes)
    app.add_middleware(Guards, api_token=settings.api_token, hosts=settings.service_hosts)
    app.add_middleware(AuditLog)  # refusals by the guards and the size limit are logged too
    # Outside the audit log: a flood that a limit refuses does not fill it.
    if settings.rate_limit_per_minute is not None:
        app.add_middleware(
            RateLimit, per_minute=settings.rate_limit_per_minute, caller=actor_of_request
        )
    if settings.refusal_limit_per_minute is not None:
        app.add_middleware(
            RateLimit,
            per_minute=settings.refusal_limit_per_minute,
            caller=actor_of_request,
            writes=False,
        )
    for module in (experiments, sweeps, results, audit, health, dashboard, docs):
        app.include_router(module.router)
    app.include_router(experiments.groups_router)
    app.state.links = Links.of(app)  # after the routes: every link names one of them
    publish_schema(app)
    return app


def publish_schema(app: FastAPI) -> None:
    """The OpenAPI schema says what the middleware enforces: a bearer key is required only
    while authentication is on, and no text may hold what no database stores."""

    def openapi() -> dict[str, Any]:
        if app.openapi_schema is None:
            schema = get_openapi(
                title=app.title, version=app.version, description=app.description, routes=app.routes
            )
            for operations in schema["paths"].values():
                for operation in operations.values():
                    if "security" in operation:
                        operation["security"] = [{}, *operation["security"]]
            declare_storable_text(schema)
            app.openapi_schema = schema
        return app.openapi_schema

    app.openapi = openapi  # type: ignore[method-assign]
