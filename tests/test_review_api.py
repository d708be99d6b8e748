"""The review-and-correct API on the processed office loop: loop decisions (with conflicts between
reviewers), landmarks with undo, control points, the graph and its re-optimisation."""

from __future__ import annotations


import numpy as np
import pytest
from sqlalchemy import select

from apitools import api_client, wait_job
from slamdesk.jobs import create_job, request_cancel
from slamdesk.store import Store
from slamdesk.store import models as m


@pytest.fixture
def store(office_data):
    return Store(office_data)


@pytest.fixture
def client(store):
    with api_client(store, worker=True) as c:
        c.store = store
        c.rid = _recording_id(store)
        yield c


def _recording_id(store):
    with store.session() as s:
        return s.scalars(select(m.Recording.id)).one()


def test_loop_candidates_list_and_filters(client):
    loops = client.get(f"/api/recordings/{client.rid}/loops").json()
    assert len(loops) >= 5 and all("matched_fraction" in c["evidence"] for c in loops)
    accepted = client.get(f"/api/recordings/{client.rid}/loops", params={"status": "accepted"}).json()
    assert accepted and all(c["status"] == "accepted" for c in accepted)
    r = client.get(f"/api/recordings/{client.rid}/loops", params={"status": "maybe"})
    assert r.status_code == 422 and "pending, accepted, rejected" in r.json()["detail"]
    assert client.get("/api/recordings/999/loops").status_code == 404
    assert client.get("/api/loops/99999").status_code == 404
    one = client.get(f"/api/loops/{loops[0]['id']}").json()
    assert one["id"] == loops[0]["id"]


def test_two_reviewers_deciding_the_same_candidate(client):
    cand = client.get(f"/api/recordings/{client.rid}/loops", params={"status": "accepted"}).json()[0]
    url = f"/api/loops/{cand['id']}/decision"
    r = client.post(url, json={"decision": "reject", "expected_status": "accepted"})
    assert r.status_code == 422 and "needs a reason" in r.json()["detail"]
    r = client.post(url, json={"decision": "reject", "reason": "walls doubled in the overlay",
                               "expected_status": "accepted"}, headers={"X-Slamdesk-User": "ana"})
    assert r.status_code == 200, r.text
    assert r.json()["status"] == "rejected" and r.json()["decided_by"] == "ana" and r.json()["decided_at"]
    # Ben saw it as accepted too; his decision comes second and must not overwrite Ana's
    r = client.post(url, json={"decision": "approve", "expected_status": "accepted"}, headers={"X-Slamdesk-User": "ben"})
    assert r.status_code == 409 and "rejected by ana" in r.json()["detail"]
    got = client.get(f"/api/loops/{cand['id']}").json()
    assert got["status"] == "rejected" and got["decided_by"] == "ana" and got["reason"] == "walls doubled in the overlay"
    # a wrong transition: approving as if it were pending
    r = client.post(url, json={"decision": "approve", "expected_status": "pending"})
    assert r.status_code == 409
    r = client.post(url, json={"decision": "maybe"})
    assert r.status_code == 422
    # revisiting a decided one: Ben reloads, sees "rejected", approves
    r = client.post(url, json={"decision": "approve", "expected_status": "rejected"}, headers={"X-Slamdesk-User": "ben"})
    assert r.status_code == 200 and r.json()["status"] == "accepted" and r.json()["decided_by"] == "ben"
    with client.store.session() as s:
        events = s.scalars(select(m.Event).where(m.Event.entity == "loop_candidate")).all()
        assert [(e.actor, e.action) for e in events] == [("ana", "reject"), ("ben", "approve")]


def test_landmarks_with_undo_and_control_points(client):
    base = f"/api/recordings/{client.rid}/landmarks"
    graph = client.get(f"/api/recordings/{client.rid}/graph").json()
    by_submap = {}
    for n in graph["nodes"]:
        by_submap.setdefault(n["submap_index"], n)
    n0, n3 = by_submap[0], by_submap[max(by_submap)]
    clicks = [{"submap_index": 0, "x": n0["x"] + 1.0, "y": n0["y"]},
              {"submap_index": max(by_submap), "x": n3["x"] + 1.0, "y": n3["y"]}]
    r = client.post(base, json={"name": "door frame", "observations": clicks}, headers={"X-Slamdesk-User": "ana"})
    assert r.status_code == 201, r.text
    lm = r.json()
    assert lm["kind"] == "virtual" and lm["created_by"] == "ana" and len(lm["observations"]) == 2
    assert {o["submap_index"] for o in lm["observations"]} == {0, max(by_submap)}
    assert lm["x"] is not None
    # bad requests
    assert client.post(base, json={"observations": [{"submap_index": 99, "x": 0, "y": 0}]}).status_code == 422
    r = client.post(base, json={"observations": [{"x": 0, "y": 0}]})
    assert r.status_code == 422 and "observations[0]" in r.json()["detail"]
    assert client.post(base, json={"observations": []}).status_code == 422
    assert client.patch("/api/landmarks/9999", json={"name": "x"}).status_code == 404
    # a control point: surveyed coordinates typed in
    r = client.patch(f"/api/landmarks/{lm['id']}", json={"surveyed": [12.5, 3.25, 1.1]})
    assert r.status_code == 200 and r.json()["kind"] == "control" and r.json()["surveyed_z"] == 1.1
    r = client.patch(f"/api/landmarks/{lm['id']}", json={"clear_surveyed": True})
    assert r.json()["kind"] == "virtual" and r.json()["surveyed_x"] is None
    # delete, and undo
    assert client.delete(f"/api/landmarks/{lm['id']}").json()["deleted"] is True
    assert client.get(base).json() == []
    assert len(client.get(base, params={"include_deleted": True}).json()) == 1
    assert client.patch(f"/api/landmarks/{lm['id']}", json={"name": "y"}).status_code == 409
    assert client.post(f"/api/landmarks/{lm['id']}/restore").json()["deleted"] is False
    assert [x["name"] for x in client.get(base).json()] == ["door frame"]


def test_one_undo_for_each_person_over_every_edit(client):
    """Each person's undo takes back their own newest edit, whatever it was; the one shown must be
    the one taken back."""
    rid, ana, bo = client.rid, {"X-Slamdesk-User": "ana"}, {"X-Slamdesk-User": "bo"}
    url = f"/api/recordings/{rid}/undo"
    cand = client.get(f"/api/recordings/{rid}/loops", params={"status": "pending"}).json()[0]
    r = client.post(f"/api/loops/{cand['id']}/decision", json={"decision": "approve"}, headers=ana)
    assert r.status_code == 200, r.text
    node = client.get(f"/api/recordings/{rid}/graph").json()["nodes"][5]
    r = client.post(f"/api/recordings/{rid}/landmarks", headers=bo, json={"name": "pillar", "observations": [
        {"node_index": node["index"], "x_local": 1.0, "y_local": 0.5}]})
    assert r.status_code == 201, r.text
    shown = client.get(url, headers=ana).json()
    assert shown["label"] == f"approval of loop {cand['id']}"
    assert client.get(url, headers=bo).json()["label"] == "new landmark pillar"
    r = client.post(url, json={"expected_event_id": shown["event_id"] + 1}, headers=ana)
    assert r.status_code == 409 and client.get(f"/api/loops/{cand['id']}").json()["status"] == "accepted"
    r = client.post(url, json={"expected_event_id": shown["event_id"]}, headers=ana)
    assert r.status_code == 200, r.text
    assert client.get(f"/api/loops/{cand['id']}").json()["status"] == "pending"
    assert [x["name"] for x in client.get(f"/api/recordings/{rid}/landmarks").json()] == ["pillar"]
    assert client.post(url, json={}, headers=bo).json()["undone"] == "new landmark pillar"
    assert client.get(f"/api/recordings/{rid}/landmarks").json() == []


def test_reoptimise_applies_decisions_and_landmarks(client):
    rid = client.rid
    before = client.get(f"/api/recordings/{rid}/graph").json()
    cand = client.get(f"/api/recordings/{rid}/loops", params={"status": "accepted"}).json()[0]
    client.post(f"/api/loops/{cand['id']}/decision",
                json={"decision": "reject", "reason": "test", "expected_status": "accepted"})
    nodes = before["nodes"]
    a, b = nodes[10], nodes[-10]
    lm = client.post(f"/api/recordings/{rid}/landmarks", json={"observations": [
        {"node_index": a["index"], "x_local": 1.0, "y_local": 0.5},
        {"node_index": b["index"], "x_local": 1.0, "y_local": 0.5}]}).json()
    r = client.post(f"/api/recordings/{rid}/optimise", headers={"X-Slamdesk-User": "ana"})
    assert r.status_code == 202, r.text
    job = wait_job(client, r.json()["id"])
    assert job["status"] == "done", job["error"]
    assert job["stages"] == ["optimise", "cloud"] and job["report"]["optimise"]["landmark_observations"] == 2
    after = client.get(f"/api/recordings/{rid}/graph").json()
    assert after["version"] == before["version"] + 1
    loop_refs = {e["loop_candidate_id"] for e in after["edges"] if e["kind"] == "loop"}
    assert cand["id"] not in loop_refs and loop_refs
    got = client.get(f"/api/recordings/{rid}/landmarks").json()[0]
    assert got["id"] == lm["id"] and got["x"] is not None
    # the landmark said a and b see the same point from the same offset: they moved towards each other
    d0 = np.hypot(a["x"] - b["x"], a["y"] - b["y"])
    a1 = next(n for n in after["nodes"] if n["index"] == a["index"])
    b1 = next(n for n in after["nodes"] if n["index"] == b["index"])
    assert np.hypot(a1["x"] - b1["x"], a1["y"] - b1["y"]) < d0
    with client.store.session() as s:
        assert s.scalars(select(m.Trajectory.version).order_by(m.Trajectory.version)).all()[-1] == after["version"]
    # what the re-optimisation changed: every node is a scan, so no node moved more than the largest
    change = client.get(f"/api/recordings/{rid}/graph/change").json()
    assert (change["before_version"], change["after_version"]) == (before["version"], after["version"])
    moved = [np.hypot(n1["x"] - n0["x"], n1["y"] - n0["y"]) for n0, n1 in zip(nodes, after["nodes"])]
    assert max(moved) <= change["max_m"] + 1e-9 and 0 < change["mean_m"] <= change["p95_m"] <= change["max_m"]
    assert change["max_m"] < max(moved) + 0.5  # and the largest move is one of a scan between two nodes
    since_slam = client.get(f"/api/recordings/{rid}/graph/change", params={"before": 0, "after": after["version"]})
    assert since_slam.status_code == 200 and since_slam.json()["before_version"] == 0
    r = client.get(f"/api/recordings/{rid}/graph/change", params={"before": 99})
    assert r.status_code == 404 and "graph version 99" in r.json()["detail"]
    assert client.get("/api/recordings/999/graph/change").status_code == 404
    import cv2

    png = client.get(f"/api/recordings/{rid}/graph/change.png")
    img = cv2.imdecode(np.frombuffer(png.content, np.uint8), cv2.IMREAD_COLOR)
    geometry = client.get(f"/api/recordings/{rid}/map.json").json()
    assert png.headers["content-type"] == "image/png" and img.shape[:2] == (geometry["height"], geometry["width"])
    blue = (img[..., 0] > 150) & (img[..., 2] < 60)
    orange = (img[..., 2] > 200) & (img[..., 0] < 60) & (img[..., 1] > 100)
    assert blue.sum() > 100 and orange.sum() > 100  # both trajectories drawn


def test_reoptimise_refused_while_a_job_runs(store):
    rid = _recording_id(store)
    with store.session() as s:
        pid = s.scalars(select(m.Project.id)).one()
    job_id = create_job(store, pid, recording_id=rid, stages_=["render"])
    with api_client(store, worker=False) as idle:  # nobody runs the queued job
        r = idle.post(f"/api/recordings/{rid}/optimise")
        assert r.status_code == 409 and f"job {job_id} is still processing" in r.json()["detail"]
        request_cancel(store, job_id)
        r = idle.post(f"/api/recordings/{rid}/optimise")
        assert r.status_code == 202
        request_cancel(store, r.json()["id"])
        assert idle.post("/api/recordings/999/optimise").status_code == 404


def test_candidate_images_for_the_reviewer(client):
    import cv2

    cand = client.get(f"/api/recordings/{client.rid}/loops").json()[0]
    for side in ("a", "b"):
        r = client.get(f"/api/loops/{cand['id']}/image/{side}")
        assert r.status_code == 200 and r.headers["content-type"] == "image/jpeg"
        img = cv2.imdecode(np.frombuffer(r.content, np.uint8), cv2.IMREAD_COLOR)
        assert img.shape == (512, 1024, 3)
    # a thumbnail asked for again with its tag: 304, nothing re-encoded; another width is another image
    url = f"/api/loops/{cand['id']}/image/a?width=96"
    thumb = client.get(url)
    assert cv2.imdecode(np.frombuffer(thumb.content, np.uint8), cv2.IMREAD_COLOR).shape == (48, 96, 3)
    again = client.get(url, headers={"If-None-Match": thumb.headers["etag"]})
    assert again.status_code == 304 and not again.content
    wider = client.get(f"/api/loops/{cand['id']}/image/a?width=128", headers={"If-None-Match": thumb.headers["etag"]})
    assert wider.status_code == 200 and wider.headers["etag"] != thumb.headers["etag"]
    assert client.get(f"/api/loops/{cand['id']}/image/c").status_code == 404


def test_submap_images_and_their_geometry(client):
    import cv2

    subs = client.get(f"/api/recordings/{client.rid}/submaps").json()
    assert len(subs) >= 2
    sm = subs[0]
    r = client.get(f"/api/recordings/{client.rid}/submaps/{sm['index']}.png")
    img = cv2.imdecode(np.frombuffer(r.content, np.uint8), cv2.IMREAD_UNCHANGED)
    assert img.shape == (sm["height"], sm["width"])
    # the start pose (the map origin) lies inside the first sub-map's image, on a free pixel
    col = int((0.0 - sm["origin"][0]) / sm["resolution"])
    row = int(sm["height"] - (0.0 - sm["origin"][1]) / sm["resolution"])
    assert 0 <= col < sm["width"] and 0 <= row < sm["height"] and img[row, col] == 254
    assert client.get(f"/api/recordings/{client.rid}/submaps/99.png").status_code == 404


def test_every_list_comes_in_pages_with_the_total_and_the_next_page(client):
    """?limit= and ?offset= on every list endpoint; X-Total-Count and Link (rel="next") in the
    headers; the pages followed to the end give the whole list in its order."""
    rid = client.rid
    pid = client.get("/api/projects").json()[0]["id"]
    lists = [f"/api/recordings/{rid}/{name}" for name in ("loops", "landmarks", "submaps", "targets", "spans",
                                                           "weak-stretches")]
    lists += ["/api/projects", f"/api/projects/{pid}/recordings", f"/api/jobs?project_id={pid}"]
    client.post(f"/api/recordings/{rid}/landmarks", json={"name": "a", "observations": [
        {"submap_index": 0, "x": 0.5, "y": 0.2}, {"submap_index": 1, "x": 0.6, "y": 0.2}]})
    for url in lists:
        whole = client.get(url)
        assert whole.status_code == 200, (url, whole.text)
        assert whole.headers["X-Total-Count"] == str(len(whole.json())) and "Link" not in whole.headers, url
        got, nxt = [], url + ("&" if "?" in url else "?") + "limit=2"
        while nxt:
            r = client.get(nxt)
            assert len(r.json()) <= 2 and r.headers["X-Total-Count"] == str(len(whole.json()))
            got += r.json()
            link = r.headers.get("Link")
            nxt = link[1:link.index(">")] if link else None
            assert link is None or link.endswith('rel="next"')
        assert got == whole.json(), url
    assert len(client.get(f"/api/recordings/{rid}/submaps").json()) > 2  # more than one page above
    r = client.get(f"/api/recordings/{rid}/loops", params={"status": "accepted", "limit": 1})
    assert int(r.headers["X-Total-Count"]) > 1 and "status=accepted" in r.headers["Link"]  # the filter stays
    for bad in ({"limit": 0}, {"limit": 5001}, {"offset": -1}):
        r = client.get(f"/api/recordings/{rid}/loops", params=bad)
        assert r.status_code == 422, (bad, r.text)
    r = client.get(f"/api/recordings/{rid}/loops", params={"offset": 10_000})
    assert r.status_code == 200 and r.json() == [] and int(r.headers["X-Total-Count"]) > 0
