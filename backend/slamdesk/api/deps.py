"""Request-scoped dependencies: the store, a session, who is asking."""

from __future__ import annotations

from typing import Iterator

from fastapi import Header, Request
from sqlalchemy.orm import Session

from ..store import Store


def get_store(request: Request) -> Store:
    return request.app.state.store


def get_session(request: Request) -> Iterator[Session]:
    with request.app.state.store.session() as s:
        yield s


def get_actor(x_slamdesk_user: str | None = Header(default=None)) -> str:
    """Who made a decision; the dashboard sends the reviewer's name in X-Slamdesk-User."""
    return (x_slamdesk_user or "anonymous").strip()[:100] or "anonymous"

