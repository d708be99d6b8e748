"""Jobs: a list of named stages run in order, with progress, cancellation and resume."""

from __future__ import annotations

import ctypes
import gc
import logging
import sys
import threading
import time
from pathlib import Path
from typing import Callable, cast

from sqlalchemy import CursorResult, delete, select, update

from ..config import PipelineConfig
from ..errors import Conflict, InputError, NotFound
from ..store import Store
from ..store import models as m
from ..store import repo
from ..store.models import utcnow
from . import stages
from .context import JobCancelled, JobLost, StageContext, fence, owned

# The whole pipeline, in order.
PIPELINE_ORDER = ("import", "slam", "loops", "optimise", "render", "cloud")
STAGES: dict[str, Callable] = {
    "import": stages.stage_import,
    "slam": stages.stage_slam,
    "loops": stages.stage_loops,
    "optimise": stages.stage_optimise,
    "render": stages.stage_render,
    "cloud": stages.stage_cloud,
}
# slam and optimise write the sub-maps; render re-renders them (e.g. with another resolution);
# cloud builds the 3D cloud from the latest trajectory (it does nothing without a vertical LiDAR).
DEFAULT_STAGES = ["import", "slam", "loops", "optimise", "cloud"]
HEARTBEAT_S = 2.0
log = logging.getLogger("slamdesk.jobs")
_libc: ctypes.CDLL | None
try:  # glibc's malloc_trim (Linux); elsewhere nothing to trim
    _libc = ctypes.CDLL("libc.so.6")
    _libc.malloc_trim  # noqa: B018 (raises AttributeError where it is missing)
except (OSError, AttributeError):
    _libc = None


# The process's peak so far (MiB): the kernel forgets it (ru_maxrss too) when its high-water
# mark is reset, so it is kept here
_process_peak_mib = 0


def _high_water_mib() -> int | None:
    """The kernel's high-water mark of this process's resident memory (Linux), MiB."""
    try:
        with open("/proc/self/status") as f:
            hwm = next((line for line in f if line.startswith("VmHWM:")), None)
    except OSError:
        return None
    return None if hwm is None else round(int(hwm.split()[1]) / 1024)


def reset_stage_peak() -> None:
    """Start the kernel's high-water mark of this process again (Linux: clear_refs 5), so the
    peak read after a stage is that stage's own, not the largest of any stage before it. First
    the memory the last stage freed goes back to the system: glibc keeps freed heap (its mmap
    threshold rises with each large array freed, so later arrays of up to 32 MB come from the
    heap), and the next stage would start where the last one peaked."""
    global _process_peak_mib
    _process_peak_mib = max(_process_peak_mib, _high_water_mib() or 0)
    gc.collect()
    if _libc is not None:
        _libc.malloc_trim(0)
    try:
        with open("/proc/self/clear_refs", "w") as f:
            f.write("5")
    except OSError:  # not Linux, or not allowed: only the process's peak is reported
        pass


def peak_memory() -> dict:
    """The peak resident memory (MiB) of this process so far and, on Linux, of the stage that
    just ran (`stage_peak_mib`: since `reset_stage_peak`). In a worker that ran other jobs
    before, the process's peak is theirs too."""
    out = {}
    stage = _high_water_mib()
    if stage is not None:
        out["stage_peak_mib"] = stage
    try:
        import resource
    except ImportError:  # not on Windows
        return out
    peak = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / (2 ** 20 if sys.platform == "darwin" else 1024)
    return {**out, "process_peak_mib": round(max(peak, _process_peak_mib, stage or 0))}


def create_job(store: Store, project_id: int, *, input_path: str | None = None, recording_id: int | None = None,
               stages_: list[str] | None = None, config: PipelineConfig | None = None, seed: int = 0,
               input_options: dict | None = None, actor: str = "cli") -> int:
    """Queue a job: import `input_path` and process it, or process an existing recording."""
    cfg = config or PipelineConfig()
    if stages_ is None:
        stages_ = list(DEFAULT_STAGES) if input_path else [s for s in DEFAULT_STAGES if s != "import"]
        if cfg.slam.method == "odometry-passthrough":
            # the poses are the raw odometry (a check of the reader and the metric together): no
            # loops and no optimisation move them
            stages_ = [s for s in stages_ if s not in ("loops", "optimise")]
    unknown = [s for s in stages_ if s not in STAGES]
    if unknown:
        raise InputError("stages", f"unknown or not yet available stage {unknown[0]!r}; available: {', '.join(STAGES)}")
    if "import" in stages_ and not input_path:
        raise InputError("job", "the import stage needs an input path", field="input_path")
    if "import" not in stages_ and recording_id is None:
        raise InputError("job", "without an import stage the job needs a recording", field="recording_id")
    stages_ = sorted(stages_, key=PIPELINE_ORDER.index)
    if input_path is not None:
        store.refuse_database(input_path, input_path, "input_path")
        # inside the data folder it is kept relative: the folder may move, answers show no server paths
        p = Path(input_path).resolve()
        inside = p.is_relative_to(store.data_dir)
        input_path = p.relative_to(store.data_dir).as_posix() if inside else str(p)
        if inside:
            store.publish(input_path)  # for a worker on another machine (store/objects.py)
    with store.session() as s:
        repo.get_or_404(s, m.Project, project_id)
        if recording_id is not None:
            repo.get_or_404(s, m.Recording, recording_id)
        job = m.Job(project_id=project_id, recording_id=recording_id, input_path=input_path,
                    input_options=input_options or {}, stages=stages_, finished_stages=[], status="queued",
                    config=cfg.model_dump(), seed=seed, report={}, message="queued", created_by=actor)
        s.add(job)
        s.flush()
        repo.log_event(s, actor, "create", "job", job.id, project_id, stages=stages_)
        return job.id


def queue_reoptimisation(store: Store, recording_id: int, actor: str = "cli") -> int:
    """Queue a re-optimisation (optimise, then the cloud) with the decisions and landmarks as they
    are now: what the API's Re-optimise and the viewer's both do."""
    with store.session() as s:
        rec = repo.get_or_404(s, m.Recording, recording_id)
        if s.scalar(select(m.Node.id).where(m.Node.recording_id == recording_id).limit(1)) is None:
            raise Conflict(f"recording {recording_id} has no pose graph yet: wait for its slam stage")
        busy = s.scalar(select(m.Job.id).where(m.Job.recording_id == recording_id,
                                               m.Job.status.in_(("queued", "running"))).limit(1))
        if busy is not None:
            raise Conflict(f"job {busy} is still processing recording {recording_id}: wait for it to finish")
        project_id, cfg = rec.project_id, repo.config_of_recording(s, recording_id)
    return create_job(store, project_id, recording_id=recording_id, stages_=["optimise", "cloud"], config=cfg,
                      actor=actor)


def request_cancel(store: Store, job_id: int, actor: str = "cli") -> str:
    with store.session() as s:
        job = repo.get_or_404(s, m.Job, job_id)
        if job.status in ("done", "failed", "cancelled"):
            return job.status
        if job.status == "queued":
            job.status, job.message, job.finished_at = "cancelled", "cancelled before it started", utcnow()
        else:
            job.cancel_requested = True
            job.message = "cancelling..."
        repo.log_event(s, actor, "cancel", "job", job_id, job.project_id)
        return job.status


def _heartbeat(store: Store, job_id: int, worker: str, attempt: int, stop: threading.Event) -> None:
    while not stop.wait(HEARTBEAT_S):
        try:
            with store.session() as s:
                res = s.execute(update(m.Job).where(*owned(job_id, worker, attempt)).values(heartbeat_at=utcnow()))
            if cast(CursorResult, res).rowcount != 1:
                return  # taken over: the stage finds out at its next progress or commit
        except Exception as e:  # a busy database must not kill the job; the next beat retries
            log.warning("job %s: heartbeat not written (%s); retrying", job_id, e)


def claim(store: Store, job_id: int, worker: str) -> int | None:
    """Take a queued job; returns this attempt's number, or None if someone else took it."""
    with store.session() as s:
        res = s.execute(update(m.Job).where(m.Job.id == job_id, m.Job.status == "queued")
                        .values(status="running", worker=worker, attempts=m.Job.attempts + 1,
                                heartbeat_at=utcnow()))
        if cast(CursorResult, res).rowcount != 1:
            return None
        return s.scalar(select(m.Job.attempts).where(m.Job.id == job_id))


def run_job(store: Store, job_id: int, worker: str = "inline", on_progress: Callable | None = None,
            actor: str = "worker") -> str:
    """Run a queued job's unfinished stages in order. Returns the final status."""
    attempt = claim(store, job_id, worker)
    if attempt is None:
        with store.session() as s:
            return repo.get_or_404(s, m.Job, job_id).status
    stop = threading.Event()
    beat = threading.Thread(target=_heartbeat, args=(store, job_id, worker, attempt, stop), daemon=True)
    beat.start()
    status, error = "done", None
    try:
        with store.session() as s:
            job = repo.get_or_404(s, m.Job, job_id)
            if job.started_at is None:
                job.started_at = utcnow()
            todo = [st for st in job.stages if st not in job.finished_stages]
            resumed = bool(job.finished_stages)
            if resumed:
                job.message = f"resuming after {job.finished_stages[-1]}"
        for stage in todo:
            with store.session() as s:
                fence(s, job_id, worker, attempt)
                job = repo.get_or_404(s, m.Job, job_id)
                if job.cancel_requested:
                    raise JobCancelled()
                job.stage, job.fraction, job.message = stage, 0.0, f"{stage}: starting"
            t0 = time.perf_counter()
            with store.session() as s:
                job = repo.get_or_404(s, m.Job, job_id)
            reset_stage_peak()
            ctx = StageContext(store, job, stage, on_progress, actor, worker, attempt)
            STAGES[stage](ctx)
            if not ctx.finished:
                raise RuntimeError(f"stage {stage} returned without writing its results")
            seconds = time.perf_counter() - t0
            with store.session() as s:
                fence(s, job_id, worker, attempt)
                job = repo.get_or_404(s, m.Job, job_id)
                job.report = {**job.report, stage: {**job.report.get(stage, {}), "seconds": round(seconds, 3),
                                                    **peak_memory()}}
                job.fraction = 1.0
            if on_progress:
                on_progress(stage, 1.0, "done")
    except JobLost as e:
        log.warning("%s", e)
        return "lost"
    except JobCancelled:
        status = "cancelled"
    except InputError as e:
        status, error = "failed", str(e)
    except NotFound as e:
        status, error = "failed", str(e)
    except Exception as e:  # a bug: keep the type so the operator can report it
        status, error = "failed", f"{type(e).__name__}: {e}"
    finally:
        stop.set()
        beat.join(timeout=5)
    try:
        with store.session() as s:
            fence(s, job_id, worker, attempt)
            job = repo.get_or_404(s, m.Job, job_id)
            job.status, job.error, job.finished_at = status, error, utcnow()
            # the preview was the map so far: the stages' products replace it
            s.execute(delete(m.JobPreview).where(m.JobPreview.job_id == job_id))
            job.preview_at = None
            job.message = {"done": "finished", "cancelled": "cancelled", "failed": error or "failed"}[status]
            repo.log_event(s, actor, status, "job", job_id, job.project_id, error=error)
            input_path = job.input_path
    except JobLost as e:
        log.warning("%s", e)
        return "lost"
    if status != "done" and input_path:
        stages.discard_upload(store, store.path(input_path))
    return status
