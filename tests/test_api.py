import json
import shutil
import zipfile

import pytest

from apitools import api_client, wait_job
from slamdesk.store import Store


@pytest.fixture
def client(tmp_path):
    store = Store(tmp_path / "data")
    with api_client(store, worker=True) as c:
        c.store = store
        yield c


def test_health_and_openapi(client):
    h = client.get("/api/health").json()
    assert h["status"] == "ok" and h["database"] == "sqlite" and h["worker"] is True
    assert "/api/jobs/{job_id}/events" in client.get("/openapi.json").json()["paths"]
    assert client.get("/docs").status_code == 200


def test_viewer_address_and_focus_without_a_viewer(client):
    assert client.get("/api/viewer").json() == {"url": None}
    r = client.post("/api/viewer/focus", json={"recording_id": 1})
    assert r.status_code == 409 and "--no-viewer" in r.json()["detail"]
    assert client.post("/api/viewer/focus", json={"candidate_id": 3}).status_code == 422  # no recording


def test_projects_round_trip(client):
    r = client.post("/api/projects", json={"name": "Building 7", "description": "ground floor"})
    assert r.status_code == 201
    pid = r.json()["id"]
    assert client.get(f"/api/projects/{pid}").json()["name"] == "Building 7"
    assert client.post("/api/projects", json={"name": "Building 7"}).status_code == 409
    assert client.post("/api/projects", json={"name": ""}).status_code == 422
    assert [p["id"] for p in client.get("/api/projects").json()] == [pid]
    assert client.delete(f"/api/projects/{pid}").status_code == 204
    assert client.get(f"/api/projects/{pid}").status_code == 404


def test_a_write_is_answered_only_once_it_is_committed(tmp_path, monkeypatch):
    """The commit runs before the answer is sent: a commit that fails (SQLite's "database is
    locked" after its timeout) is an error with nothing written, never a 201 for a lost write."""
    from sqlalchemy.exc import OperationalError
    from sqlalchemy.orm import Session

    store = Store(tmp_path / "data")
    commit = Session.commit

    def locked(self):
        if self.new or self.dirty:
            raise OperationalError("COMMIT", {}, Exception("database is locked"))
        return commit(self)

    with api_client(store, worker=False, raise_server_exceptions=False) as c:
        monkeypatch.setattr(Session, "commit", locked)
        r = c.post("/api/projects", json={"name": "Building 7"})
        monkeypatch.setattr(Session, "commit", commit)
        assert r.status_code == 503  # the store's answer to a locked database: try again
        assert c.get("/api/projects").json() == []
        assert c.post("/api/projects", json={"name": "Building 7"}).status_code == 201


def test_import_path_inside_data_folder_runs_the_pipeline(client, intel_head):
    pid = client.post("/api/projects", json={"name": "p"}).json()["id"]
    inside = client.store.data_dir / "incoming" / "intel-head.clf"
    inside.parent.mkdir(parents=True, exist_ok=True)
    shutil.copy(intel_head, inside)
    r = client.post(f"/api/projects/{pid}/recordings/import", json={"path": "incoming/intel-head.clf"},
                    headers={"X-Slamdesk-User": "ana"})
    assert r.status_code == 202, r.text
    job = wait_job(client, r.json()["id"])
    assert job["status"] == "done" and job["created_by"] == "ana"
    recs = client.get(f"/api/projects/{pid}/recordings").json()
    assert len(recs) == 1 and recs[0]["summary"]["horizontal_scans"] > 100
    rid = recs[0]["id"]
    tum = client.get(f"/api/recordings/{rid}/exports/trajectory.tum")
    assert tum.status_code == 200 and len(tum.text.splitlines()) == recs[0]["summary"]["horizontal_scans"]
    pgm = client.get(f"/api/recordings/{rid}/exports/map.pgm")
    assert pgm.content.startswith(b"P5\n")
    assert client.get(f"/api/recordings/{rid}/exports/nope.txt").status_code == 404
    import cv2
    import numpy as np

    png = client.get(f"/api/recordings/{rid}/map.png")
    img = cv2.imdecode(np.frombuffer(png.content, np.uint8), cv2.IMREAD_UNCHANGED)
    assert png.headers["content-type"] == "image/png" and img.ndim == 2 and (img == 0).sum() > 100
    # re-run only the render stage of the imported recording
    r = client.post("/api/jobs", json={"project_id": pid, "recording_id": rid, "stages": ["render"]})
    assert wait_job(client, r.json()["id"])["status"] == "done"


def test_import_path_outside_data_folder_is_refused(client, intel_head):
    pid = client.post("/api/projects", json={"name": "p"}).json()["id"]
    r = client.post(f"/api/projects/{pid}/recordings/import", json={"path": str(intel_head)})
    assert r.status_code == 422 and "outside incoming/ of the data folder" in r.json()["detail"]
    r = client.post(f"/api/projects/{pid}/recordings/import", json={"path": "../../etc/passwd"})
    assert r.status_code == 422
    assert client.get("/api/jobs").json() == []


def test_upload_and_live_progress_events(client, intel_head):
    pid = client.post("/api/projects", json={"name": "p"}).json()["id"]
    with open(intel_head, "rb") as f:
        r = client.post(f"/api/projects/{pid}/recordings/upload", files={"file": ("intel-head.clf", f)})
    assert r.status_code == 202, r.text
    job_id = r.json()["id"]
    events = []
    with client.stream("GET", f"/api/jobs/{job_id}/events") as s:
        kind = None
        for line in s.iter_lines():
            if line.startswith("event: "):
                kind = line[7:]
            elif line.startswith("data: "):
                events.append((kind, json.loads(line[6:])))
                if kind == "end":
                    break
    assert events[-1] == ("end", {"status": "done"})
    progress = [d for k, d in events if k == "progress"]
    assert progress[-1]["status"] == "done"
    assert {d["stage"] for d in progress} - {None} <= {"import", "slam", "loops", "optimise", "cloud"}


def test_upload_zip_of_recording_folder(client, tmp_path):
    from bagtools import write_bag

    bag = tmp_path / "bag2"
    write_bag(bag, ros1=False, n_scans=5)
    z = tmp_path / "bag2.zip"
    with zipfile.ZipFile(z, "w") as zf:
        for p in bag.iterdir():
            zf.write(p, f"bag2/{p.name}")
    pid = client.post("/api/projects", json={"name": "p"}).json()["id"]
    with open(z, "rb") as f:
        r = client.post(f"/api/projects/{pid}/recordings/upload?process=false", files={"file": ("bag2.zip", f)})
    job = wait_job(client, r.json()["id"])
    assert job["status"] == "done", job["error"]
    rec = client.get(f"/api/projects/{pid}/recordings").json()[0]
    assert rec["source_format"] == "ros2-bag" and rec["summary"]["vertical_scans"] == 5


def test_upload_of_bad_file_fails_job_and_imports_nothing(client, tmp_path):
    pid = client.post("/api/projects", json={"name": "p"}).json()["id"]
    r = client.post(f"/api/projects/{pid}/recordings/upload", files={"file": ("notes.txt", b"hello\n")})
    job = wait_job(client, r.json()["id"])
    assert job["status"] == "failed" and "notes.txt: unknown recording format" in job["error"]
    assert client.get(f"/api/projects/{pid}/recordings").json() == []


def test_cancel_and_unknown_ids(client, intel_head):
    assert client.get("/api/jobs/999").status_code == 404
    assert client.post("/api/projects/999/recordings/import", json={"path": "x"}).status_code in (404, 422)
    assert client.post("/api/jobs", json={"project_id": 1, "recording_id": 5}).status_code == 404
