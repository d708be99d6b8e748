"""Security and data safety: one regression test per hole found (issue 17's table), each trying
the attack against the real app and checking it is refused, or that the write is kept."""

from __future__ import annotations

import io
import json
import shutil
import sqlite3
import threading
import zipfile
from datetime import datetime, timezone
from pathlib import Path

import cv2
import numpy as np
import pytest
from sqlalchemy import select

from apitools import BROWSER_HEADERS, api_client, wait_job
from slamdesk.errors import InputError
from slamdesk.jobs import create_job, run_job
from slamdesk.jobs.context import JobLost, StageContext, fence
from slamdesk.jobs.pipeline import claim
from slamdesk.recording import Camera, CameraModel, Recording, ScanStream, read_recording
from slamdesk.recording.folder import read_recording_folder, write_recording_folder
from slamdesk.store import Store
from slamdesk.store import models as m
from slamdesk.store import users
from slamdesk.store.db import make_engine, migrate


def _tiny_recording(tmp_path: Path, n_images: int = 2) -> Recording:
    rng = np.random.default_rng(0)
    paths = []
    for k in range(n_images):
        p = tmp_path / f"img{k}.png"
        cv2.imwrite(str(p), rng.integers(0, 255, (8, 16, 3), dtype=np.uint8))
        paths.append(p)
    h = ScanStream(np.arange(20) * 0.1 + 100.0, rng.uniform(1, 5, (20, 90)).astype(np.float32), -np.pi / 2,
                   np.pi / 90, 0.1, 30.0, np.eye(4), "laser")
    return Recording(name="tiny", horizontal=h,
                     cameras=[Camera("pano", CameraModel("equirectangular", 16, 8), np.array([100.0, 101.0]), paths,
                                     np.eye(4))])


@pytest.fixture
def store(tmp_path):
    s = Store(tmp_path / "data")
    yield s
    s.close()


@pytest.fixture
def client(store):
    with api_client(store, worker=False) as c:
        yield c


def _store_project(store) -> int:
    with store.session() as s:
        p = m.Project(name="p")
        s.add(p)
        s.flush()
        return p.id


def _project(client) -> int:
    return client.post("/api/projects", json={"name": "p"}).json()["id"]


# -- 1, 2: paths from data files ------------------------------------------------------------------

@pytest.mark.parametrize("entry", ["/etc/passwd", "../../../../../../etc/passwd", "../../recording.json"])
def test_1_index_csv_naming_a_file_outside_the_folder_is_refused(tmp_path, entry):
    folder = write_recording_folder(_tiny_recording(tmp_path), tmp_path / "rec")
    index = folder / "cameras" / "pano" / "index.csv"
    index.write_text(f"timestamp,file\n100.0,img0.png\n101.0,{entry}\n")
    with pytest.raises(InputError) as e:
        read_recording_folder(folder)
    assert e.value.path == str(index) and e.value.line == 3 and entry in e.value.problem


def test_1_an_image_link_to_a_file_elsewhere_is_refused(tmp_path):
    folder = write_recording_folder(_tiny_recording(tmp_path), tmp_path / "rec")
    secret = tmp_path / "secret.txt"
    secret.write_text("password")
    img = folder / "cameras" / "pano" / "img1.png"
    img.unlink()
    img.symlink_to(secret)
    with pytest.raises(InputError, match="leads outside"):
        read_recording_folder(folder)


def test_1_scan_files_linked_elsewhere_are_refused_by_every_reader(tmp_path):
    """The readers that take a stream a window at a time or only some of its scans (the cloud,
    loops, optimise and render stages') refuse a scan file that links out of the folder, and an
    image index naming a file outside it, as the whole reader does."""
    from dataclasses import replace

    from slamdesk.recording.folder import read_cloud_source, read_scan_windows

    rec = _tiny_recording(tmp_path)
    folder = write_recording_folder(replace(rec, vertical=rec.horizontal), tmp_path / "rec")
    secret = tmp_path / "secret.npz"
    for name in ("horizontal", "vertical"):
        (folder / f"{name}.npz").rename(secret)
        (folder / f"{name}.npz").symlink_to(secret)
        readers = [lambda: read_scan_windows(folder, name)]
        readers += [lambda: read_recording_folder(folder, held_scans=np.array([0, 3]))] if name == "horizontal" \
            else [lambda: read_cloud_source(folder)]
        for read in readers:
            with pytest.raises(InputError, match="leads outside"):
                read()
        (folder / f"{name}.npz").unlink()
        secret.rename(folder / f"{name}.npz")
    index = folder / "cameras" / "pano" / "index.csv"
    index.write_text("timestamp,file\n100.0,img0.png\n101.0,../../secret.txt\n")
    with pytest.raises(InputError) as e:
        read_cloud_source(folder)
    assert e.value.path == str(index) and e.value.line == 3


def test_1_a_recording_naming_etc_passwd_never_reaches_the_image_endpoint(client, store, tmp_path):
    folder = write_recording_folder(_tiny_recording(tmp_path), store.path("incoming/rec"))
    (folder / "cameras" / "pano" / "index.csv").write_text("timestamp,file\n100.0,/etc/passwd\n101.0,img1.png\n")
    r = client.post(f"/api/projects/{_project(client)}/recordings/import",
                    json={"path": "incoming/rec", "process": False})
    assert r.status_code == 202
    assert run_job(store, r.json()["id"]) == "failed"
    job = client.get(f"/api/jobs/{r.json()['id']}").json()
    assert "index.csv, line 2" in job["error"] and "absolute" in job["error"]
    assert not list(store.data_dir.rglob("passwd"))  # nothing was copied in


@pytest.mark.parametrize("name", ["../../../escape", "..", "a/b", ".hidden", ""])
def test_2_camera_names_that_are_paths_are_refused_on_read_and_write(tmp_path, name):
    rec = _tiny_recording(tmp_path)
    rec.cameras[0].name = name
    with pytest.raises(InputError, match="camera name"):
        write_recording_folder(rec, tmp_path / "out")
    assert not (tmp_path / "escape").exists() and not (tmp_path / "out").exists()
    rec.cameras[0].name = "pano"
    folder = write_recording_folder(rec, tmp_path / "ok")
    meta = json.loads((folder / "recording.json").read_text())
    meta["cameras"][0]["name"] = name
    (folder / "recording.json").write_text(json.dumps(meta))
    with pytest.raises(InputError, match="is not a usable name"):
        read_recording_folder(folder)


def test_2_a_recording_name_that_is_a_path_stays_inside_the_data_folder(client, store, tmp_path):
    folder = write_recording_folder(_tiny_recording(tmp_path), store.path("incoming/rec"))
    meta = json.loads((folder / "recording.json").read_text())
    meta["name"] = "../../../../../tmp/slamdesk-escape"
    (folder / "recording.json").write_text(json.dumps(meta))
    job = client.post(f"/api/projects/{_project(client)}/recordings/import",
                      json={"path": "incoming/rec", "process": False}).json()
    assert run_job(store, job["id"]) == "done"
    rec = client.get(f"/api/jobs/{job['id']}").json()["recording_id"]
    with store.session() as s:
        row = s.get(m.Recording, rec)
        assert (store.data_dir / row.folder).resolve().is_relative_to(store.data_dir / "recordings")


@pytest.mark.parametrize("options", [{"image_dir": "/tmp/x"}, {"unknown": 1}, {"laser": "../x"}])
def test_2_reader_options_from_the_api_are_an_allow_list(client, store, options):
    (store.path("incoming") / "log.clf").write_text("ODOM 0 0 0 0 0 0 1.0 h 1.0\n")
    r = client.post(f"/api/projects/{_project(client)}/recordings/import",
                    json={"path": "incoming/log.clf", "options": options})
    assert r.status_code == 422
    assert client.get("/api/jobs").json() == []


def test_2_unknown_reader_option_is_an_input_error(intel_head):
    with pytest.raises(InputError, match="takes no option 'image_dir'"):
        read_recording(intel_head, image_dir="/tmp")


# -- 3: users and roles ---------------------------------------------------------------------------

def _with_users(store):
    with store.session() as s:
        tokens = {role: users.create_user(s, f"{role}1", role, "correct horse")[1]
                  for role in ("viewer", "reviewer", "admin")}
    return tokens


def test_3_with_users_every_route_needs_a_sign_in_and_the_right_role(client, store):
    tokens = _with_users(store)
    mutations, reads = [], []
    for path, ops in client.get("/openapi.json").json()["paths"].items():
        if not path.startswith("/api/") or path in ("/api/health", "/api/auth/login", "/api/auth/logout"):
            continue
        url = path.replace("{name}", "nobody").replace("{side}", "a")
        for key in ("project_id", "recording_id", "job_id", "candidate_id", "landmark_id", "target_id", "span_id",
                    "stretch_id", "index"):
            url = url.replace("{" + key + "}", "1")
        for meth in ops:
            (reads if meth == "get" else mutations).append((meth.upper(), url))
    assert len(mutations) > 20 and len(reads) > 20
    for meth, url in mutations + reads:
        r = client.request(meth, url, json={})
        assert r.status_code == 401, (meth, url, r.status_code)
        assert client.request(meth, url, json={}, headers={"Authorization": "Bearer sdk_wrong"}).status_code == 401
    viewer = {"Authorization": f"Bearer {tokens['viewer']}"}
    for meth, url in mutations:
        r = client.request(meth, url, json={}, headers=viewer)
        assert r.status_code == 403, (meth, url, r.status_code, r.text)
    for meth, url in reads:
        assert client.request(meth, url, headers=viewer).status_code != 401


def test_3_roles_decide_who_may_do_what_and_events_name_the_user(client, store):
    tokens = _with_users(store)
    as_ = {role: {"Authorization": f"Bearer {t}"} for role, t in tokens.items()}
    assert client.post("/api/projects", json={"name": "p"}, headers=as_["reviewer"]).status_code == 403
    r = client.post("/api/projects", json={"name": "p"}, headers={**as_["admin"], "X-Slamdesk-User": "mallory"})
    assert r.status_code == 201
    with store.session() as s:
        ev = s.scalars(select(m.Event).where(m.Event.entity == "project")).one()
        assert ev.actor == "admin1"  # the header is not believed once there are users
    assert client.get("/api/projects", headers=as_["viewer"]).status_code == 200
    assert client.get("/api/auth/me", headers=as_["reviewer"]).json() == {"name": "reviewer1", "role": "reviewer",
                                                                          "mode": "token"}
    assert client.post("/api/users", json={"name": "eve", "role": "admin"}, headers=as_["reviewer"]).status_code == 403


def test_3_login_sets_a_secure_session_cookie_and_logout_ends_it(client, store):
    _with_users(store)
    assert client.post("/api/auth/login", json={"name": "reviewer1", "password": "wrong"}).status_code == 401
    assert client.post("/api/auth/login", json={"name": "nobody", "password": "wrong"}).status_code == 401
    r = client.post("/api/auth/login", json={"name": "reviewer1", "password": "correct horse"})
    assert r.status_code == 200 and r.json()["role"] == "reviewer"
    cookie = r.headers["set-cookie"].lower()
    assert "httponly" in cookie and "samesite=strict" in cookie and "path=/" in cookie
    assert client.get("/api/auth/me").json()["name"] == "reviewer1"
    with store.session() as s:  # only the hashes are stored
        u = users.get_user(s, "reviewer1")
        assert u.password_hash.startswith("$argon2id$")
        token = client.cookies.get("slamdesk_session")
        assert s.scalar(select(m.LoginSession.digest)) != token
    assert client.post("/api/auth/logout").status_code == 204
    client.cookies.set("slamdesk_session", token)
    assert client.get("/api/auth/me").status_code == 401


def test_3_many_failed_sign_ins_lock_the_name(client, store):
    _with_users(store)
    codes = [client.post("/api/auth/login", json={"name": "admin1", "password": f"guess{k}"}).status_code
             for k in range(11)]
    assert codes[:10] == [401] * 10 and codes[10] == 429
    assert client.post("/api/auth/login", json={"name": "admin1", "password": "correct horse"}).status_code == 429


def test_3_local_mode_only_on_loopback_with_no_users(store):
    with api_client(store, worker=False, host="0.0.0.0", allowed_hosts={"127.0.0.1"}) as c:
        assert c.post("/api/projects", json={"name": "p"}).status_code == 401
    with api_client(store, worker=False) as c:
        assert c.get("/api/auth/me", headers={"X-Slamdesk-User": "Zo%C3%AB"}).json() == {
            "name": "Zoë", "role": "admin", "mode": "local"}
        r = c.post("/api/projects", json={"name": "p"}, headers={"X-Slamdesk-User": "Zo%C3%AB"})
        assert r.status_code == 201
        with store.session() as s:  # 13: a non-ASCII name is stored as typed
            assert s.scalars(select(m.Event.actor)).first() == "Zoë"


def test_3_serve_refuses_a_public_address_without_users(tmp_path):
    from slamdesk.cli import main

    assert main(["serve", "--data", str(tmp_path / "d"), "--host", "0.0.0.0", "--no-viewer"]) == 2


def test_3_users_cli_prints_a_token_once_that_the_api_accepts(tmp_path, capsys, monkeypatch):
    from slamdesk.cli import main

    monkeypatch.setattr("sys.stdin", io.StringIO("a long password\n"))
    assert main(["users", "add", "ana", "--role", "reviewer", "--data", str(tmp_path / "d"), "--password-stdin"]) == 0
    token = capsys.readouterr().out.strip().splitlines()[-1]
    store = Store(tmp_path / "d")
    with api_client(store, worker=False, headers={}) as c:
        me = c.get("/api/auth/me", headers={"Authorization": f"Bearer {token}"}).json()
        assert me == {"name": "ana", "role": "reviewer", "mode": "token"}
        assert c.post("/api/auth/login", json={"name": "ana", "password": "a long password"},
                      headers=BROWSER_HEADERS).status_code == 200
    store.close()


# -- 4: cross-site requests and DNS rebinding ------------------------------------------------------

def test_4_a_request_for_another_host_is_refused(client):
    assert client.get("/api/projects", headers={"Host": "attacker.example"}).status_code == 400
    assert client.get("/api/projects", headers={"Host": "attacker.example:8000"}).status_code == 400
    assert client.get("/api/projects", headers={"Host": "localhost:8000"}).status_code == 200


def test_4_cross_site_mutations_are_refused(client, store):
    pid = _project(client)
    evil = client.post("/api/projects", json={"name": "q"}, headers={"Origin": "http://evil.example"})
    assert evil.status_code == 403 and "cross-site" in evil.json()["detail"]
    # a plain form post (no custom header: what another site can send without asking) is refused
    bare = api_client(store, worker=False, headers={})
    with bare:
        r = bare.post("/api/projects", json={"name": "q"})
        assert r.status_code == 403 and "X-Requested-With" in r.json()["detail"]
        assert bare.post("/api/jobs/1/cancel").status_code == 403
    ok = client.post("/api/projects", json={"name": "q"}, headers={"Origin": "http://127.0.0.1"})
    assert ok.status_code == 201
    assert [p["name"] for p in client.get("/api/projects").json()] == ["p", "q"] and pid


def test_4_security_headers_on_the_dashboard_and_the_api(client):
    r = client.get("/api/projects")
    assert r.headers["x-content-type-options"] == "nosniff" and r.headers["x-frame-options"] == "DENY"
    assert "frame-ancestors 'none'" in r.headers["content-security-policy"]


# -- 5: the database is never opened by a reader ---------------------------------------------------

@pytest.mark.parametrize("path", ["project.sqlite", "project.sqlite-wal", "incoming/../project.sqlite",
                                  "incoming/db-link"])
def test_5_importing_the_projects_database_is_refused_without_opening_it(client, store, path):
    (store.path("incoming") / "db-link").symlink_to(store.path("project.sqlite"))
    r = client.post(f"/api/projects/{_project(client)}/recordings/import", json={"path": path})
    assert r.status_code == 422
    assert client.get("/api/jobs").json() == []


def test_5_writes_survive_after_an_import_attempt_on_the_database(client, store):
    pid = _project(client)
    client.post(f"/api/projects/{pid}/recordings/import", json={"path": str(store.path("project.sqlite"))})
    results = []

    def create(k):
        results.append(client.post("/api/projects", json={"name": f"n{k}"}).status_code)

    threads = [threading.Thread(target=create, args=(k,)) for k in range(8)]
    [t.start() for t in threads]
    [t.join() for t in threads]
    assert results.count(201) == 8
    store.engine.dispose()
    con = sqlite3.connect(store.path("project.sqlite"))
    assert con.execute("select count(*) from project").fetchone()[0] == 9
    con.close()


def test_5_a_job_naming_the_database_fails_before_reading_it(store):
    pid = _store_project(store)
    with pytest.raises(InputError, match="database"):
        create_job(store, pid, input_path=str(store.path("project.sqlite-wal")))


# -- 6: exports -----------------------------------------------------------------------------------

def test_6_parallel_export_downloads_are_whole(office_data):
    store = Store(office_data)
    with api_client(store, worker=False) as c:
        rid = c.get("/api/projects").json()[0]["id"]
        rid = c.get(f"/api/projects/{rid}/recordings").json()[0]["id"]
        first = c.get(f"/api/recordings/{rid}/exports/trajectory.tum").content
        assert len(first) > 1000
        bodies = []

        def get():
            bodies.append(c.get(f"/api/recordings/{rid}/exports/trajectory.tum").content)

        threads = [threading.Thread(target=get) for _ in range(16)]
        [t.start() for t in threads]
        [t.join() for t in threads]
        assert len(bodies) == 16 and all(b == first for b in bodies)
    assert not list(store.path("tmp").glob("export-*"))  # each download's folder is gone
    store.close()


# -- 7: size limits, uploads cleaned up ------------------------------------------------------------

def test_7_a_zip_bomb_is_refused_and_nothing_stays_in_uploads(store, monkeypatch):
    monkeypatch.setenv("SLAMDESK_MAX_UNZIPPED_MB", "10")
    buf = io.BytesIO()
    with zipfile.ZipFile(buf, "w", zipfile.ZIP_DEFLATED) as z:
        z.writestr("rec/horizontal.npz", b"\0" * (30 << 20))
    assert len(buf.getvalue()) < 100_000
    with api_client(store, worker=False) as c:
        r = c.post(f"/api/projects/{_project(c)}/recordings/upload", files={"file": ("bomb.zip", buf.getvalue())})
        assert r.status_code == 422 and "unpacks to" in r.json()["detail"]
    assert not any(store.path("uploads").rglob("*"))


def test_7_bodies_and_uploads_over_the_cap_are_refused(store, monkeypatch):
    monkeypatch.setenv("SLAMDESK_MAX_BODY_MB", "1")
    monkeypatch.setenv("SLAMDESK_MAX_UPLOAD_MB", "2")
    with api_client(store, worker=False) as c:
        pid = _project(c)
        big = json.dumps({"name": "x", "description": "d" * (2 << 20)})
        r = c.post("/api/projects", content=big, headers={"Content-Type": "application/json"})
        assert r.status_code == 413
        r = c.post(f"/api/projects/{pid}/recordings/upload", files={"file": ("big.clf", b"x" * (3 << 20))})
        assert r.status_code == 413
    assert not store.path("uploads").exists() or not any(store.path("uploads").rglob("*"))


def test_7_an_upload_is_removed_once_imported_or_failed(store, intel_head):
    with api_client(store, worker=True) as c:
        pid = _project(c)
        good = c.post(f"/api/projects/{pid}/recordings/upload?process=false",
                      files={"file": ("intel.clf", intel_head.read_bytes())}).json()
        bad = c.post(f"/api/projects/{pid}/recordings/upload?process=false",
                     files={"file": ("bad.clf", b"FLASER 0 1 2 3\n")}).json()
        assert wait_job(c, good["id"])["status"] == "done"
        assert wait_job(c, bad["id"])["status"] == "failed"
        assert not good["input_path"].startswith("/")  # 13: relative to the data folder
    assert not any(store.path("uploads").rglob("*"))


# -- 8: migrations keep every row ------------------------------------------------------------------

def test_8_upgrading_from_0001_with_rows_everywhere_loses_none(tmp_path):
    """A row in every table of the first schema (all pointing at each other), then every
    migration to the latest: the counts stay. With foreign keys on during the upgrade, batch
    mode's table copies cascaded into the rows that point at the copied table."""
    from sqlalchemy import JSON, Boolean, DateTime, Float, Integer, LargeBinary, MetaData

    engine = make_engine(f"sqlite:///{tmp_path / 'old.sqlite'}")
    migrate(engine, "0001")
    meta = MetaData()
    meta.reflect(engine)

    def value(col, k):
        t = col.type
        if col.foreign_keys:
            return 1
        if isinstance(t, Integer):
            return k
        if isinstance(t, Float):
            return 1.5
        if isinstance(t, Boolean):
            return False
        if isinstance(t, DateTime):
            return datetime(2026, 1, 1, tzinfo=timezone.utc)
        if isinstance(t, JSON):
            return {} if col.name not in ("stages", "finished_stages") else []
        if isinstance(t, LargeBinary):
            return b"\0"
        return f"x{k}"

    with engine.begin() as c:
        for table in meta.sorted_tables:
            if table.name == "alembic_version":
                continue
            for k in (1, 2):
                c.execute(table.insert().values({col.name: value(col, k) for col in table.columns}))
    names = [t.name for t in meta.sorted_tables if t.name != "alembic_version"]

    def counts():
        with engine.connect() as c:
            return {t: c.exec_driver_sql(f'select count(*) from "{t}"').scalar() for t in names}

    before = counts()
    assert len(names) > 10 and set(before.values()) == {2}
    migrate(engine)
    assert counts() == before
    engine.dispose()


# -- 9: NaN and Infinity ----------------------------------------------------------------------------

@pytest.mark.parametrize("body", ['{"name": "T", "x": Infinity, "y": 0}', '{"name": "T", "x": NaN, "y": 0}',
                                  '{"name": "T", "surveyed": [NaN, 0, 0]}'])
def test_9_nan_and_infinity_in_bodies_are_refused(office_data, body):
    store = Store(office_data)
    with api_client(store, worker=False) as c:
        rid = c.get(f"/api/projects/{c.get('/api/projects').json()[0]['id']}/recordings").json()[0]["id"]
        r = c.post(f"/api/recordings/{rid}/targets", content=body, headers={"Content-Type": "application/json"})
        assert r.status_code == 422
        r = c.post(f"/api/recordings/{rid}/spans", content='{"a": "x", "b": "y", "tolerance": NaN}',
                   headers={"Content-Type": "application/json"})
        assert r.status_code == 422
        assert c.get(f"/api/recordings/{rid}/report").status_code == 200
    store.close()


# -- 10: job fencing --------------------------------------------------------------------------------

def test_10_a_stage_commit_is_fenced_to_the_attempt_that_owns_the_job(store, intel_head):
    pid = _store_project(store)
    job_id = create_job(store, pid, input_path=str(intel_head), stages_=["import"])
    first = claim(store, job_id, "w1")
    # w1's heartbeat went stale: the job is queued again and w2 takes it
    with store.session() as s:
        s.get(m.Job, job_id).status = "queued"
    second = claim(store, job_id, "w2")
    assert (first, second) == (1, 2)
    with store.session() as s:
        job = s.get(m.Job, job_id)
    stale = StageContext(store, job, "import", None, "worker", "w1", first)
    with pytest.raises(JobLost):
        stale.finish(lambda s: s.add(m.Project(name="written by the stale worker")))
    with pytest.raises(JobLost):
        stale.progress(1.0, "done")
    with store.session() as s:
        assert s.scalar(select(m.Project).where(m.Project.name == "written by the stale worker")) is None
        assert s.get(m.Job, job_id).finished_stages == []
        fence(s, job_id, "w2", second)  # the owner may


# -- 11: malformed input names the file and line ----------------------------------------------------

@pytest.mark.parametrize("content, line", [
    ("FLASER 0 1 2 3 4 5 6 7 8 9\n", 1),
    ("PARAM laser_front_laser_fov wide\nFLASER 3 1 1 1 0 0 0 0 0 0 1.0 h 1.0\n", None),
    ("ROBOTLASER1 0 -1.5 3.1 0.01 30 0.1 0 inf 1 2 3\n", 1),
    ("ODOM 0 0 0 0 0 0 inf h 1.0\nFLASER 3 1 1 1 0 0 0 0 0 0 1.0 h 1.0\n", 1),
])
def test_11_malformed_carmen_lines_are_input_errors(tmp_path, content, line):
    p = tmp_path / "bad.clf"
    p.write_text(content)
    with pytest.raises(InputError) as e:
        read_recording(p)
    assert e.value.path == str(p) and e.value.line == line


def test_11_recording_json_without_horizontal_is_an_input_error(tmp_path):
    folder = write_recording_folder(_tiny_recording(tmp_path), tmp_path / "rec")
    meta = json.loads((folder / "recording.json").read_text())
    del meta["horizontal"]
    (folder / "recording.json").write_text(json.dumps(meta))
    with pytest.raises(InputError, match="horizontal"):
        read_recording_folder(folder)
    meta["horizontal"] = {"angle_min": "a lot"}
    (folder / "recording.json").write_text(json.dumps(meta))
    with pytest.raises(InputError, match="recording.json"):
        read_recording_folder(folder)


def test_11_an_infinite_timestamp_is_refused(tmp_path):
    rec = _tiny_recording(tmp_path)
    rec.horizontal.timestamps[5] = np.inf
    folder = write_recording_folder(rec, tmp_path / "rec")
    with pytest.raises(InputError, match="not finite"):
        read_recording(folder)


# -- 12: 4xx, not 500 -------------------------------------------------------------------------------

def test_12_out_of_range_numbers_and_long_names_are_client_errors(client):
    pid = _project(client)
    assert client.get(f"/api/projects/{10**23}").status_code in (404, 422)
    assert client.get(f"/api/recordings/{10**23}/loops").status_code in (404, 422)
    assert client.post("/api/jobs", json={"project_id": pid, "recording_id": 1, "seed": 10**23}).status_code == 422
    r = client.post(f"/api/projects/{pid}/recordings/upload", files={"file": ("n" * 300 + ".clf", b"x")})
    assert r.status_code == 422 and "file name" in r.json()["detail"]


def test_12_a_write_blocked_by_a_lock_is_503_with_retry_after(store, monkeypatch):
    from sqlalchemy.exc import OperationalError

    from slamdesk.store import repo

    def locked(*a, **k):  # what SQLite answers after busy_timeout when another writer holds the lock
        raise OperationalError("INSERT INTO event ...", {}, sqlite3.OperationalError("database is locked"))

    with api_client(store, worker=False) as c:
        monkeypatch.setattr(repo, "log_event", locked)
        r = c.post("/api/projects", json={"name": "p"})
        assert r.status_code == 503 and r.headers["retry-after"] == "5" and "busy" in r.json()["detail"]
        monkeypatch.undo()
        assert c.get("/api/projects").json() == []  # the write was rolled back


# -- 13: no server paths in answers; bag images not left behind ------------------------------------

def test_13_health_and_jobs_show_no_absolute_server_paths(client, store, intel_head):
    assert "data_dir" not in client.get("/api/health").json()
    shutil.copy(intel_head, store.path("incoming/intel.clf"))
    job = client.post(f"/api/projects/{_project(client)}/recordings/import",
                      json={"path": "incoming/intel.clf", "process": False}).json()
    assert job["input_path"] == "incoming/intel.clf"
    assert run_job(store, job["id"]) == "done"
    rec = client.get(f"/api/jobs/{job['id']}").json()["recording_id"]
    assert client.get(f"/api/recordings/{rec}").json()["source_path"] == "incoming/intel.clf"
    assert str(store.data_dir) not in json.dumps(client.get("/api/jobs").json())


def test_13_bag_images_are_decoded_into_the_data_folder_and_removed(store, tmp_path):
    from bagtools import write_bag

    bag = tmp_path / "rig.bag"
    write_bag(bag, ros1=True, n_scans=10)
    pid = _store_project(store)
    job_id = create_job(store, pid, input_path=str(bag), stages_=["import"])
    before = set(Path("/tmp").glob("slamdesk-bag-images-*"))
    assert run_job(store, job_id) == "done"
    assert set(Path("/tmp").glob("slamdesk-bag-images-*")) == before
    assert not any(store.path("tmp").glob("import-*"))
    with store.session() as s:
        row = s.scalars(select(m.Recording)).one()
    rec = read_recording_folder(store.path(row.folder))
    assert rec.cameras and all(p.is_file() for p in rec.cameras[0].image_paths)


def test_7_leftovers_of_a_dead_process_are_swept(store, tmp_path):
    import os
    import time as _time

    from slamdesk.jobs.worker import sweep_scratch

    pid = _store_project(store)
    (store.path("uploads/queued")).mkdir(parents=True)
    (store.path("uploads/queued") / "log.clf").write_text("x")
    job_id = create_job(store, pid, input_path=str(store.path("uploads/queued/log.clf")))
    running_scratch = f"tmp/import-{job_id}-abcd1234"  # a long import still decoding its bag
    for rel in ("tmp/export-1-dead", "uploads/abandoned", running_scratch):
        store.path(rel).mkdir(parents=True)
        (store.path(rel) / "f").write_bytes(b"x")
    store.path("tmp/export-2-fresh").mkdir()
    old = _time.time() - 7200
    for rel in ("tmp/export-1-dead", "uploads/abandoned", "uploads/queued", running_scratch):
        os.utime(store.path(rel), (old, old))
    assert sorted(sweep_scratch(store)) == ["tmp/export-1-dead", "uploads/abandoned"]
    assert store.path("uploads/queued/log.clf").is_file() and store.path("tmp/export-2-fresh").is_dir()
    assert store.path(running_scratch).is_dir()


def test_13_progress_streams_are_capped(client, store, monkeypatch):
    from slamdesk.api.routers import jobs as jobs_router

    pid = _project(client)
    (store.path("incoming") / "log.clf").write_text("x")
    job = client.post(f"/api/projects/{pid}/recordings/import", json={"path": "incoming/log.clf"}).json()
    monkeypatch.setattr(jobs_router, "_streams", threading.BoundedSemaphore(1))
    jobs_router._streams.acquire()  # the one stream allowed is open
    r = client.get(f"/api/jobs/{job['id']}/events")
    assert r.status_code == 503 and r.headers["retry-after"] == "10"
    jobs_router._streams.release()
    client.post(f"/api/jobs/{job['id']}/cancel")
    with client.stream("GET", f"/api/jobs/{job['id']}/events") as r:
        assert r.status_code == 200 and "event: end" in "".join(r.iter_text())
    assert jobs_router._streams.acquire(blocking=False)  # released when the stream ended


def test_13_compose_points_the_app_and_the_worker_at_one_database():
    from ruamel.yaml import YAML

    compose = YAML(typ="safe").load((Path(__file__).resolve().parents[1] / "docker-compose.yml").read_text())
    app, worker = compose["services"]["app"]["environment"], compose["services"]["worker"]["environment"]
    assert app["SLAMDESK_DATABASE_URL"] == worker["SLAMDESK_DATABASE_URL"] == "${SLAMDESK_DATABASE_URL:-}"
    assert compose["services"]["db"]["environment"]["POSTGRES_PASSWORD"] != "slamdesk"  # no default password


# -- the viewer's websocket (found while closing the rest: viser checks no Origin) ----------------

def test_the_viewers_websocket_refuses_other_sites_and_hosts(tmp_path):
    import asyncio
    import socket
    import urllib.error
    import urllib.request

    import viser
    from websockets.asyncio.client import connect

    from slamdesk.viewer import MapViewer

    with socket.socket() as sk:
        sk.bind(("127.0.0.1", 0))
        port = sk.getsockname()[1]
    store = Store(tmp_path / "d")
    v = MapViewer(store, port=port)
    port = v.port
    own = f"http://127.0.0.1:{port}"

    async def attempt(origin: str, host: str | None = None) -> str:
        headers = {"Origin": origin, **({"Host": host} if host else {})}
        try:
            async with connect(f"ws://127.0.0.1:{port}", additional_headers=headers, open_timeout=5,
                               subprotocols=[f"viser-v{viser.__version__}"]) as ws:
                await asyncio.wait_for(ws.recv(), 5)
                return "connected"
        except Exception as e:  # the handshake answered 403
            return f"refused: {e}"

    try:
        assert asyncio.run(attempt(own)) == "connected"
        assert "403" in asyncio.run(attempt("http://evil.example"))
        assert "403" in asyncio.run(attempt(f"http://attacker.example:{port}", host=f"attacker.example:{port}"))
        req = urllib.request.Request(own + "/", headers={"Host": "attacker.example"})
        with pytest.raises(urllib.error.HTTPError) as e:
            urllib.request.urlopen(req, timeout=5)
        assert e.value.code == 403
        assert urllib.request.urlopen(own + "/", timeout=5).status == 200
    finally:
        v.stop()
        store.close()
