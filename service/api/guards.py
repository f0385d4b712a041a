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

import hashlib
import math
import time
from collections.abc import Iterable
from urllib.parse import urlsplit

from fastapi.responses import JSONResponse
from starlette.datastructures import Headers
from starlette.types import ASGIApp, Message, Receive, Scope, Send

from service.api.redaction import carries_secret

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
    """400 for a key in the query string or a Host that is not the service's; 403 for a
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
        if query and carries_secret(query, self.api_token):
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
    """At most `per_minute` writes and refused requests (any answer of 400 or more) a minute
    from one client address and from one key, as token buckets refilled evenly: past it,
    every request from there gets 429 with Retry-After until a token is back. Reads that
    succeed take no token: pages poll."""

    def __init__(self, app: ASGIApp, per_minute: int) -> None:
        self.app = app
        self.capacity = float(per_minute)
        self.rate = per_minute / 60.0  # tokens a second
        self.buckets: dict[str, tuple[float, float]] = {}  # who -> (tokens, at)

    # Past this many buckets, the full ones are let go: a full bucket is the same as none,
    # so memory holds the callers of about the last minute, not every caller ever seen.
    PRUNE_ABOVE = 4096

    def _prune(self, now: float) -> None:
        self.buckets = {
            who: (tokens, at)
            for who, (tokens, at) in self.buckets.items()
            if tokens + (now - at) * self.rate < self.capacity
        }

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

    def _callers(self, scope: Scope) -> list[str]:
        callers = [f"address {(scope.get('client') or ('?',))[0]}"]
        key = bearer_key(Headers(scope=scope))
        if key is not None:
            callers.append("key " + hashlib.sha256(key.encode()).hexdigest())
        return callers

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        if scope["type"] != "http":
            await self.app(scope, receive, send)
            return
        callers, now = self._callers(scope), time.monotonic()
        if scope["method"] in WRITES:  # a write takes a token
            wait = max(self._take(who, now) for who in callers)
        else:  # a read needs one left (refusals took them), and takes one if it is refused
            wait = max(self._left(who, now) for who in callers)
        if wait > 0:
            await self._too_many(scope, receive, send, wait)
            return

        async def count_refusals(message: Message) -> None:
            refused = message["type"] == "http.response.start" and message["status"] >= 400
            if refused and scope["method"] not in WRITES:  # a write was counted already
                for who in callers:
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
