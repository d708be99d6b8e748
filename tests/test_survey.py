"""Survey accuracy: target and reference CSVs, spans, the report; the API on the processed office
loop, with the simulated targets located where the map puts them; control points in the graph."""

from __future__ import annotations

import csv
import io
import itertools
import json
import re

import numpy as np
import pytest
from sqlalchemy import select

from apitools import api_client, wait_job
from slamdesk.errors import InputError
from slamdesk.recording import read_recording
from slamdesk.recording.simulator.truth import target_in_map
from slamdesk.store import Store, repo
from slamdesk.store import models as m
from slamdesk.survey import anchor_point, locate, measure, read_references_csv, read_targets_csv, summarise


def test_targets_csv_reads_and_names_its_errors():
    rows = read_targets_csv("id,x,y,z\nT1,1,2,3\nT2, 4.5 ,5,6,control\n# a comment\n")
    assert [(r.name, r.role) for r in rows] == [("T1", "check"), ("T2", "control")]
    np.testing.assert_allclose(rows[1].xyz, [4.5, 5, 6])
    with pytest.raises(InputError, match=r"t.csv, line 3, field y: 'x2' is not a number"):
        read_targets_csv("id,x,y,z\nT1,1,2,3\nT2,1,x2,3\n", name="t.csv")
    with pytest.raises(InputError, match="line 2: expected id,x,y,z"):
        read_targets_csv("T1,1,2,3\nT2,1,2\n")
    with pytest.raises(InputError, match="appears twice"):
        read_targets_csv("T1,1,2,3\nT1,1,2,3\n")
    with pytest.raises(InputError, match="role must be control or check"):
        read_targets_csv("T1,1,2,3,prism\n")


def test_references_csv_and_span_arithmetic():
    refs = read_references_csv("a,b,distance\nT1,T2,10.0\nT1,T3,5,horizontal,0.02\n")
    assert refs == [("T1", "T2", 10.0, "3d", 0.05), ("T1", "T3", 5.0, "horizontal", 0.02)]
    with pytest.raises(InputError, match="line 1, field distance: the distance must be positive"):
        read_references_csv("T1,T2,-1\n")
    s = measure("s", "A", "B", [0, 0, 0], [3, 4, 12], reference=13.03)
    assert s.horizontal_m == pytest.approx(5.0) and s.distance_3d_m == pytest.approx(13.0)
    assert s.error_m == pytest.approx(-0.03) and s.error_pct == pytest.approx(-0.2302, abs=1e-3) and s.passed
    h = measure("h", "A", "B", [0, 0, 0], [3, 4, 12], reference=5.06, reference_kind="horizontal")
    assert h.error_m == pytest.approx(-0.06) and h.passed is False
    assert measure("n", "A", "B", None, [1, 1, 1], 2.0).passed is None
    sm = summarise([s, h, measure("x", "A", "B", [0, 0, 0], [1, 0, 0], None)])
    assert sm["with_reference"] == 2 and sm["passed"] == 1 and sm["failed"] == 1
    assert sm["rmse_m"] == pytest.approx(np.sqrt((0.03 ** 2 + 0.06 ** 2) / 2))


def test_every_pass_by_a_target_counts_not_only_the_nearest():
    """A target beside a corridor walked out and back, the way back 3 cm further from it: both
    passes, whichever is the nearer; a walk 2 m further off is another place."""
    from slamdesk.survey import passes_near

    x = np.linspace(0, 20, 101)
    out, back = np.stack([x, np.zeros(101)], 1), np.stack([x[::-1], np.full(101, -0.03)], 1)
    walk = np.concatenate([out, back])  # nodes 0-100 out, 101-201 back (x = 5 at nodes 25 and 176); a node every 10 scans
    scans = np.arange(len(walk)) * 10
    assert passes_near([5.0, 1.0], scans, walk) == [250, 1760]
    assert passes_near([5.0, 1.0], scans[:101], walk[:101]) == [250]
    beside = np.concatenate([walk, out - [0, 2.0]])  # and once more 2 m further off
    assert passes_near([5.0, 1.0], np.arange(len(beside)) * 10, beside) == [250, 1760]


def test_which_weak_stretches_a_span_runs_across():
    from slamdesk.survey import StretchPath, stretches_across

    corridor = np.stack([np.linspace(2, 8, 30), np.full(30, 0.5)], 1)  # a path along x at y = 0.5
    st = [StretchPath(1, corridor, None, (100, 200)), StretchPath(2, corridor, 0.0, (100, 200)),
          StretchPath(3, corridor + [0, 9], None, (100, 200))]
    # a span along the corridor: the two stretches on it (loose in every direction, and along x)
    assert stretches_across([0, 0], [10, 0], st) == [1, 2]
    # across the corridor: a stretch loose only along x does not change it
    assert stretches_across([5, -1], [5, 2], st) == [1]
    # the rig walked through them before it passed either target: not between them
    assert stretches_across([0, 0], [10, 0], st, between_scans=[(300, 250)]) == []
    assert stretches_across([0, 0], [10, 0], st, between_scans=[(250, 150)]) == [1, 2]
    # ... unless it passed one of them again on the other side of the stretch: either pairing counts
    assert stretches_across([0, 0], [10, 0], st, between_scans=[(300, 250), (50, 250)]) == [1, 2]
    # a short span far from the path, or a path that projects outside the span
    assert stretches_across([0, 5], [1, 5], st) == [] and stretches_across([20, 0], [30, 0], st) == []


def test_an_anchored_target_follows_its_node():
    nodes = np.array([[0.0, 0.0, 0.0], [5.0, 0.0, np.pi / 2]])
    a = anchor_point([5.0, 1.0, 1.5], np.array([10, 11]), nodes)
    assert a.node_index == 11
    np.testing.assert_allclose(locate(a, nodes[1]), [5.0, 1.0, 1.5], atol=1e-12)
    # the node moves and turns: the target moves with it
    np.testing.assert_allclose(locate(a, [6.0, 0.0, np.pi]), [5.0, 0.0, 1.5], atol=1e-12)


@pytest.fixture
def client(office_data):
    store = Store(office_data)
    with api_client(store, worker=True) as c:
        c.store = store
        with store.session() as s:
            c.rid = s.scalars(select(m.Recording.id)).one()
        yield c


def _clicks(office, store, rid):
    """Each simulated target where the processed map puts it (what a perfect click gives)."""
    rec = read_recording(office)
    with store.session() as s:
        _, t, poses = repo.latest_trajectory(s, rid)
    gt = rec.ground_truth
    return {tg.id: target_in_map([tg.x, tg.y, tg.z], rec.vertical, gt.timestamps, gt.poses, t, poses)[0]
            for tg in gt.targets}


def test_the_office_loop_spans_are_within_the_tolerance(client, office):
    """The ground-truth targets imported as check points, clicked where the map puts them, every
    pair a span measured against the surveyed distances; the report counts them against the 5 cm
    bar (the paper's), and its CSV and HTML carry the same numbers. Measured on this map: RMSE
    1.3 cm, the worst 3.2 cm, every span within 5 cm (docs/benchmarks.md)."""
    rid = client.rid
    targets_csv = (office / "ground_truth" / "targets.csv").read_text()
    got = client.post(f"/api/recordings/{rid}/targets/import", json={"csv": targets_csv, "name": "targets.csv"})
    assert got.status_code == 200, got.text
    assert len(got.json()) == 10 and not any(t["located"] for t in got.json())
    clicks = _clicks(office, client.store, rid)
    for t in got.json():
        x, y, z = clicks[t["name"]]
        r = client.patch(f"/api/targets/{t['id']}", json={"x": x, "y": y, "z": z}, headers={"X-Slamdesk-User": "sam"})
        assert r.status_code == 200 and r.json()["located"], r.text
    names = sorted(clicks)
    for a, b in itertools.combinations(names, 2):
        assert client.post(f"/api/recordings/{rid}/spans", json={"a": a, "b": b}).status_code == 201
    spans = client.get(f"/api/recordings/{rid}/spans").json()
    assert len(spans) == 45 and all(s["reference_source"] == "surveyed" for s in spans)
    errors = np.array([s["error_m"] for s in spans])
    assert np.abs(errors).max() < 0.05 and np.sqrt(np.mean(errors ** 2)) < 0.025, errors
    within = int((np.abs(errors) <= 0.05).sum())
    assert within == 45
    report = client.get(f"/api/recordings/{rid}/report").json()
    assert report["summary"]["passed"] == within and report["summary"]["failed"] == 45 - within
    assert report["summary"]["all_within_tolerance"] == (within == 45)
    assert report["graph_version"] == spans[0]["graph_version"] == 1
    assert report["loops"]["auto_accepted"] >= 5 and len(report["loop_edges"]) >= 5
    rows = list(csv.DictReader(io.StringIO(client.get(f"/api/recordings/{rid}/report.csv").text)))
    rows = [r for r in rows if not r["name"].startswith("#")]
    assert len(rows) == 45
    assert float(rows[0]["error_m"]) == pytest.approx(spans[0]["error_m"], abs=1e-4)
    page = client.get(f"/api/recordings/{rid}/report.html").text
    verdict = "all spans within the tolerance" if within == 45 else f"{45 - within} span(s) outside the tolerance"
    assert verdict in page and "data:image/png;base64," in page
    embedded = json.loads(re.search(r'<script type="application/json" id="report">(.*?)</script>', page, re.S)
                          .group(1).replace("&quot;", '"').replace("&#x27;", "'").replace("&amp;", "&")
                          .replace("&lt;", "<").replace("&gt;", ">"))
    assert embedded["summary"]["rmse_m"] == pytest.approx(report["summary"]["rmse_m"])
    # the PDF, read back by another library (pypdf): the verdict, the numbers, every span, the map
    import pypdf

    pdf = client.get(f"/api/recordings/{rid}/report.pdf")
    assert pdf.headers["content-type"] == "application/pdf" and pdf.content.startswith(b"%PDF-")
    doc = pypdf.PdfReader(io.BytesIO(pdf.content))
    text = " ".join(p.extract_text() for p in doc.pages)
    assert verdict[1:] in text and f"RMSE {report['summary']['rmse_m']:.4f} m" in text
    assert all(f"{s['target_a']}-{s['target_b']}" in text for s in spans)
    assert f"{spans[0]['error_m']:+.4f}" in text
    assert sum(len(p.images) for p in doc.pages) == 1 and doc.metadata.title.startswith("Accuracy report")
    with client.store.session() as s:
        ev = s.scalars(select(m.Event).where(m.Event.entity == "target", m.Event.action == "update")).all()
        assert len(ev) == 10 and ev[0].actor == "sam"


def test_survey_api_refuses_bad_requests(client):
    rid = client.rid
    assert client.post(f"/api/recordings/{rid}/targets", json={"name": "A", "x": 1.0}).status_code == 422
    assert client.post(f"/api/recordings/{rid}/targets", json={"name": "C", "role": "control"}).status_code == 422
    assert client.post(f"/api/recordings/{rid}/targets", json={"name": "A", "x": 1.0, "y": 2.0}).status_code == 201
    assert client.post(f"/api/recordings/{rid}/targets", json={"name": "A", "x": 1.0, "y": 2.0}).status_code == 409
    assert client.post("/api/recordings/999/targets", json={"name": "B"}).status_code == 404
    bad = client.post(f"/api/recordings/{rid}/targets/import", json={"csv": "T1,1,2\n", "name": "t.csv"})
    assert bad.status_code == 422 and "t.csv, line 1" in bad.text
    assert client.post(f"/api/recordings/{rid}/spans", json={"a": "A", "b": "A"}).status_code == 422
    r = client.post(f"/api/recordings/{rid}/spans", json={"a": "A", "b": "nope"})
    assert r.status_code == 422 and "no target named 'nope'" in r.text
    assert client.patch("/api/targets/999", json={"name": "x"}).status_code == 404
    assert client.delete("/api/spans/999").status_code == 404
    # a span typed by hand, its reference changed, deleted with its target
    client.post(f"/api/recordings/{rid}/targets", json={"name": "B", "x": 4.0, "y": 6.0, "z": 0.0})
    span = client.post(f"/api/recordings/{rid}/spans", json={"a": "A", "b": "B", "reference": 5.01}).json()
    assert span["distance_3d_m"] == pytest.approx(5.0, abs=1e-9) and span["error_m"] == pytest.approx(-0.01)
    upd = client.patch(f"/api/spans/{span['id']}", json={"reference": 5.2}).json()
    assert upd["passed"] is False and upd["reference_source"] == "typed"
    tid = next(t["id"] for t in client.get(f"/api/recordings/{rid}/targets").json() if t["name"] == "B")
    assert client.delete(f"/api/targets/{tid}").status_code == 204
    assert client.get(f"/api/recordings/{rid}/spans").json() == []
    with client.store.session() as s:
        ev = s.scalars(select(m.Event).where(m.Event.entity == "target", m.Event.action == "delete")).one()
        assert ev.details["spans"][0]["reference"] == 5.2  # what was deleted is kept in the event


def test_control_points_put_the_map_in_the_survey_frame(client, office):
    """Three targets as control points (their surveyed coordinates in the world frame), the rest
    as check points: after re-optimising, the map is in the survey frame and the check points
    sit within a few cm of their surveyed positions; the check points never entered the graph."""
    rid = client.rid
    text = (office / "ground_truth" / "targets.csv").read_text().splitlines()
    header, rows = text[0], text[1:]
    marked = [r + (",control" if i in (0, 4, 7) else ",check") for i, r in enumerate(rows)]
    got = client.post(f"/api/recordings/{rid}/targets/import", json={"csv": "\n".join([header, *marked])}).json()
    clicks = _clicks(office, client.store, rid)
    for t in got:
        x, y, z = clicks[t["name"]]
        assert client.patch(f"/api/targets/{t['id']}", json={"x": x, "y": y, "z": z}).status_code == 200
    with client.store.session() as s:
        _, _, obs, controls = repo.load_graph_inputs(s, rid, 0.05, 0.005)
        assert len(controls) == 3 and all(c.landmark < 0 for c in controls)
    job = client.post(f"/api/recordings/{rid}/optimise").json()
    assert wait_job(client, job["id"])["status"] == "done"
    report = client.get(f"/api/recordings/{rid}/report").json()
    assert report["frame"] == "survey" and report["graph_version"] == 2
    assert report["check_points"]["count"] == 7
    assert report["check_points"]["max_m"] < 0.06, report["targets"]


def test_a_span_across_a_weak_stretch_is_not_verified_by_the_map(client):
    """A stretch of the office loop's trajectory marked weak (as the slam stage would where its
    matches failed): a span across it is "not verified by the map" in the API, the report (JSON,
    CSV, HTML) and the review queue; one beside it is verified. A reviewer marks the stretch
    checked (conditionally: a stale status is a 409), the span counts as verified, and a later
    slam run keeps the decision."""
    from slamdesk.slam.uncertainty import WeakStretch

    rid = client.rid
    with client.store.session() as s:
        _, _, poses = repo.latest_trajectory(s, rid)
        # 80 scans nearest the middle of the walk where the rig walked (3 m or more) through a place
        # it passed only once: a target there is anchored to a node of that pass, not of another one
        n = len(poses)
        along = np.r_[0.0, np.cumsum(np.hypot(*np.diff(poses[:, :2], axis=0).T))]

        def passed_once(c):
            w = poses[c - 40:c + 41, :2]
            others = poses[(along < along[c - 40] - 3.0) | (along > along[c + 40] + 3.0), :2]
            return along[c + 40] - along[c - 40] > 3.0 and \
                np.hypot(*(w[:, None] - others[None]).transpose(2, 0, 1)).min() > 1.5

        mid = next(c for c in sorted(range(100, n - 100, 10), key=lambda c: abs(c - n // 2)) if passed_once(c))
        i0, i1 = mid - 40, mid + 40
        length = float(np.hypot(*np.diff(poses[i0:i1 + 1, :2], axis=0).T).sum())
        repo.save_weak_stretches(s, rid, [WeakStretch(i0, i1, ["failed_match"], length, None, None, 0.8, 0.02)])
        s.commit()
    p = poses[(i0 + i1) // 2, :2]
    t = poses[i1, :2] - poses[i0, :2]
    t /= np.linalg.norm(t)
    n = np.array([-t[1], t[0]])
    where = {"A": p - 2 * t, "B": p + 2 * t, "C": p + 6 * n - t, "D": p + 6 * n + t}
    for name, xy in where.items():
        r = client.post(f"/api/recordings/{rid}/targets", json={"name": name, "x": float(xy[0]), "y": float(xy[1])})
        assert r.status_code == 201, r.text
    for a, b in (("A", "B"), ("C", "D")):
        assert client.post(f"/api/recordings/{rid}/spans", json={"a": a, "b": b, "reference": 4.0}).status_code == 201
    weak = client.get(f"/api/recordings/{rid}/weak-stretches").json()
    assert len(weak) == 1 and weak[0]["status"] == "open" and len(weak[0]["path"]) >= 2
    assert "landmark" in weak[0]["advice"] and weak[0]["explanation"][0].startswith("the scans did not match")
    sid = weak[0]["id"]
    spans = {x["name"]: x for x in client.get(f"/api/recordings/{rid}/spans").json()}
    assert spans["A-B"]["verified_by_map"] is False and spans["A-B"]["weak_stretches"] == [sid]
    assert spans["C-D"]["verified_by_map"] is True and spans["C-D"]["weak_stretches"] == []
    report = client.get(f"/api/recordings/{rid}/report").json()
    assert report["summary"]["not_verified_by_map"] == 1 and [w["id"] for w in report["weak_stretches"]] == [sid]
    assert f"# weak stretch {sid} (open)" in client.get(f"/api/recordings/{rid}/report.csv").text
    page = client.get(f"/api/recordings/{rid}/report.html").text
    assert "Where the map is unsure" in page and f"not verified (weak {sid})" in page
    # the decision: conditional on what the reviewer saw
    body = {"status": "checked", "expected_status": "open", "note": "control point T7 placed"}
    r = client.post(f"/api/weak-stretches/{sid}/decision", json=body, headers={"X-Slamdesk-User": "quinn"})
    assert r.status_code == 200 and r.json()["status"] == "checked" and r.json()["decided_by"] == "quinn"
    assert client.post(f"/api/weak-stretches/{sid}/decision", json=body).status_code == 409
    spans = {x["name"]: x for x in client.get(f"/api/recordings/{rid}/spans").json()}
    assert spans["A-B"]["verified_by_map"] is True
    # the machine's stretches are replaced by a new slam run; the reviewer's decision stays, and
    # a new stretch over the same scans is covered by it
    with client.store.session() as s:
        repo.save_weak_stretches(s, rid, [WeakStretch(i0 + 5, i1, ["unconstrained"], length, 0.0, 0.1)])
        s.commit()
        rows = repo.load_weak_stretches(s, rid)
        assert [(r.id, r.status, r.decided_by) for r in rows] == [(sid, "checked", "quinn")]
        ev = s.scalars(select(m.Event).where(m.Event.entity == "weak_stretch")).all()
        assert [(e.action, e.actor) for e in ev] == [("stretch_checked", "quinn")]
