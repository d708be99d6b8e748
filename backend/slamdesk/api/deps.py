"""Request-scoped dependencies: the store, a session, who is asking."""

from __future__ import annotations

import threading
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


_recordings: dict[tuple[str, float], object] = {}
_recordings_lock = threading.Lock()


def recording_for_review(store: Store, recording_id: int):
    """A recording read once and kept (the last two) for the review endpoints, which ask for it
    once per image or overlay: reading a large recording folder takes seconds. Keyed by the
    folder and its recording.json's mtime, so a re-imported folder is read again."""
    from ..jobs.stages import load_recording_of
    from ..store import models as m
    from ..store import repo

    with store.session() as s:
        folder = store.path(repo.get_or_404(s, m.Recording, recording_id).folder)
    meta = folder / "recording.json"
    key = (str(folder), meta.stat().st_mtime if meta.exists() else 0.0)
    with _recordings_lock:  # requests run in a thread pool: one reads, the others wait for it
        rec = _recordings.get(key)
        if rec is None:
            rec = load_recording_of(store, recording_id)
            while len(_recordings) >= 2:
                _recordings.pop(next(iter(_recordings)))
            _recordings[key] = rec
    return rec
