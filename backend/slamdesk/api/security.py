"""Who is asking, and what they may do; the checks every request passes before a router sees it.

- Authentication: `Authorization: Bearer <token>` (scripts, `slamdesk users add` prints one) or
  the dashboard's session cookie (POST /api/auth/login). With no users in the database and the
  server bound to loopback, it runs as one local user (the name in `X-Slamdesk-User`, else
  "local"), who may do everything; `slamdesk serve` refuses a non-loopback address without users.
- Roles: viewer (read), reviewer (decisions, landmarks, targets, spans, re-optimise), admin
  (projects, imports, uploads, jobs, users). Routers ask with `Depends(as_reviewer)` etc.
- Every request: its Host must be one the server answers to (DNS rebinding), a mutation must
  carry `X-Requested-With: slamdesk` or a bearer token and, if the browser says where it comes
  from, come from this origin (cross-site requests); bodies are capped; answers carry security
  headers.
"""

from __future__ import annotations

import json
import os
import socket
from dataclasses import dataclass
from urllib.parse import unquote, urlsplit

from fastapi import Depends, HTTPException, Request, status
from fastapi.security import HTTPBearer

from ..hosts import LOOPBACK_NAMES, host_name, is_loopback
from ..store import users

SESSION_COOKIE = "slamdesk_session"
CSRF_HEADER = "x-requested-with"
CSRF_VALUE = "slamdesk"
SAFE_METHODS = ("GET", "HEAD", "OPTIONS")


@dataclass(frozen=True)
class Principal:
    name: str
    role: str
    via: str  # token | session | local


def default_allowed_hosts(bind_host: str) -> set[str]:
    """The names this server answers to: loopback, the address it binds, this machine's names,
    and those in SLAMDESK_ALLOWED_HOSTS (comma-separated)."""
    names = set(LOOPBACK_NAMES)
    if bind_host not in ("0.0.0.0", "::", ""):
        names.add(bind_host.strip("[]"))
    if not is_loopback(bind_host):
        names |= {socket.gethostname(), socket.getfqdn()}
    names |= {h.strip() for h in os.environ.get("SLAMDESK_ALLOWED_HOSTS", "").split(",") if h.strip()}
    return {n.lower() for n in names}


def local_user_name(raw: str | None) -> str:
    """The dashboard sends the typed name percent-encoded (headers carry only Latin-1)."""
    name = unquote(raw or "").strip()
    return "".join(ch for ch in name if ch.isprintable())[:100] or "local"


# declared for the API docs (their Authorize button); the header itself is read below
_bearer_scheme = HTTPBearer(auto_error=False, description="an API token from `slamdesk users add` or `users token`")


def principal(request: Request, _: object = Depends(_bearer_scheme)) -> Principal:
    """The authenticated user of this request (401 if none)."""
    cached = getattr(request.state, "principal", None)
    if cached is not None:
        return cached
    store = request.app.state.store
    auth = request.headers.get("authorization", "")
    cookie = request.cookies.get(SESSION_COOKIE)
    found: Principal | None = None
    with store.session() as s:
        if auth.lower().startswith("bearer "):
            user = users.user_for_token(s, auth[7:].strip())
            if user is None:
                raise HTTPException(status.HTTP_401_UNAUTHORIZED, "the API token is not valid (revoked or mistyped)",
                                    headers={"WWW-Authenticate": "Bearer"})
            found = Principal(user.name, user.role, "token")
        elif cookie:
            user = users.user_for_session(s, cookie)
            if user is not None:
                found = Principal(user.name, user.role, "session")
        if found is None and request.app.state.local_mode and not users.any_users(s):
            found = Principal(local_user_name(request.headers.get("x-slamdesk-user")), "admin", "local")
    if found is None:
        raise HTTPException(status.HTTP_401_UNAUTHORIZED, "sign in first (the dashboard's login, or an API token "
                            "in Authorization: Bearer)", headers={"WWW-Authenticate": "Bearer"})
    request.state.principal = found
    return found


def require(role: str):
    def dependency(p: Principal = Depends(principal)) -> Principal:
        if not users.role_at_least(p.role, role):
            raise HTTPException(status.HTTP_403_FORBIDDEN, f"{p.name} is a {p.role}; this needs the {role} role")
        return p
    dependency.__name__ = f"as_{role}"
    return dependency


as_viewer = require("viewer")
_reviewer = require("reviewer")
_admin = require("admin")


def as_reviewer(p: Principal = Depends(_reviewer)) -> str:
    """The actor of a reviewer's write (their name, as events record it)."""
    return p.name


def as_admin(p: Principal = Depends(_admin)) -> str:
    return p.name


class RequestGuard:
    """ASGI middleware: Host allow-list, cross-site mutation refusal, body caps, security headers."""

    def __init__(self, app, allowed_hosts: set[str], max_body: int, max_upload: int):
        self.app = app
        self.allowed_hosts = {h.lower() for h in allowed_hosts}
        self.max_body, self.max_upload = max_body, max_upload

    async def __call__(self, scope, receive, send):
        if scope["type"] != "http":
            return await self.app(scope, receive, send)
        headers = {k.decode("latin-1"): v.decode("latin-1") for k, v in scope["headers"]}
        host = host_name(headers.get("host", ""))
        if host not in self.allowed_hosts:
            return await _refuse(send, 400, f"this server does not answer to the host {host!r}; add it to "
                                            "SLAMDESK_ALLOWED_HOSTS or --allowed-host if it is yours")
        method = scope["method"]
        if method not in SAFE_METHODS:
            origin = headers.get("origin")
            if origin is not None and urlsplit(origin).netloc.lower() != headers.get("host", "").lower():
                return await _refuse(send, 403, f"cross-site request from {origin} refused")
            bearer = headers.get("authorization", "").lower().startswith("bearer ")
            if not bearer and headers.get(CSRF_HEADER, "").lower() != CSRF_VALUE:
                return await _refuse(send, 403, f"a request that changes something needs the header "
                                                f"X-Requested-With: {CSRF_VALUE} (or a bearer token)")
        limit = self.max_upload if scope["path"].endswith("/recordings/upload") else self.max_body
        length = headers.get("content-length")
        if length is not None and (not length.isdigit() or int(length) > limit):
            return await _refuse(send, 413, f"the request body is larger than this server takes ({limit:,} bytes)")
        received = 0
        started = False

        async def counted_receive():
            nonlocal received
            message = await receive()
            if message["type"] == "http.request":
                received += len(message.get("body", b""))
                if received > limit:
                    raise BodyTooLarge(limit)
            return message

        async def send_with_headers(message):
            nonlocal started
            if message["type"] == "http.response.start":
                started = True
                message["headers"] = list(message.get("headers", [])) + _security_headers(scope["path"])
            await send(message)

        try:
            await self.app(scope, counted_receive, send_with_headers)
        except BodyTooLarge as e:
            if not started:
                await _refuse(send, 413, f"the request body is larger than this server takes ({e.limit:,} bytes)")


class BodyTooLarge(Exception):
    def __init__(self, limit: int):
        self.limit = limit


def _security_headers(path: str) -> list[tuple[bytes, bytes]]:
    h = [(b"x-content-type-options", b"nosniff"), (b"x-frame-options", b"DENY"),
         (b"referrer-policy", b"same-origin"), (b"cross-origin-opener-policy", b"same-origin")]
    if not path.startswith(("/docs", "/redoc")):  # the API docs load Swagger UI from its CDN
        h.append((b"content-security-policy", b"default-src 'self'; img-src 'self' data: blob:; "
                  b"style-src 'self' 'unsafe-inline'; script-src 'self'; connect-src 'self'; frame-ancestors 'none'; "
                  b"base-uri 'none'; form-action 'self'"))
    return h


async def _refuse(send, code: int, detail: str) -> None:
    body = json.dumps({"detail": detail}).encode()
    await send({"type": "http.response.start", "status": code,
                "headers": [(b"content-type", b"application/json"), (b"content-length", str(len(body)).encode()),
                            *_security_headers("")]})
    await send({"type": "http.response.body", "body": body})
