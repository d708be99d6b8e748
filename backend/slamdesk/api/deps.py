"""Request-scoped dependencies: the store, a session (who is asking: security.py)."""

from __future__ import annotations

from typing import Iterator

from fastapi import Request
from sqlalchemy.orm import Session

from ..store import Store


def get_store(request: Request) -> Store:
    return request.app.state.store


def get_session(request: Request) -> Iterator[Session]:
    """A request's transaction, committed when the route returns. Routes take it with
    Depends(get_session, scope="function"): by default FastAPI ends a dependency with yield after
    the response is sent, so a 201 could reach the client before the commit (its next read did not
    see the write) or without it (a failed commit lost an operator's decision)."""
    with request.app.state.store.session() as s:
        yield s
