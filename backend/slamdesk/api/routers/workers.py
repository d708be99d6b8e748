"""The health page's list of job workers: on this machine or on the cluster's, alive or not
heard from since their heartbeat stopped, each with the job it runs."""

from __future__ import annotations

from datetime import datetime, timedelta, timezone

from fastapi import APIRouter, Depends
from sqlalchemy.orm import Session

from ...jobs.worker import STALE_S
from ...store import repo
from ...store.models import utcnow
from ..deps import get_session
from ..paging import Page, page
from ..schemas import WorkerOut
from ..security import as_viewer

router = APIRouter(prefix="/api/workers", tags=["health"], dependencies=[Depends(as_viewer)])


def _utc(t: datetime) -> datetime:
    return t if t.tzinfo else t.replace(tzinfo=timezone.utc)  # SQLite keeps no zone; the times are UTC


@router.get("", response_model=list[WorkerOut])
def list_workers(pg: Page = Depends(page), s: Session = Depends(get_session, scope="function")):
    limit = utcnow() - timedelta(seconds=STALE_S)
    out = []
    for w, job in repo.workers_seen(s):
        seen = _utc(w.seen_at)
        out.append(WorkerOut(name=w.name, kind=w.kind, host=w.host, started_at=_utc(w.started_at), seen_at=seen,
                             alive=seen >= limit, job_id=job.id if job else None, stage=job.stage if job else None,
                             fraction=job.fraction if job else None))
    return pg.of_list(out)
