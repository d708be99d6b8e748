"""What a stage is handed: its job's config and seed, the recording, progress reporting with
cancellation, and a commit fenced to the worker and attempt that own the job."""

from __future__ import annotations

import time
from typing import Callable, cast

import numpy as np
from sqlalchemy import CursorResult, update

from ..config import PipelineConfig
from ..store import Store
from ..store import models as m
from ..store.models import utcnow
from ..store.recordings import load_recording_of
from ..store.repo import get_or_404


class JobCancelled(Exception):
    pass


class JobLost(Exception):
    """Another worker took the job over (this one's heartbeat went stale): stop without writing."""


def owned(job_id: int, worker: str, attempt: int):
    """The job row as long as this worker's attempt still owns it."""
    return (m.Job.id == job_id, m.Job.worker == worker, m.Job.attempts == attempt, m.Job.status == "running")


def fence(s, job_id: int, worker: str, attempt: int) -> None:
    """Inside a write transaction: take the job's row for this worker's attempt, or raise
    JobLost. The conditional update holds the row (SQLite: the database) until the commit, so a
    stage's outputs are committed only by the attempt that owns the job, and at most once."""
    res = s.execute(update(m.Job).where(*owned(job_id, worker, attempt)).values(heartbeat_at=utcnow()))
    if cast(CursorResult, res).rowcount != 1:
        raise JobLost(f"job {job_id} is no longer run by {worker} (attempt {attempt})")


class StageContext:
    def __init__(self, store: Store, job: m.Job, stage: str, on_progress: Callable | None, actor: str,
                 worker: str = "inline", attempt: int = 0):
        self.store = store
        self.worker, self.attempt = worker, attempt
        self.job_id = job.id
        self.project_id = job.project_id
        self._recording_id = job.recording_id
        self.config = PipelineConfig.model_validate(job.config)
        self.seed = job.seed
        self.stage = stage
        self.actor = actor
        self._on_progress = on_progress
        self._last_write = 0.0
        self._recording = None
        self._with_vertical = False
        self.finished = False

    @property
    def recording_id(self) -> int:
        """The job's recording (the import stage makes it; every later stage has one)."""
        if self._recording_id is None:
            raise RuntimeError(f"job {self.job_id} has no recording yet: its import stage has not run")
        return self._recording_id

    @recording_id.setter
    def recording_id(self, value: int) -> None:
        self._recording_id = value

    def recording(self, vertical_scans: bool = True, held_scans: np.ndarray | None = None):
        """The job's recording, read once per stage; vertical_scans=False: without the vertical
        LiDAR's scans, which only the cloud stage uses (the 2D stages need not hold them).
        `held_scans`: only these horizontal scans' ranges (ScanStream.held), read anew."""
        if held_scans is not None:
            return load_recording_of(self.store, self.recording_id, vertical_scans, held_scans)
        if self._recording is None or (vertical_scans and not self._with_vertical):
            self._recording = load_recording_of(self.store, self.recording_id, vertical_scans)
            self._with_vertical = vertical_scans
        return self._recording

    def progress(self, fraction: float, message: str = "") -> None:
        """Report progress of this stage (0..1); raises JobCancelled if a cancel was asked for."""
        if self._on_progress:
            self._on_progress(self.stage, fraction, message)
        now = time.monotonic()
        if now - self._last_write < 0.25 and fraction < 1.0:
            return
        self._last_write = now
        with self.store.session() as s:
            fence(s, self.job_id, self.worker, self.attempt)
            job = get_or_404(s, m.Job, self.job_id)
            if job.cancel_requested:
                raise JobCancelled()
            job.fraction, job.message = float(fraction), message

    def preview(self, png: bytes, scans: int, total: int, phase: str = "") -> None:
        """Show the map made so far (an image) while the stage runs; replaced by the next one."""
        with self.store.session() as s:
            fence(s, self.job_id, self.worker, self.attempt)
            row = s.get(m.JobPreview, self.job_id)
            if row is None:
                row = m.JobPreview(job_id=self.job_id, png=png, scans=scans, total=total, phase=phase)
                s.add(row)
            row.png, row.scans, row.total, row.phase, row.at = png, scans, total, phase, utcnow()
            get_or_404(s, m.Job, self.job_id).preview_at = row.at

    def finish(self, commit: Callable) -> None:
        """Write the stage's outputs and mark it finished, in one transaction, fenced to this
        worker's attempt."""
        with self.store.session() as s:
            fence(s, self.job_id, self.worker, self.attempt)
            job = get_or_404(s, m.Job, self.job_id)
            if job.cancel_requested:
                raise JobCancelled()
            out = commit(s) or {}
            job = get_or_404(s, m.Job, self.job_id)
            job.finished_stages = [*job.finished_stages, self.stage]
            job.report = {**job.report, self.stage: {**job.report.get(self.stage, {}), **out}}
        self.finished = True
