"""The viewer's scene from the store, its picking, and its measure tool saving a span through the
survey API's functions (the browser side is frontend/tests/test_viewer.py)."""

from __future__ import annotations

import socket

import numpy as np
import pytest

from slamdesk.cloud import Cloud
from slamdesk.store import Store
from slamdesk.viewer import MapViewer, level_of_detail, load_scene, pick


def _cloud(xyz):
    n = len(xyz)
    return Cloud(np.asarray(xyz, float), np.full((n, 3), 200, np.uint8), np.ones(n, bool), np.zeros(n, np.int32),
                 np.zeros(n, np.int32))


def test_a_click_picks_the_nearest_cloud_point_along_the_ray_else_the_floor():
    cloud = _cloud([[5.0, 0.01, 1.0], [8.0, 0.0, 1.0], [5.0, 2.0, 1.0]])
    xyz, where = pick([0, 0, 1.0], [1, 0, 0], cloud)
    assert where == "cloud" and np.allclose(xyz, [5.0, 0.01, 1.0])  # the nearer of the two on the ray
    xyz, where = pick([0, 0, 2.0], [1, 0, -1], cloud)
    assert where == "ground" and np.allclose(xyz, [2.0, 0.0, 0.0])
    with pytest.raises(ValueError):
        pick([0, 0, 2.0], [1, 0, 0.5], None)  # up, away from the floor


def test_level_of_detail_is_an_even_sample_with_uncoloured_points_grey():
    c = _cloud(np.random.default_rng(0).normal(size=(10_000, 3)))
    c.coloured[:5000] = False
    pts, cols = level_of_detail(c, 1000)
    assert len(pts) == 1000 and 300 < (cols == 128).all(axis=1).sum() < 700


def test_the_viewer_scene_and_a_measured_span(office_data):
    store = Store(office_data)
    scene = load_scene(store, 1, max_cloud_points=20_000)
    assert scene.graph_version == 1 and len(scene.submaps) >= 2 and len(scene.edges["accepted"]) >= 5
    assert scene.cloud_points.dtype == np.float32 and len(scene.cloud_points) == 20_000
    assert scene.cloud_total > 1_000_000 and np.abs(scene.cloud_points).max() < 50  # local frame
    assert scene.submaps[0].rgba.shape[2] == 4
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    v = MapViewer(store, port=port, max_cloud_points=20_000)
    try:
        assert v.port == port and v.handles["cloud"] and v.handles["sub-maps"]
        assert v.add_measure_point([1.0, 1.0, 0.0]) is None
        got = v.add_measure_point([4.0, 5.0, 1.2])
        assert got["horizontal_m"] == pytest.approx(5.0) and got["distance_3d_m"] == pytest.approx(np.hypot(5, 1.2))
        span = v.save_measurement("door to pillar")
        assert span["name"] == "door to pillar" and span["distance_3d_m"] == pytest.approx(got["distance_3d_m"])
        v.show(1)  # a refresh shows the two new targets
        assert len(v.handles["targets"]) == 4  # a marker and a label each
    finally:
        v.stop()


def test_a_recording_without_a_map_yet_does_not_stop_the_viewer(tmp_path):
    from slamdesk.store import models as m

    store = Store(tmp_path / "data")
    with store.session() as s:
        p = m.Project(name="p", description="")
        s.add(p)
        s.flush()
        s.add(m.Recording(project_id=p.id, name="r", source_path="x", source_format="folder", folder="recordings/r",
                          summary={}))
    with socket.socket() as so:
        so.bind(("127.0.0.1", 0))
        port = so.getsockname()[1]
    v = MapViewer(store, port=port)
    try:
        assert "no trajectory yet" in v.status.content and "Refresh" in v.status.content
        v.refresh()
        assert v.scene is None
    finally:
        v.stop()


def test_loop_review_in_the_viewer(office_data):
    """The viewer's review panel: the queue of pending candidates with the overlay; approve one
    and reject another (a reason required) as the named reviewer, through the API's function; a
    candidate decided meanwhile elsewhere is a conflict and nothing is overwritten."""
    from sqlalchemy import select, update

    from slamdesk.store import models as m

    store = Store(office_data)
    with store.session() as s:
        s.execute(update(m.LoopCandidate).values(status="pending", decided_by=None))  # a fresh queue
    with socket.socket() as so:
        so.bind(("127.0.0.1", 0))
        port = so.getsockname()[1]
    v = MapViewer(store, port=port, max_cloud_points=10_000)
    try:
        queue = v.load_queue()
        assert len(queue) >= 3 and v.candidate.value == str(queue[0])
        assert "nodes" in v.candidate_text.content and v.candidate_image.image.shape[1] > 500
        assert v.camera_images.image.shape[0] > 100  # both camera images, one above the other
        v.reviewer.value = "kim"
        assert v.decide("approve") == {"id": queue[0], "status": "accepted", "decided_by": "kim"}
        assert v.candidate.value == str(queue[1])  # the next one comes up
        v._decide("reject")  # no reason: refused, shown, nothing changed
        assert "a rejection needs a reason" in v.candidate_text.content
        with store.session() as s:
            assert s.get(m.LoopCandidate, queue[1]).status == "pending"
            # someone else decides the shown candidate meanwhile
            s.execute(update(m.LoopCandidate).where(m.LoopCandidate.id == queue[1]).values(status="accepted",
                                                                                              decided_by="ana"))
        with pytest.raises(Exception, match="accepted by ana"):
            v.decide("reject", "walls doubled")
        v.select_candidate(queue[2])
        assert v.decide("reject", "walls doubled")["status"] == "rejected"
        with store.session() as s:
            rows = {c.id: (c.status, c.decided_by) for c in s.scalars(select(m.LoopCandidate))}
        assert rows[queue[0]] == ("accepted", "kim") and rows[queue[1]] == ("accepted", "ana")
        assert rows[queue[2]] == ("rejected", "kim")
    finally:
        v.stop()
