"""Cluster mode: jobs carried by procrastinate, a task queue in the cluster's PostgreSQL (no
broker), to `slamdesk worker --cluster` processes on any machine (docs/cluster.md says why this
engine). The job rows stay the record (stages, progress, resume, the fenced commits of
pipeline.run_job); procrastinate brings "run job N" to one free worker, retries with back-off,
and notices a worker that died (its heartbeat stops), whose job another worker then resumes
after its last finished stage."""

from __future__ import annotations

import asyncio
import logging
import os
import socket

import procrastinate
from procrastinate.exceptions import AlreadyEnqueued
from procrastinate.schema import SchemaManager
from sqlalchemy import select
from sqlalchemy.engine import make_url

from ..store import Store
from ..store import models as m
from .pipeline import run_job
from .worker import STALE_S, Presence, recover_interrupted

log = logging.getLogger("slamdesk.cluster")
QUEUE = "slamdesk"
RUN_TASK = "slamdesk.run_job"
# a worker whose heartbeat (every STALE_S / 5 s) stopped for STALE_S is dead: its job is retried
HEARTBEAT_S = max(1.0, STALE_S / 5)


class StillOwned(Exception):
    """The job's row is still held by a worker whose heartbeat has not yet gone stale: retried
    later (procrastinate's back-off) rather than dropped."""


def _conninfo(url: str) -> str:
    u = make_url(url)
    if u.get_backend_name() != "postgresql":
        raise ValueError(f"cluster mode needs PostgreSQL (the task queue lives in it), not {u.get_backend_name()}")
    return u.set(drivername="postgresql").render_as_string(hide_password=False)


def _lock(job_id: int) -> str:
    return f"slamdesk-job-{job_id}"


def make_app(store: Store) -> procrastinate.App:
    """The procrastinate app on the store's PostgreSQL, with slamdesk's two tasks."""
    app = procrastinate.App(connector=procrastinate.PsycopgConnector(conninfo=_conninfo(store.url)))

    @app.task(name=RUN_TASK, queue=QUEUE, pass_context=True,
              retry=procrastinate.RetryStrategy(max_attempts=8, wait=int(HEARTBEAT_S), exponential_wait=2))
    def run(context: procrastinate.JobContext, job_id: int) -> str:
        name = context.additional_context["name"]
        recover_interrupted(store)  # a row left running by a dead worker is queued again
        status = run_job(store, job_id, worker=name)
        if status == "running":
            raise StillOwned(f"job {job_id} is still held by another worker")
        log.info("job %s %s on %s", job_id, status, name)
        return status

    @app.periodic(cron=f"* * * * * */{max(1, int(STALE_S // 2))}", periodic_id="sweep")
    @app.task(name="slamdesk.sweep", queue=QUEUE, pass_context=True, queueing_lock="slamdesk-sweep")
    async def sweep(context: procrastinate.JobContext, timestamp: int) -> None:
        """Tasks of dead workers back to the queue; queued job rows without a task get one (a
        deferral lost between the row's commit and the queue)."""
        for job in await app.job_manager.get_stalled_jobs(seconds_since_heartbeat=STALE_S):
            log.warning("task %s of a dead worker: retried", job.id)
            await app.job_manager.retry_job(job)
        for job_id in await asyncio.to_thread(_queued, store):
            try:
                await app.tasks[RUN_TASK].configure(queueing_lock=_lock(job_id)).defer_async(job_id=job_id)
            except AlreadyEnqueued:
                pass

    return app


def _queued(store: Store) -> list[int]:
    with store.session() as s:
        return list(s.scalars(select(m.Job.id).where(m.Job.status == "queued").order_by(m.Job.id)))


def defer_queued(store: Store, app: procrastinate.App) -> list[int]:
    """A task for every queued job row (one at most each: the queueing lock); returns the job
    ids deferred now. What the API calls after it queues a job (the app opened)."""
    deferred = []
    for job_id in _queued(store):
        try:
            app.tasks[RUN_TASK].configure(queueing_lock=_lock(job_id)).defer(job_id=job_id)
            deferred.append(job_id)
        except AlreadyEnqueued:
            pass
    return deferred


def apply_schema(store: Store) -> None:
    """procrastinate's tables, once per database: under a lock, as workers start together."""
    import psycopg

    with psycopg.connect(_conninfo(store.url)) as c:
        c.execute("select pg_advisory_xact_lock(7305190)")
        row = c.execute("select to_regclass('procrastinate_jobs')").fetchone()
        if row is None or row[0] is None:
            c.execute(SchemaManager.get_schema())


class Dispatcher:
    """The API's side: defer tasks for queued jobs (the server runs no worker in cluster mode)."""

    def __init__(self, store: Store):
        self.store = store
        self.app = make_app(store)
        apply_schema(store)
        self.app.open()

    def wake(self) -> None:
        try:
            defer_queued(self.store, self.app)
        except Exception:  # the periodic sweep defers it then
            log.exception("deferring queued jobs")

    def close(self) -> None:
        self.app.close()


def run_cluster_worker(store: Store, name: str | None = None, wait: bool = True) -> None:
    """A worker of the cluster: takes slamdesk's tasks from the queue until stopped (SIGINT or
    SIGTERM); a worker killed mid-stage leaves its job to another, which resumes it."""
    apply_schema(store)
    app = make_app(store)
    name = name or f"{socket.gethostname()}:{os.getpid()}"
    with app.open():
        defer_queued(store, app)
    with Presence(store, name, "cluster"):
        app.run_worker(queues=[QUEUE], name=name, concurrency=1, wait=wait, listen_notify=True,
                       additional_context={"name": name}, update_heartbeat_interval=HEARTBEAT_S,
                       stalled_worker_timeout=STALE_S, delete_jobs="successful")
