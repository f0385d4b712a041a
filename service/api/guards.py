"""Guards in front of every route, as ASGI middleware: keys never in URLs, only the service's
own host names, no cross-site writes, and headers that keep the pages from being framed.

A service on a loopback port with authentication off is still reachable from any web page
its operator opens: the page can send a body-less cross-origin POST (no preflight), or
rebind a DNS name of its own to 127.0.0.1. So a request must name one of the service's host
names (`Host`), and a write sent by a browser must come from the service's own origin
(`Origin`, else `Referer`); clients that send neither (the CLI, curl, scripts) are not
browsers and pass.
"""

from __future__ import annotations

import contextlib
import json
import logging
import math
import time
from collections.abc import Awaitable, Callable, Iterable
from typing import Any
from urllib.parse import parse_qsl, urlsplit

from fastapi.responses import JSONResponse
from starlette.datastructures import Headers
from starlette.types import ASGIApp, Message, Receive, Scope, Send

from service.api.redaction import UNSTORABLE, carries_secret, path_carries_secret, printable

log = logging.getLogger(__name__)

LOOPBACK_NAMES = ("localhost", "127.0.0.1", "::1")
WRITES = frozenset({"POST", "PUT", "PATCH", "DELETE"})
FRAMING = b"frame-ancestors 'none'; base-uri 'none'; form-action 'self'; object-src 'none'"
# The pages run only the scripts this service serves (service/api/static/*.js): no inline
# script, nothing from elsewhere. Styles may be inline (the pages' own <style> and bars);
# pictures and videos fetched with a key are shown from blob: URLs.
PAGE_POLICY = (
    b"default-src 'self'; script-src 'self'; style-src 'self' 'unsafe-inline'; "
    b"img-src 'self' blob: data:; media-src 'self' blob:; " + FRAMING
)
SECURITY_HEADERS = [
    (b"x-frame-options", b"DENY"),
    (b"x-content-type-options", b"nosniff"),
    (b"referrer-policy", b"same-origin"),
]
# The API docs are served pages like the others (routers/docs.py); ReDoc renders in a web
# worker it makes from a blob: URL.
REDOC_POLICY = PAGE_POLICY + b"; worker-src 'self' blob:"


def content_security_policy(path: str) -> bytes:
    return REDOC_POLICY if path == "/redoc" else PAGE_POLICY


def bearer_key(headers: Headers) -> str | None:
    """The key of an `Authorization: Bearer <key>` header; None for any other header."""
    scheme, _, key = headers.get("authorization", "").partition(" ")
    if scheme.lower() != "bearer":
        return None
    return key.strip() or None


def host_name(authority: str) -> str:
    """`127.0.0.1:8000` -> `127.0.0.1`, `[::1]:8000` -> `::1`, lower case."""
    parsed = urlsplit(f"//{authority}")
    return (parsed.hostname or "").lower()


async def refuse(scope: Scope, receive: Receive, send: Send, status: int, detail: str) -> None:
    await JSONResponse({"detail": detail}, status_code=status)(scope, receive, send)


class Guards:
    """400 for a key in the path or the query string or a Host that is not the service's; 403 for a
    cross-origin write; the security headers on every answer."""

    def __init__(self, app: ASGIApp, api_token: str | None, hosts: Iterable[str]) -> None:
        self.app = app
        self.api_token = api_token
        self.hosts = frozenset(h.lower().strip("[]") for h in (*LOOPBACK_NAMES, *hosts))

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        if scope["type"] != "http":
            await self.app(scope, receive, send)
            return
        headers = Headers(scope=scope)
        query = scope.get("query_string", b"").decode("latin-1")

        async def send_with_headers(message: Message) -> None:
            if message["type"] == "http.response.start":
                policy = (b"content-security-policy", content_security_policy(scope["path"]))
                message["headers"] = [*message.get("headers", []), *SECURITY_HEADERS, policy]
            await send(message)

        host = headers.get("host", "")
        if host_name(host) not in self.hosts:
            detail = (
                f"Host {host!r} is not one of this service's names; add it to "
                "METARL_ALLOWED_HOSTS if it is"
            )
            await refuse(scope, receive, send_with_headers, 400, detail)
            return
        if path_carries_secret(scope["path"], self.api_token) or (
            query and carries_secret(query, self.api_token)
        ):
            detail = "a key goes in the Authorization header (Bearer), never in the URL"
            await refuse(scope, receive, send_with_headers, 400, detail)
            return
        if scope["method"] in WRITES and not self._same_origin(headers, host):
            detail = "a write from another origin (a web page elsewhere) is refused"
            await refuse(scope, receive, send_with_headers, 403, detail)
            return
        await self.app(scope, receive, send_with_headers)

    @staticmethod
    def _same_origin(headers: Headers, host: str) -> bool:
        """A browser names the page that sent a write in Origin (or, failing it, Referer);
        it must be this service, as the request's Host names it. Neither: not a browser."""
        sender = headers.get("origin") or headers.get("referer")
        if sender is None:
            return True
        return urlsplit(sender).netloc.lower() == host.lower()


class RateLimit:
    """A token bucket of `per_minute` tokens for each caller, refilled evenly: the user of a
    valid key, else the client's address, so that a flood of anonymous requests from one
    host never refuses a caller with a key. Refused requests (any answer of 400 or more)
    take a token, and with `writes` every write does too; a caller out of tokens gets 429
    with Retry-After, logged once as it runs out. Reads that succeed take none: pages poll.

    `caller`: the request's actor (the user of its key, None without a valid one)."""

    def __init__(
        self,
        app: ASGIApp,
        per_minute: int,
        caller: Callable[[Scope], Awaitable[str | None]],
        writes: bool = True,
    ) -> None:
        self.app = app
        self.capacity = float(per_minute)
        self.rate = per_minute / 60.0  # tokens a second
        self.caller = caller
        self.writes = writes
        self.buckets: dict[str, tuple[float, float]] = {}  # who -> (tokens, at)
        self.refusing: set[str] = set()  # who is out of tokens (logged once)

    # Past this many buckets, the full ones are let go: a full bucket is the same as none,
    # so memory holds the callers of about the last minute, not every caller ever seen.
    PRUNE_ABOVE = 4096

    def _prune(self, now: float) -> None:
        self.buckets = {
            who: (tokens, at)
            for who, (tokens, at) in self.buckets.items()
            if tokens + (now - at) * self.rate < self.capacity
        }
        self.refusing &= self.buckets.keys()

    def _take(self, who: str, now: float) -> float:
        """Take a token from `who`'s bucket: 0 if there was one, else the seconds to wait."""
        if len(self.buckets) > self.PRUNE_ABOVE:
            self._prune(now)
        tokens, at = self.buckets.get(who, (self.capacity, now))
        tokens = min(self.capacity, tokens + (now - at) * self.rate)
        if tokens < 1:
            self.buckets[who] = (tokens, now)
            return (1 - tokens) / self.rate
        self.buckets[who] = (tokens - 1, now)
        return 0.0

    def _left(self, who: str, now: float) -> float:
        """Seconds until `who` has a token again (0: it has one), taking none."""
        tokens, at = self.buckets.get(who, (self.capacity, now))
        tokens = min(self.capacity, tokens + (now - at) * self.rate)
        return 0.0 if tokens >= 1 else (1 - tokens) / self.rate

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        if scope["type"] != "http":
            await self.app(scope, receive, send)
            return
        actor = await self.caller(scope)
        who = f"user {actor}" if actor else f"address {(scope.get('client') or ('?',))[0]}"
        counted = self.writes and scope["method"] in WRITES
        now = time.monotonic()
        # A counted write takes a token; anything else needs one left, and takes it if refused.
        wait = self._take(who, now) if counted else self._left(who, now)
        if wait > 0:
            if who not in self.refusing:
                self.refusing.add(who)
                log.warning("rate limit: %s is out of requests; refusing it for now", who)
            await self._too_many(scope, receive, send, wait)
            return
        self.refusing.discard(who)

        async def count_refusals(message: Message) -> None:
            refused = message["type"] == "http.response.start" and message["status"] >= 400
            if refused and not counted:
                self._take(who, time.monotonic())
            await send(message)

        await self.app(scope, receive, count_refusals)

    @staticmethod
    async def _too_many(scope: Scope, receive: Receive, send: Send, wait: float) -> None:
        seconds = max(1, math.ceil(wait))
        detail = f"too many writes or refused requests; retry in {seconds} s"
        response = JSONResponse(
            {"detail": detail}, status_code=429, headers={"Retry-After": str(seconds)}
        )
        await response(scope, receive, send)


async def read_whole(receive: Receive, max_bytes: float) -> list[Message] | None:
    """The request's body messages, all of them; None once they pass `max_bytes`."""
    messages: list[Message] = []
    received = 0
    while True:
        message = await receive()
        messages.append(message)
        received += len(message.get("body", b""))
        if received > max_bytes:
            return None
        if message["type"] != "http.request" or not message.get("more_body", False):
            return messages


def replaying(messages: list[Message], receive: Receive) -> Receive:
    """A `receive` that hands out the messages read already, then the live ones."""

    async def replay() -> Message:
        return messages.pop(0) if messages else await receive()

    return replay


UNSTORABLE_MESSAGE = "holds a NUL character or a lone surrogate, which no database stores"


def unstorable_in(value: Any, loc: tuple[str | int, ...]) -> tuple[str | int, ...] | None:
    """Where in a parsed JSON value the first unstorable text is (a key or a string)."""
    if isinstance(value, str):
        return loc if UNSTORABLE.search(value) else None
    items: Iterable[tuple[str | int, Any]] = ()
    if isinstance(value, dict):
        items = value.items()
    elif isinstance(value, list):
        items = enumerate(value)
    for name, item in items:
        if isinstance(name, str) and UNSTORABLE.search(name):
            return (*loc, printable(name))
        found = unstorable_in(item, (*loc, name))
        if found is not None:
            return found
    return None


# The same refusal in the OpenAPI schema, so a client (or a contract test) knows it: a
# query or path parameter cannot carry a lone surrogate at all (its percent-escapes are
# decoded as UTF-8), so there only NUL is said.
STORABLE_BODY_TEXT = r"^[^\u0000\ud800-\udfff]*$"
STORABLE_PARAMETER_TEXT = r"^[^\u0000]*$"


def declare_storable_text(schema: dict[str, Any]) -> None:
    """Give every free-text string a request carries (a parameter, or a field of a body's
    schema) the pattern that `StorableText` enforces; strings with a pattern, an enum or a
    format of their own say already what they take."""
    components = schema.get("components", {}).get("schemas", {})

    def constrain(node: Any, pattern: str, seen: set[str]) -> None:
        if isinstance(node, list):
            for item in node:
                constrain(item, pattern, seen)
        if not isinstance(node, dict):
            return
        if node.get("type") == "string" and not {"pattern", "enum", "const", "format"} & set(node):
            node["pattern"] = pattern
        reference = node.get("$ref", "").removeprefix("#/components/schemas/")
        if reference in components and reference not in seen:
            seen.add(reference)
            constrain(components[reference], pattern, seen)
        for key, value in node.items():
            if key != "$ref":
                constrain(value, pattern, seen)

    for operations in schema["paths"].values():
        for operation in operations.values():
            for parameter in operation.get("parameters", []):
                if parameter["in"] in ("query", "path"):
                    constrain(parameter["schema"], STORABLE_PARAMETER_TEXT, set())
            for content in operation.get("requestBody", {}).get("content", {}).values():
                constrain(content["schema"], STORABLE_BODY_TEXT, set())


class StorableText:
    """422 for text that no database stores (NUL, lone surrogates) in the path, a query
    parameter or a JSON body, naming where it is, before any handler or query sees it."""

    def __init__(self, app: ASGIApp) -> None:
        self.app = app

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        if scope["type"] != "http":
            await self.app(scope, receive, send)
            return
        found: tuple[str | int, ...] | None = None
        if UNSTORABLE.search(scope["path"]):
            found = ("path",)
        query = scope.get("query_string", b"").decode("latin-1")
        for name, value in parse_qsl(query, keep_blank_values=True):
            if found is None and UNSTORABLE.search(name + value):
                found = ("query", printable(name))
        messages = await read_whole(receive, math.inf)
        assert messages is not None
        if found is None and "json" in Headers(scope=scope).get("content-type", ""):
            body = b"".join(m.get("body", b"") for m in messages)
            with contextlib.suppress(ValueError):  # not JSON: the route's parser says so
                found = unstorable_in(json.loads(body), ("body",))
        if found is not None:
            error = {"type": "unstorable_text", "loc": list(found), "msg": UNSTORABLE_MESSAGE}
            await JSONResponse({"detail": [error]}, status_code=422)(scope, receive, send)
            return
        await self.app(scope, replaying(messages, receive), send)
