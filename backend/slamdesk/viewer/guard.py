"""The viewer's websocket answers only pages of its own origin on loopback.

viser serves its page and its websocket on one port and checks neither the Origin nor the Host
of a connection: any web page the reviewer has open could connect to ws://127.0.0.1:8080 and
press the viewer's buttons (Approve, Re-optimise) under the reviewer's name (cross-site
WebSocket hijacking), or read the scene after pointing its own name at 127.0.0.1 (DNS
rebinding). viser has no hook for this, so the check wraps the `process_request` viser hands
to websockets' `serve` (which also serves its page): a connection or page request whose Host is
not a loopback name, or whose Origin is not the viewer's own, is answered 403."""

from __future__ import annotations

import functools
import http
from urllib.parse import urlsplit

import websockets.asyncio.server

from ..hosts import LOOPBACK_NAMES, host_name

_installed = False


def refusal(host: str | None, origin: str | None) -> str | None:
    """Why a request with these headers is refused, or None."""
    if host_name(host or "") not in LOOPBACK_NAMES:
        return f"the viewer does not answer to the host {host!r}"
    if origin is not None and urlsplit(origin).netloc.lower() != (host or "").lower():
        return f"the viewer's websocket is not for pages of {origin}"
    return None


def install() -> None:
    """Wrap websockets' `serve` once, for viser's server only (its process_request)."""
    global _installed
    if _installed:
        return
    original = websockets.asyncio.server.serve

    @functools.wraps(original)
    def serve(*args, process_request=None, **kwargs):
        if process_request is None or "viser" not in getattr(process_request, "__qualname__", ""):
            return original(*args, process_request=process_request, **kwargs)

        def guarded(connection, request):
            hosts, origins = request.headers.get_all("Host"), request.headers.get_all("Origin")
            why = refusal(hosts[0] if len(hosts) == 1 else None, origins[0] if origins else None)
            if len(origins) > 1:
                why = "more than one Origin"
            if why is not None:
                return connection.respond(http.HTTPStatus.FORBIDDEN, why + "\n")
            return process_request(connection, request)

        return original(*args, process_request=guarded, **kwargs)

    websockets.asyncio.server.serve = serve  # type: ignore[misc,assignment]  # the one patch, on purpose
    _installed = True
