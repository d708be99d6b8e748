from __future__ import annotations

import asyncio
import json
import threading
import time

from fastapi import APIRouter, Depends, HTTPException, Request, status
from fastapi.responses import Response, StreamingResponse
from sqlalchemy.orm import Session

from ...errors import NotFound
from ...jobs import create_job, request_cancel
from ...store import Store
from ...store import models as m
from ...store import repo
from ..deps import get_session, get_store
from ..paging import Page, page
from ..security import Principal, as_admin, as_viewer, require
from ..schemas import JobCreate, JobOut

router = APIRouter(prefix="/api/jobs", tags=["jobs"], dependencies=[Depends(as_viewer)])
TERMINAL = ("done", "failed", "cancelled")
# progress streams: each polls the database, so their number is capped; one lasts at most an
# hour (EventSource reconnects by itself)
MAX_STREAMS = 64
STREAM_S = 3600.0
_streams = threading.BoundedSemaphore(MAX_STREAMS)


@router.get("", response_model=list[JobOut])
def list_jobs(project_id: int | None = None, pg: Page = Depends(page),
              s: Session = Depends(get_session, scope="function")):
    """Jobs, newest first."""
    return pg.of_query(s, repo.jobs_query(project_id))


@router.post("", response_model=JobOut, status_code=status.HTTP_202_ACCEPTED)
def create(body: JobCreate, request: Request, store: Store = Depends(get_store), actor: str = Depends(as_admin)):
    """Process an imported recording again (e.g. only `render`)."""
    job_id = create_job(store, body.project_id, recording_id=body.recording_id, stages_=body.stages,
                        seed=body.seed, actor=actor)
    request.app.state.wake_worker()
    with store.session() as s:
        return JobOut.model_validate(s.get(m.Job, job_id))


@router.get("/{job_id}", response_model=JobOut)
def get_job(job_id: int, s: Session = Depends(get_session, scope="function")):
    return repo.get_or_404(s, m.Job, job_id)


@router.get("/{job_id}/preview.png", response_class=Response,
            responses={200: {"content": {"image/png": {}}, "description": "the map so far"}})
def preview(job_id: int, s: Session = Depends(get_session, scope="function")):
    """The map a running slam stage has made so far (its best particle's map, the path in red),
    renewed every few seconds; before the filter starts, LiDAR odometry's local map. X-Scans says
    how far into the recording's scans it is, X-Phase which of the two it shows."""
    job = repo.get_or_404(s, m.Job, job_id)
    row = s.get(m.JobPreview, job_id)
    if row is None:
        raise NotFound(f"job {job_id} has no map preview: it is {job.status}"
                       + (f", in its {job.stage} stage" if job.status == "running" and job.stage else "")
                       + "; a preview is shown while a slam stage runs")
    return Response(row.png, media_type="image/png",
                    headers={"Cache-Control": "no-store", "X-Scans": f"{row.scans}/{row.total}",
                             "X-Phase": row.phase})


@router.post("/{job_id}/cancel", response_model=JobOut)
def cancel(job_id: int, store: Store = Depends(get_store), p: Principal = Depends(require("reviewer"))):
    """Cancel a job: an admin any, a reviewer the ones they queued (a re-optimisation)."""
    with store.session() as s:
        job = repo.get_or_404(s, m.Job, job_id)
        if p.role != "admin" and job.created_by != p.name:
            raise HTTPException(status.HTTP_403_FORBIDDEN, f"job {job_id} was queued by {job.created_by}; only they "
                                                           "or an admin can cancel it")
    request_cancel(store, job_id, p.name)
    with store.session() as s:
        return JobOut.model_validate(s.get(m.Job, job_id))


@router.get("/{job_id}/events")
async def events(job_id: int, request: Request, store: Store = Depends(get_store)):
    """Live progress as server-sent events: one `progress` event per change, then `end`."""
    with store.session() as s:
        repo.get_or_404(s, m.Job, job_id)
    if not _streams.acquire(blocking=False):
        raise HTTPException(status.HTTP_503_SERVICE_UNAVAILABLE, f"{MAX_STREAMS} progress streams are open; "
                            "poll GET /api/jobs/{job_id} instead or try again shortly", headers={"Retry-After": "10"})

    def snapshot() -> dict:
        with store.session() as s:
            return JobOut.model_validate(s.get(m.Job, job_id)).model_dump(mode="json")

    async def stream():
        try:
            async for event in _progress():
                yield event
        finally:
            _streams.release()

    async def _progress():
        last = None
        until = time.monotonic() + STREAM_S
        while not await request.is_disconnected() and time.monotonic() < until:
            snap = await asyncio.to_thread(snapshot)
            key = (snap["status"], snap["stage"], snap["fraction"], snap["message"], snap["preview_at"])
            if key != last:
                last = key
                yield f"event: progress\ndata: {json.dumps(snap)}\n\n"
            if snap["status"] in TERMINAL:
                yield f"event: end\ndata: {json.dumps({'status': snap['status']})}\n\n"
                return
            await asyncio.sleep(0.3)

    return StreamingResponse(stream(), media_type="text/event-stream",
                             headers={"Cache-Control": "no-cache", "X-Accel-Buffering": "no"})
