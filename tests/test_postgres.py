"""The store on a real PostgreSQL server, the cluster's database (tests/pgserver.py starts a
private one): the migrations give the models' schema; the processed office loop copied from
SQLite by `slamdesk db copy` answers the API as before; two reviewers deciding one candidate at
the same moment through a real server get one 200 and one 409; queued jobs taken by two worker
processes at once each run exactly once."""

from __future__ import annotations

import os
import subprocess
import sys
import threading
import time
from pathlib import Path

import httpx
import pytest
from alembic.autogenerate import compare_metadata
from alembic.migration import MigrationContext
from sqlalchemy import func, select

from apitools import BROWSER_HEADERS, api_client
from pgserver import cluster_worker, postgres_server, serve, stop, wait_alive
from slamdesk.jobs import create_job
from slamdesk.store import Store
from slamdesk.store import models as m

ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def pg():
    with postgres_server() as server:
        yield server


def _cli(*args: str, env: dict | None = None) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "slamdesk.cli", *args], capture_output=True, text=True, cwd=ROOT,
                          env={**os.environ, **(env or {})})


@pytest.fixture
def pg_office(pg, office_data):
    """The processed office loop's database copied into a new PostgreSQL database; the files
    stay in the data folder."""
    url = pg.new_database()
    r = _cli("db", "copy", "--data", str(office_data), "--to", url)
    assert r.returncode == 0, r.stderr
    assert "copied" in r.stdout and url.split("@")[0].split(":")[-1] not in r.stdout + r.stderr  # no password shown
    store = Store(office_data, url=url)
    yield store
    store.close()


@pytest.fixture(scope="module")
def office_head(tmp_path_factory) -> Path:
    """The office loop's first 20 s (seed 1): a survey with both LiDARs and panoramas, every stage
    of the pipeline, in a quarter of the whole loop's time (no loop closes in it)."""
    out = tmp_path_factory.mktemp("office-head") / "office-loop"
    r = _cli("simulate", "builtin:office-loop", "--seed", "1", "--duration", "20", "--out", str(out))
    assert r.returncode == 0, r.stderr
    return out


def test_the_migrations_on_postgresql_give_the_models_schema(pg, tmp_path):
    store = Store(tmp_path, url=pg.new_database())
    assert store.engine.url.get_backend_name() == "postgresql"
    with store.engine.connect() as conn:
        assert compare_metadata(MigrationContext.configure(conn), m.Base.metadata) == []
    store.close()


def test_the_office_loop_copied_into_postgresql_answers_as_before(pg_office, office_data):
    sqlite = Store(office_data)
    answers = []
    for store in (sqlite, pg_office):
        with api_client(store, worker=False) as c:
            rid = c.get(f"/api/projects/{c.get('/api/projects').json()[0]['id']}/recordings").json()[0]["id"]
            got = {path: c.get(f"/api/recordings/{rid}/{path}").json()
                   for path in ("loops", "landmarks", "submaps", "targets", "spans", "weak-stretches", "graph")}
            got["report"] = c.get(f"/api/recordings/{rid}/report").json()
            got["report"].pop("created_at")  # when the report was made: now, for each
            got["map"] = c.get(f"/api/recordings/{rid}/map.png").content
            answers.append(got)
    assert answers[0]["loops"] and answers[0]["submaps"] and answers[0]["graph"]["nodes"]
    for key in answers[0]:
        assert answers[1][key] == answers[0][key], key
    # a new row gets a new id: the sequences were moved past the copied ones
    with pg_office.session() as s:
        before = s.scalar(select(m.Project.id).order_by(m.Project.id.desc()))
        s.add(m.Project(name="second site"))
        s.flush()
        assert s.scalar(select(m.Project.id).where(m.Project.name == "second site")) > before
    # a second copy into the same database is refused and changes nothing
    r = _cli("db", "copy", "--data", str(office_data), "--to", pg_office.url)
    assert r.returncode != 0 and "already holds rows" in r.stderr
    with pg_office.session() as s:
        assert s.scalar(select(m.Project.id).where(m.Project.name == "second site")) is not None
        assert len(s.scalars(select(m.Project)).all()) == 2
    sqlite.close()


def _serve(data: Path, url: str, tmp_path: Path, mode: str = "--no-worker", env: dict | None = None):
    return serve(data, url, tmp_path / "server.log", mode, env)


def test_reviewers_deciding_one_candidate_at_once_on_postgresql(pg_office, office_data, tmp_path):
    """Eight reviewers send their decision on the same candidate at the same moment, each having
    seen it pending: one decision is kept, the seven others are told who decided first (409)."""
    with pg_office.session() as s:
        cand = s.scalars(select(m.LoopCandidate).where(m.LoopCandidate.status == "pending")).first()
        if cand is None:
            cand = s.scalars(select(m.LoopCandidate)).first()
            cand.status = "pending"
        cand_id = cand.id
    proc, base = _serve(office_data, pg_office.url, tmp_path)
    try:
        barrier = threading.Barrier(8)
        answers: dict[str, httpx.Response] = {}

        def decide(k: int) -> None:
            name = f"reviewer-{k}"
            body = {"decision": "approve"} if k % 2 else {"decision": "reject", "reason": f"{name}: walls doubled"}
            with httpx.Client(base_url=base, headers={**BROWSER_HEADERS, "X-Slamdesk-User": name}, timeout=30) as c:
                barrier.wait()
                answers[name] = c.post(f"/api/loops/{cand_id}/decision", json={**body, "expected_status": "pending"})

        threads = [threading.Thread(target=decide, args=(k,)) for k in range(8)]
        for t in threads:
            t.start()
        for t in threads:
            t.join(60)
    finally:
        proc.terminate()
        proc.wait(10)
    codes = sorted(r.status_code for r in answers.values())
    assert codes == [200] + [409] * 7, {n: (r.status_code, r.text) for n, r in answers.items()}
    winner = next(n for n, r in answers.items() if r.status_code == 200)
    assert all(winner in r.json()["detail"] for r in answers.values() if r.status_code == 409)
    with pg_office.session() as s:
        cand = s.get(m.LoopCandidate, cand_id)
        assert cand.decided_by == winner and cand.status == ("accepted" if int(winner[-1]) % 2 else "rejected")
        decisions = s.scalars(select(m.Event).where(m.Event.entity == "loop_candidate", m.Event.entity_id == cand_id,
                                                    m.Event.action.in_(("approve", "reject")))).all()
        assert [e.actor for e in decisions] == [winner]


def test_two_worker_processes_on_postgresql_run_each_job_once(pg, tmp_path, intel_head):
    url = pg.new_database()
    data = tmp_path / "data"
    store = Store(data, url=url)
    with store.session() as s:
        project = m.Project(name="site")
        s.add(project)
        s.flush()
        pid = project.id
    jobs = [create_job(store, pid, input_path=str(intel_head), stages_=["import", "slam"]) for _ in range(3)]
    env = {"SLAMDESK_DATABASE_URL": url}
    workers = [subprocess.Popen([sys.executable, "-m", "slamdesk.cli", "worker", "--once", "--data", str(data)],
                                stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, cwd=ROOT,
                                env={**os.environ, **env}) for _ in range(2)]
    outs = [w.communicate(timeout=300)[0] for w in workers]
    assert all(w.returncode == 0 for w in workers), outs
    with store.session() as s:
        rows = s.scalars(select(m.Job).where(m.Job.id.in_(jobs))).all()
        assert [(j.status, j.attempts, j.finished_stages) for j in rows] == [("done", 1, ["import", "slam"])] * 3
        assert len({j.recording_id for j in rows}) == 3
        for j in rows:
            assert s.scalar(select(m.Node.id).where(m.Node.recording_id == j.recording_id).limit(1)) is not None
    # each ran in one of the two: the workers' own counts add up to the jobs
    assert sum(int(o.strip().splitlines()[-1].split()[1]) for o in outs) == 3
    store.close()


def test_a_cluster_worker_killed_mid_stage_leaves_its_job_to_another(pg, tmp_path, intel_head):
    """The cluster: `slamdesk serve --cluster` hands the jobs it queues to two `slamdesk worker
    --cluster` processes through procrastinate on PostgreSQL. One is killed (SIGKILL) in the middle
    of a slam stage: its job is resumed by the other after the stage it had finished, and both
    jobs end with the same products, each stage committed once."""
    url = pg.new_database()
    data = tmp_path / "data"
    store = Store(data, url=url)
    (data / "incoming").mkdir(exist_ok=True)
    (data / "incoming" / "head.clf").write_text(intel_head.read_text())
    env = {**os.environ, "SLAMDESK_DATABASE_URL": url, "SLAMDESK_STALE_S": "6"}
    server, base = _serve(data, url, tmp_path, "--cluster", env)
    workers: dict[str, subprocess.Popen] = {}
    try:
        for name in ("w1", "w2"):
            workers[name] = cluster_worker(name, data, tmp_path / f"{name}.log", env)
        wait_alive(base, workers)  # both can take the first job
        with httpx.Client(base_url=base, headers=BROWSER_HEADERS, timeout=30) as c:
            pid = c.post("/api/projects", json={"name": "site"}).json()["id"]
            jobs = [c.post(f"/api/projects/{pid}/recordings/import", json={"path": "incoming/head.clf"}).json()["id"]
                    for _ in range(2)]
        # the first job's slam stage, running on one of the two: kill that worker
        victim, deadline = None, time.time() + 120
        while victim is None:
            assert time.time() < deadline, "no job reached its slam stage"
            with store.session() as s:
                for j in s.scalars(select(m.Job).where(m.Job.id.in_(jobs))):
                    if j.status == "running" and j.stage == "slam" and j.worker in workers:
                        victim, killed_job = j.worker, j.id
            time.sleep(0.05)
        with httpx.Client(base_url=base, headers=BROWSER_HEADERS, timeout=30) as c:
            seen = {w["name"]: w for w in c.get("/api/workers").json()}
        assert {"w1", "w2"} <= set(seen) and all(seen[n]["alive"] and seen[n]["kind"] == "cluster" for n in workers)
        assert seen[victim]["job_id"] == killed_job and seen[victim]["stage"] == "slam"
        workers[victim].kill()
        workers[victim].wait()
        deadline = time.time() + 240
        while True:
            with store.session() as s:
                rows = s.scalars(select(m.Job).where(m.Job.id.in_(jobs)).order_by(m.Job.id)).all()
            if all(j.status in ("done", "failed", "cancelled") for j in rows) or time.time() > deadline:
                break
            time.sleep(0.5)
        # the health page: the killed worker is listed as not heard from, the other as alive
        with httpx.Client(base_url=base, headers=BROWSER_HEADERS, timeout=30) as c:
            seen = {w["name"]: w for w in c.get("/api/workers").json()}
        assert not seen[victim]["alive"] and seen[next(n for n in workers if n != victim)]["alive"], seen
    finally:
        stop(*workers.values(), server)
    logs = {n: (tmp_path / f"{n}.log").read_text()[-2000:] for n in workers}
    assert [j.status for j in rows] == ["done", "done"], (rows[0].message, rows[1].message, logs)
    killed = next(j for j in rows if j.id == killed_job)
    other = next(n for n in workers if n != victim)
    assert killed.worker == other and killed.attempts == 2, logs
    for j in rows:
        assert j.finished_stages == ["import", "slam", "loops", "optimise", "cloud"]
    with store.session() as s:
        counts = [(s.scalar(select(func.count()).select_from(m.Node).where(m.Node.recording_id == j.recording_id)),
                   s.scalar(select(func.count()).select_from(m.Submap).where(m.Submap.recording_id == j.recording_id)),
                   s.scalar(select(func.count()).select_from(m.Edge).where(m.Edge.recording_id == j.recording_id)))
                  for j in rows]
        resumed = s.scalars(select(m.Event).where(m.Event.entity == "job", m.Event.entity_id == killed_job)).all()
    assert counts[0] == counts[1] and counts[0][0] > 10, counts  # the resumed job's products are whole, not doubled
    assert len(rows[0].recording_id and {rows[0].recording_id, rows[1].recording_id}) == 2
    assert [e.action for e in resumed].count("done") == 1
    store.close()


def test_cancel_reaches_a_stage_running_on_a_cluster_worker(pg, tmp_path, intel_head):
    """A cancel asked through the API stops the stage a cluster worker (another process, as if
    on another machine, started from its config file alone) is running, at its next progress report."""
    url = pg.new_database()
    data = tmp_path / "data"
    store = Store(data, url=url)
    # the worker as a deployment starts it: everything from its config file, nothing in its environment
    (tmp_path / "far.toml").write_text(f'[worker]\nname = "far"\ndata = "{tmp_path / "far"}"\n'
                                       f'database_url = "{url}"\nstale_s = 6\n')
    env = {k: v for k, v in os.environ.items() if not k.startswith("SLAMDESK_")}
    worker = subprocess.Popen([sys.executable, "-m", "slamdesk.cli", "worker", "--cluster", "--config",
                               str(tmp_path / "far.toml")], stdout=open(tmp_path / "far.log", "w"),
                              stderr=subprocess.STDOUT, cwd=ROOT, env=env)
    try:
        with store.session() as s:
            project = m.Project(name="site")
            s.add(project)
            s.flush()
            pid = project.id
        job_id = create_job(store, pid, input_path=str(intel_head), stages_=["import", "slam"])
        with api_client(store, worker=False, cluster=True) as c:  # the API's side defers the task
            c.app.state.wake_worker()
            deadline = time.time() + 120
            while c.get(f"/api/jobs/{job_id}").json()["stage"] != "slam":
                assert time.time() < deadline, (tmp_path / "far.log").read_text()[-2000:]
                time.sleep(0.05)
            assert c.post(f"/api/jobs/{job_id}/cancel").json()["status"] == "running"
            while (job := c.get(f"/api/jobs/{job_id}").json())["status"] == "running":
                assert time.time() < deadline + 60
                time.sleep(0.1)
    finally:
        stop(worker)
    assert job["status"] == "cancelled" and job["finished_stages"] == ["import"], job
    with store.session() as s:  # the slam stage it stopped wrote nothing
        assert s.get(m.Job, job_id).worker == "far"
        rec = s.get(m.Job, job_id).recording_id
        assert s.scalar(select(func.count()).select_from(m.Node).where(m.Node.recording_id == rec)) == 0
    store.close()


def test_workers_with_their_own_data_folders_share_the_files_through_the_object_store(pg, s3, tmp_path, office_head):
    """The API and two cluster workers each keep a data folder of their own, as on three machines;
    the files go through the object store (SLAMDESK_OBJECTS; here an S3 server on loopback). The
    office loop imported through the API is mapped on a worker that had none of it, and its cloud
    downloads from the API, which never had it either. (The shared-folder store, file://, goes
    through the same calls: tests/test_store.py.)"""
    import shutil

    from plyfile import PlyData

    url = pg.new_database()
    prefix = f"cluster-{tmp_path.name}"
    api_data, worker_data = tmp_path / "api", {n: tmp_path / n for n in ("w1", "w2")}
    shutil.copytree(office_head, api_data / "incoming" / "office-loop")
    env = {**os.environ, "SLAMDESK_DATABASE_URL": url, **s3.env(prefix), "SLAMDESK_STALE_S": "6"}
    server, base = _serve(api_data, url, tmp_path, "--cluster", env)
    workers = [cluster_worker(n, d, tmp_path / f"{n}.log", env) for n, d in worker_data.items()]
    try:
        with httpx.Client(base_url=base, headers=BROWSER_HEADERS, timeout=120) as c:
            pid = c.post("/api/projects", json={"name": "site"}).json()["id"]
            job_id = c.post(f"/api/projects/{pid}/recordings/import", json={"path": "incoming/office-loop"}).json()["id"]
            deadline = time.time() + 400
            while (job := c.get(f"/api/jobs/{job_id}").json())["status"] not in ("done", "failed", "cancelled"):
                assert time.time() < deadline, job
                time.sleep(0.5)
            assert job["status"] == "done", (job, {n: (tmp_path / f"{n}.log").read_text()[-2000:] for n in worker_data})
            rid = job["recording_id"]
            folder = c.get(f"/api/recordings/{rid}").json()
            assert not (api_data / "recordings").exists()  # the API machine has not needed the scans yet
            r = c.get(f"/api/recordings/{rid}/exports/cloud.ply")
            assert r.status_code == 200, r.text
            summary = c.get(f"/api/recordings/{rid}/cloud").json()
    finally:
        stop(*workers, server)
    (tmp_path / "cloud.ply").write_bytes(r.content)
    ply = PlyData.read(str(tmp_path / "cloud.ply"))
    assert ply["vertex"].count == summary["num_points"] > 500_000  # 20 s of the vertical LiDAR's 1,081 beams
    with Store(api_data, url=url).session() as s:
        job_row = s.get(m.Job, job_id)
        rec = s.get(m.Recording, rid)
        cloud = s.scalars(select(m.Cloud).where(m.Cloud.recording_id == rid)).one()
    ran_on = worker_data[job_row.worker]
    assert (ran_on / rec.folder / "recording.json").is_file()  # fetched its input, wrote the folder
    fs, bucket = s3.filesystem(), f"slamdesk/{prefix}"
    for rel in (f"{rec.folder}/recording.json", f"{rec.folder}.whole", cloud.path, f"{cloud.path}.whole"):
        assert fs.exists(f"{bucket}/{rel}"), rel
    assert not (api_data / rec.folder).exists() and folder["id"] == rid
