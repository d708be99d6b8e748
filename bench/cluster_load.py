"""The cluster under load: a real PostgreSQL (tests/pgserver.py starts a private one on loopback),
`slamdesk serve --cluster` and `slamdesk worker --cluster` processes, each worker with a data folder
of its own (as on separate machines; the files go through the object store: an S3 server on
loopback, tests/s3server.py: SeaweedFS where scripts/seaweedfs.sh built it, moto otherwise; or
with --objects folder a shared folder).

    .venv/bin/python bench/cluster_load.py [--workers 3] [--jobs 12] [--readers 50] [--scans 330]
                                           [--scaling-jobs 12] [--objects s3|folder] [--json]

The load: --jobs recordings (each the first --scans scans of the Intel log, ../shared/data) are
queued through the API and run through every stage; one worker is killed with SIGKILL in the
middle of a slam stage; --readers threads make the dashboard's GETs (projects, recordings, jobs,
workers, a finished recording's loops, sub-maps, weak stretches and report), each about once a
second, while it works. Then: every job done exactly once (`lost`: not done; `duplicates`: a
stage committed twice, seen as a stage listed twice, an extra recording, or products that differ
from the others' on the same input), the killed worker's job finished on another, read latency.
Before it, the throughput: --scaling-jobs jobs on 1 worker, then on --workers workers, no readers,
no kill (jobs per minute; per core on this machine). Each worker runs one numba thread, so a
worker is one core's worth of work. All traffic is to 127.0.0.1; every wait has a deadline; the
processes and the database are removed at the end. The last line is one JSON object."""

from __future__ import annotations

import argparse
import bz2
import contextlib
import json
import os
import platform
import random
import re
import signal
import statistics
import sys
import tempfile
import threading
import time
from pathlib import Path

import httpx
from sqlalchemy import func, select

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "tests"))
from pgserver import cluster_worker, postgres_server, serve, stop, wait_alive  # noqa: E402
from s3server import s3_server  # noqa: E402

from slamdesk.store import Store  # noqa: E402
from slamdesk.store import models as m  # noqa: E402

INTEL = ROOT.parent / "shared" / "data" / "radish" / "intel.clf.bz2"
HEADERS = {"X-Requested-With": "slamdesk", "X-Slamdesk-User": "load"}
STALE_S = 6  # a killed worker is found dead after this long (the default is for real networks)
FINAL = ("done", "failed", "cancelled")


def intel_cut(scans: int) -> str:
    """The Intel log up to its `scans`-th laser line (odometry and all)."""
    out, n = [], 0
    with bz2.open(INTEL, "rt") as f:
        for line in f:
            out.append(line)
            n += line.startswith(("FLASER", "ROBOTLASER1"))
            if n >= scans:
                break
    return "".join(out)


class Cluster:
    """The API and its workers on one new database of the server, each with its own folder."""

    def __init__(self, pg, s3, tmp: Path, name: str, workers: int):
        self.tmp = tmp / name
        self.url = pg.new_database()
        objects = self.tmp / "objects"
        objects.mkdir(parents=True)
        where = s3.env(f"{tmp.name}-{name}") if s3 else {"SLAMDESK_OBJECTS": f"file://{objects}"}
        self.env = {"SLAMDESK_DATABASE_URL": self.url, **where, "SLAMDESK_STALE_S": str(STALE_S),
                    "NUMBA_NUM_THREADS": "1"}
        self.api_data = self.tmp / "api"
        (self.api_data / "incoming").mkdir(parents=True)
        self.server, self.base = serve(self.api_data, self.url, self.tmp / "api.log", "--cluster", self.env)
        self.workers = {f"w{k + 1}": cluster_worker(f"w{k + 1}", self.tmp / f"w{k + 1}", self.tmp / f"w{k + 1}.log",
                                                    self.env) for k in range(workers)}
        self.client = httpx.Client(base_url=self.base, headers=HEADERS, timeout=60)
        self.store = Store(self.api_data, url=self.url)
        wait_alive(self.base, self.workers)  # started (imports, numba's cache) before the clock starts
        self.project = self.client.post("/api/projects", json={"name": name}).json()["id"]

    def queue(self, text: str, n: int) -> list[int]:
        jobs = []
        for k in range(n):
            (self.api_data / "incoming" / f"cut-{k:02d}.clf").write_text(text)
            r = self.client.post(f"/api/projects/{self.project}/recordings/import", json={"path": f"incoming/cut-{k:02d}.clf"})
            r.raise_for_status()
            jobs.append(r.json()["id"])
        return jobs

    def rows(self, jobs: list[int]) -> list[m.Job]:
        with self.store.session() as s:
            return list(s.scalars(select(m.Job).where(m.Job.id.in_(jobs)).order_by(m.Job.id)))

    def wait(self, jobs: list[int], timeout: float) -> list[m.Job]:
        deadline = time.time() + timeout
        while True:
            rows = self.rows(jobs)
            if all(j.status in FINAL for j in rows) or time.time() > deadline:
                return rows
            time.sleep(0.25)

    def logs(self) -> str:
        return "\n".join(f"--- {p.name}\n{p.read_text()[-1500:]}" for p in sorted(self.tmp.glob("*.log")))

    def close(self) -> None:
        self.client.close()
        stop(*self.workers.values(), self.server)
        self.store.close()


def products(store: Store, rows: list[m.Job]) -> dict[int, tuple]:
    """What each job's recording holds: nodes, sub-maps, edges, loop candidates, clouds."""
    out = {}
    with store.session() as s:
        for j in rows:
            rid = j.recording_id
            out[j.id] = tuple(s.scalar(select(func.count()).select_from(t).where(t.recording_id == rid))
                              for t in (m.Node, m.Submap, m.Edge, m.LoopCandidate, m.Cloud))
    return out


def duplicates(store: Store, project: int, rows: list[m.Job]) -> int:
    """Stages committed twice: a stage listed twice in a job, a recording no job owns (an import
    committed twice), or a job whose products differ from the most common (all share one input)."""
    dup = sum(len(j.finished_stages) - len(set(j.finished_stages)) for j in rows)
    with store.session() as s:
        recordings = s.scalar(select(func.count()).select_from(m.Recording).where(m.Recording.project_id == project))
    dup += recordings - len({j.recording_id for j in rows if j.recording_id})
    done = [j for j in rows if j.status == "done"]
    got = products(store, done)
    if got:
        common = statistics.mode(got.values())
        dup += sum(v != common for v in got.values())
    return dup


def throughput(pg, s3, tmp: Path, text: str, workers: int, n: int) -> float:
    """Jobs per minute of `workers` workers on n queued jobs, from the queueing to the last done."""
    c = Cluster(pg, s3, tmp, f"scaling-{workers}", workers)
    try:
        t0 = time.perf_counter()
        jobs = c.queue(text, n)
        rows = c.wait(jobs, 120 + 120 * n / workers)
        wall = time.perf_counter() - t0
        if [j.status for j in rows] != ["done"] * n:
            raise RuntimeError(f"{workers} worker(s): {[(j.status, j.message) for j in rows]}\n{c.logs()}")
        return 60 * n / wall
    finally:
        c.close()


class Readers:
    """Dashboard-like readers, each a thread with its own connection, a GET about once a second."""

    def __init__(self, base: str, project: int, n: int):
        self.base, self.project, self.n = base, project, n
        self.latencies: list[float] = []
        self.by_path: dict[str, list[float]] = {}
        self.errors: list[str] = []
        self.recordings: list[int] = []  # what the recordings list showed: the dashboard opens those
        self.done: list[int] = []  # the recordings of finished jobs: their report can be asked for
        self._stop = threading.Event()
        self._lock = threading.Lock()
        self.threads = [threading.Thread(target=self._read, args=(k,), daemon=True) for k in range(n)]

    def _paths(self, rng: random.Random) -> str:
        paths = [f"/api/projects/{self.project}/recordings", "/api/jobs?limit=50", "/api/workers", "/api/projects"]
        if self.recordings:
            rid = rng.choice(self.recordings)
            paths += [f"/api/recordings/{rid}/{p}" for p in ("loops", "submaps", "weak-stretches")]
        if self.done:
            paths.append(f"/api/recordings/{rng.choice(self.done)}/report")
        return rng.choice(paths)

    def _read(self, k: int) -> None:
        rng = random.Random(k)
        with httpx.Client(base_url=self.base, headers=HEADERS, timeout=30) as c:
            while not self._stop.wait(rng.uniform(0.5, 1.5)):
                path = self._paths(rng)
                t0 = time.perf_counter()
                try:
                    r = c.get(path)
                    ok = r.status_code == 200
                except httpx.HTTPError as e:
                    ok, r = False, e
                dt = time.perf_counter() - t0
                with self._lock:
                    self.latencies.append(dt)
                    self.by_path.setdefault(re.sub(r"/\d+", "/N", path.split("?")[0]), []).append(dt)
                    if not ok:
                        self.errors.append(f"{path}: {getattr(r, 'status_code', r)}")
                if ok and path.endswith("/recordings"):
                    self.recordings = [x["id"] for x in r.json()]
                if ok and path.startswith("/api/jobs"):
                    self.done = [j["recording_id"] for j in r.json() if j["status"] == "done" and j["recording_id"]]

    def start(self) -> None:
        for t in self.threads:
            t.start()

    def stop(self) -> None:
        self._stop.set()
        for t in self.threads:
            t.join(35)


def load(pg, s3, tmp: Path, text: str, workers: int, n: int, readers: int) -> dict:
    c = Cluster(pg, s3, tmp, "load", workers)
    reads = Readers(c.base, c.project, readers)
    try:
        reads.start()
        t0 = time.perf_counter()
        jobs = c.queue(text, n)
        victim, killed_job, deadline = None, None, time.time() + 300
        while victim is None and time.time() < deadline:
            for j in c.rows(jobs):
                # in the middle of the stage: it has reported progress and is not saving yet
                if j.status == "running" and j.stage == "slam" and 0.1 <= j.fraction < 0.9 and j.worker in c.workers:
                    victim, killed_job = j.worker, j.id
                    break
            time.sleep(0.02)
        if victim is None:
            raise RuntimeError(f"no job reached the middle of a slam stage\n{c.logs()}")
        c.workers[victim].send_signal(signal.SIGKILL)
        c.workers[victim].wait()
        at_kill = next(j for j in c.rows([killed_job]))
        killed_in = f"{at_kill.stage} ({100 * at_kill.fraction:.0f}%)"
        print(f"killed {victim} during job {killed_job}'s {killed_in} stage", flush=True)
        rows = c.wait(jobs, 120 + 120 * n / max(1, workers - 1))
        wall = time.perf_counter() - t0
        reads.stop()
        dup = duplicates(c.store, c.project, rows)
    finally:
        reads.stop()
        c.close()
    killed = next(j for j in rows if j.id == killed_job)
    lat = sorted(reads.latencies)
    return {
        "queued": n, "done": sum(j.status == "done" for j in rows), "lost": sum(j.status != "done" for j in rows),
        "duplicates": dup,
        "killed_job_finished": killed.status == "done" and killed.worker != victim and killed.attempts >= 2,
        "killed_in_stage": killed_in, "killed_job_attempts": killed.attempts, "reads": len(lat), "read_errors": len(reads.errors),
        "read_p50_ms": round(1000 * lat[len(lat) // 2], 1) if lat else None,
        "read_p95_ms": round(1000 * lat[int(0.95 * (len(lat) - 1))], 1) if lat else None,
        "read_max_ms": round(1000 * lat[-1], 1) if lat else None,
        "read_p95_ms_by_path": {p: round(1000 * sorted(v)[int(0.95 * (len(v) - 1))], 1)
                                for p, v in sorted(reads.by_path.items())},
        "jobs_per_min_under_load": round(60 * n / wall, 2), "load_wall_s": round(wall, 1),
        "failures": [(j.id, j.status, j.message) for j in rows if j.status != "done"],
        "read_error_samples": reads.errors[:5],
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--workers", type=int, default=3)
    ap.add_argument("--jobs", type=int, default=12)
    ap.add_argument("--readers", type=int, default=50)
    ap.add_argument("--scans", type=int, default=330)
    ap.add_argument("--scaling-jobs", type=int, default=12, help="0: no throughput runs")
    ap.add_argument("--objects", choices=("s3", "folder"), default="s3")
    ap.add_argument("--json", action="store_true", help="(the last line is the JSON object in any case)")
    args = ap.parse_args()
    if args.workers < 2:
        ap.error("--workers: at least 2 (one is killed)")
    cores = len(os.sched_getaffinity(0))
    print(f"machine: {platform.machine()}, {platform.platform()}, python {platform.python_version()}, {cores} cores",
          flush=True)
    t_all = time.perf_counter()
    text = intel_cut(args.scans)
    result: dict = {"engine": "procrastinate (PostgreSQL)", "workers": args.workers, "cores": cores}
    with contextlib.ExitStack() as stack:
        tmp = stack.enter_context(tempfile.TemporaryDirectory(prefix="slamdesk-load-"))
        pg = stack.enter_context(postgres_server())
        s3 = stack.enter_context(s3_server()) if args.objects == "s3" else None
        result["objects"] = s3.kind if s3 else "shared folder"
        if args.scaling_jobs:
            per_min = {}
            for w in (1, args.workers):
                per_min[str(w)] = round(throughput(pg, s3, Path(tmp), text, w, args.scaling_jobs), 2)
                print(f"{w} worker(s): {per_min[str(w)]} jobs/min on {args.scaling_jobs} jobs", flush=True)
            result["jobs_per_min"] = per_min
            result["speedup"] = round(per_min[str(args.workers)] / per_min["1"], 2)
            # a worker is one core's work: what the machine gives per core it has busy
            result["jobs_per_min_per_core"] = round(per_min[str(args.workers)] / min(cores, args.workers), 2)
        result.update(load(pg, s3, Path(tmp), text, args.workers, args.jobs, args.readers))
    result["wall_s"] = round(time.perf_counter() - t_all, 1)
    print(json.dumps(result))


if __name__ == "__main__":
    main()
