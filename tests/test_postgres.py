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
import urllib.request
from pathlib import Path

import httpx
import pytest
from alembic.autogenerate import compare_metadata
from alembic.migration import MigrationContext
from sqlalchemy import select

from apitools import BROWSER_HEADERS, api_client
from pgserver import _free_port, postgres_server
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


def _serve(data: Path, url: str, tmp_path: Path):
    port = _free_port()
    log = open(tmp_path / "server.log", "w")
    proc = subprocess.Popen([sys.executable, "-m", "slamdesk.cli", "serve", "--data", str(data), "--port", str(port),
                             "--no-viewer", "--no-worker"], stdout=log, stderr=subprocess.STDOUT, cwd=ROOT,
                            env={**os.environ, "SLAMDESK_DATABASE_URL": url})
    base = f"http://127.0.0.1:{port}"
    deadline = time.time() + 60
    while True:
        try:
            urllib.request.urlopen(base + "/api/health", timeout=1)
            return proc, base
        except OSError:
            if proc.poll() is not None or time.time() > deadline:
                proc.kill()
                raise RuntimeError((tmp_path / "server.log").read_text())
            time.sleep(0.2)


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
