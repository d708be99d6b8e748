"""The worker: runs queued jobs one at a time, in a thread of the serving process by default
(or as `slamdesk worker`). On start it takes back jobs whose worker died mid-stage: they are
queued again and resume after their last finished stage."""

from __future__ import annotations

import logging
import os
import shutil
import socket
import threading
import time
from datetime import timedelta
from pathlib import Path

from sqlalchemy import or_, select

from ..store import Store
from ..store import models as m
from ..store import repo
from ..store.models import utcnow
from .pipeline import HEARTBEAT_S, run_job

log = logging.getLogger("slamdesk.worker")
# a heartbeat blocked by a busy database for a while is not a dead worker; a job taken over too
# early only costs the stale attempt its work (its commits are fenced), never a double commit
STALE_S = float(os.environ.get("SLAMDESK_STALE_S", 15 * HEARTBEAT_S))


def recover_interrupted(store: Store, stale_s: float = STALE_S) -> list[int]:
    """Jobs marked running whose heartbeat stopped: their process died. Queue them again."""
    limit = utcnow() - timedelta(seconds=stale_s)
    ids = []
    with store.session() as s:
        rows = s.scalars(select(m.Job).where(m.Job.status == "running",
                                             or_(m.Job.heartbeat_at.is_(None), m.Job.heartbeat_at < limit)))
        for job in rows:
            job.status = "queued"
            job.message = f"interrupted during {job.stage}; will resume after {job.finished_stages[-1] if job.finished_stages else 'the start'}"
            ids.append(job.id)
    return ids


def sweep_scratch(store: Store, max_age_s: float = 3600.0) -> list[str]:
    """Remove what a process that died left behind: scratch folders under tmp/ (imports,
    downloads) older than `max_age_s`, and uploads no queued or running job will import; an
    import's scratch folder (tmp/import-JOB-...) stays while its job may still be running."""
    now = time.time()
    with store.session() as s:
        live = s.execute(select(m.Job.id, m.Job.input_path).where(m.Job.status.in_(("queued", "running")))).all()
    wanted = {Path(p).parts[1] for _, p in live if p and p.startswith("uploads/") and len(Path(p).parts) > 1}
    removed = []
    for area, keep in (("tmp", {f"import-{job_id}-" for job_id, _ in live}), ("uploads", wanted)):
        root = store.path(area)
        if not root.is_dir():
            continue
        for entry in root.iterdir():
            try:
                old = now - entry.lstat().st_mtime > max_age_s
            except FileNotFoundError:
                continue
            kept = entry.name in keep or (area == "tmp" and any(entry.name.startswith(k) for k in keep))
            if old and not kept:
                shutil.rmtree(entry, ignore_errors=True) if entry.is_dir() else entry.unlink(missing_ok=True)
                removed.append(f"{area}/{entry.name}")
    return removed


class Presence:
    """This worker's row among the workers seen (the health page), kept fresh by a thread every
    HEARTBEAT_S while it runs, removed when it stops; a killed worker's row stays, not seen since."""

    def __init__(self, store: Store, name: str, kind: str):
        self.store, self.name, self.kind = store, name, kind
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None

    def _beat(self) -> None:
        while not self._stop.wait(HEARTBEAT_S):
            try:
                with self.store.session() as s:
                    repo.worker_alive(s, self.name)
            except Exception as e:  # a busy database: the next beat retries
                log.warning("worker %s: heartbeat not written (%s)", self.name, e)

    def __enter__(self) -> "Presence":
        with self.store.session() as s:
            repo.worker_started(s, self.name, self.kind, socket.gethostname(), os.getpid())
        self._thread = threading.Thread(target=self._beat, name="slamdesk-presence", daemon=True)
        self._thread.start()
        return self

    def __exit__(self, *exc) -> None:
        self._stop.set()
        if self._thread:
            self._thread.join(5)
        try:
            with self.store.session() as s:
                repo.worker_stopped(s, self.name)
        except Exception:
            log.exception("worker %s: removing its row", self.name)


class Worker:
    def __init__(self, store: Store, poll_s: float = 0.5, name: str | None = None, kind: str = "embedded"):
        self.store = store
        self.poll_s = poll_s
        self.name = name or f"{socket.gethostname()}:{os.getpid()}"
        self.kind = kind
        self._stop = threading.Event()
        self._wake = threading.Event()
        self._thread: threading.Thread | None = None

    def wake(self) -> None:
        self._wake.set()

    def next_job(self) -> int | None:
        with self.store.session() as s:
            return s.scalars(select(m.Job.id).where(m.Job.status == "queued").order_by(m.Job.id)).first()

    def run_pending(self) -> int:
        """Run queued jobs until none is left; returns how many this worker ran."""
        n = 0
        while not self._stop.is_set():
            recover_interrupted(self.store)
            job_id = self.next_job()
            if job_id is None:
                return n
            status = run_job(self.store, job_id, worker=self.name)
            with self.store.session() as s:
                ran = s.scalar(select(m.Job.worker).where(m.Job.id == job_id)) == self.name
            if ran:  # not taken by another worker between the two
                log.info("job %s %s", job_id, status)
                n += 1
        return n

    def loop(self) -> None:
        try:
            if removed := sweep_scratch(self.store):
                log.info("removed %d leftover scratch folders and uploads", len(removed))
        except Exception:
            log.exception("sweeping the scratch folders")
        with Presence(self.store, self.name, self.kind):
            while not self._stop.is_set():
                try:
                    self.run_pending()
                except Exception:
                    log.exception("worker loop")
                self._wake.wait(self.poll_s)
                self._wake.clear()

    def start(self) -> "Worker":
        self._thread = threading.Thread(target=self.loop, name="slamdesk-worker", daemon=True)
        self._thread.start()
        return self

    def stop(self, timeout: float = 10) -> None:
        self._stop.set()
        self._wake.set()
        if self._thread:
            self._thread.join(timeout)
