"""The viewer's scene from the store, its picking, and its measure tool saving a span through the
survey API's functions (the browser side is frontend/tests/test_viewer.py)."""

from __future__ import annotations

import socket
import time

import numpy as np
import pytest

from slamdesk import edits
from slamdesk.cloud import Cloud
from slamdesk.store import Store
from slamdesk.viewer import MapViewer, allocate_points, load_scene, pick, tile_cloud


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


def test_the_cloud_in_tiles_shares_its_budget_by_distance_from_the_eye():
    rng = np.random.default_rng(0)
    xyz = np.c_[rng.uniform(0, 80, 40_000), rng.uniform(0, 16, 40_000), rng.uniform(0, 3, 40_000)]
    c = _cloud(xyz)
    c.coloured[:20_000] = False
    tiles = tile_cloud(c, size=8.0)
    assert len(tiles.points) == 20 and tiles.counts.sum() == len(xyz)  # 10 x 2 tiles, every point once
    back = np.vstack([p.astype(np.float64) + tiles.origin for p in tiles.points])
    assert np.allclose(np.sort(back[:, 0]), np.sort(xyz[:, 0]), atol=1e-5)  # float32 offsets: 10 um
    assert all(p.dtype == np.float32 for p in tiles.points)
    grey = np.vstack(tiles.colours) == 128
    assert 15_000 < grey.all(axis=1).sum() < 25_000  # uncoloured points grey, never black
    # the whole cloud fits: every point; no eye yet: the same fraction of every tile
    assert (allocate_points(tiles.counts, tiles.centres, None, 10**6) == tiles.counts).all()
    even = allocate_points(tiles.counts, tiles.centres, None, 4_000)
    assert 3_900 <= even.sum() <= 4_000 and np.ptp(even / tiles.counts) < 0.01
    # an eye at one end: the near tiles get far more of the budget, the total stays within it
    near_end = allocate_points(tiles.counts, tiles.centres, [2.0, 8.0, 1.7], 4_000)
    assert 3_900 <= near_end.sum() <= 4_000
    frac = near_end / tiles.counts
    x = tiles.centres[:, 0]
    assert frac[x < 16].min() > 5 * frac[x > 64].max()
    # each tile's prefix is an even sample of it: the first tenth spans the tile
    p0 = tiles.points[0][: len(tiles.points[0]) // 10]
    assert np.ptp(p0[:, 0]) > 7.0 and np.ptp(p0[:, 1]) > 7.0


def test_the_viewer_scene_and_a_measured_span(office_data):
    store = Store(office_data)
    scene = load_scene(store, 1)
    assert scene.graph_version == 1 and len(scene.submaps) >= 2 and len(scene.edges["accepted"]) >= 5
    assert scene.cloud_total > 1_000_000 and scene.cloud_tiles.counts.sum() == scene.cloud_total
    assert max(np.abs(p).max() for p in scene.cloud_tiles.points) < 50  # local frame
    assert scene.submaps[0].rgba.shape[2] == 4
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    v = MapViewer(store, port=port, max_cloud_points=20_000, follow_s=None)
    try:
        assert v.port == port and v.handles["cloud"] and v.handles["sub-maps"]
        assert sum(v.update_detail(None).values()) <= 20_000
        # the camera goes to one end of the map: the detail follows it there
        tiles = v.scene.cloud_tiles
        eye = tiles.centres[np.argmin(tiles.centres[:, 0])] + [0, 0, 1.5]
        shown = v.update_detail(eye)
        assert sum(shown.values()) <= 20_000 and "of" in v.status.content
        d = np.linalg.norm(tiles.centres - eye, axis=1)
        near, far = int(np.argmin(d)), int(np.argmax(d))
        assert shown[near] / tiles.counts[near] > 3 * shown.get(far, 0) / tiles.counts[far]
        assert v.add_measure_point([1.0, 1.0, 0.0]) is None
        got = v.add_measure_point([4.0, 5.0, 1.2])
        assert got["horizontal_m"] == pytest.approx(5.0) and got["distance_3d_m"] == pytest.approx(np.hypot(5, 1.2))
        span = v.save_measurement("door to pillar")
        assert span["name"] == "door to pillar" and span["distance_3d_m"] == pytest.approx(got["distance_3d_m"])
        # a weak stretch in the store: a refresh draws it along the trajectory, in its own layer
        from slamdesk.slam.uncertainty import WeakStretch
        from slamdesk.store import repo

        with store.session() as s:
            repo.save_weak_stretches(s, 1, [WeakStretch(100, 300, ["unconstrained"], 6.0, 0.0, 0.1)])
            s.commit()
        v.show(1)  # a refresh shows the two new targets
        assert len(v.handles["targets"]) == 4  # a marker and a label each
        assert len(v.handles["weak stretches"]) == 1 and len(v.scene.weak[0][2]) == 201
        np.testing.assert_allclose(v.scene.weak[0][2], v.scene.trajectory[100:301, :2])
        walls = v.scene.submaps[1].rgba[..., 3] == 255
        assert walls.any() and (v.scene.submaps[1].rgba[walls, :3] != 0).any()  # the sub-map's colour
        v.submap_colours.value = False  # occupancy grey: walls black
        walls = v.scene.submaps[1].rgba[..., 3] == 255
        assert walls.any() and (v.scene.submaps[1].rgba[walls, :3] == 0).all()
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
    v = MapViewer(store, port=port, follow_s=None)
    try:
        assert "no trajectory yet" in v.status.content and "when its job has finished" in v.status.content
        v.refresh()
        assert v.scene is None and v.sync() is None  # nothing changed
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
    v = MapViewer(store, port=port, max_cloud_points=10_000, follow_s=None)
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
        # a decision made elsewhere (the dashboard) redraws the viewer, the candidate under review kept
        assert v.sync() is None
        v.queue_filter.value = "all"
        v.load_queue()
        v.select_candidate(queue[2])
        with store.session() as s:
            edits.decide_loop(s, queue[0], "reject", "ana", expected_status="accepted", reason="not the same door")
        assert v.sync() == "recording 1 changed elsewhere: redrawn" and v.sync() is None
        assert v._queue[queue[0]] == "rejected" and v.candidate.value == str(queue[2])
        assert len(v.scene.edges["rejected"]) == 2 and v.handles["rejected loops"]
        # a job that finishes on the shown recording brings its new state up
        with store.session() as s:
            s.add(m.Job(project_id=1, recording_id=1, stages=["optimise"], finished_stages=["optimise"], status="done",
                        created_by="ana"))
        assert v.sync() == "recording 1 processed: shown"
    finally:
        v.stop()


def test_landmarks_and_a_reoptimisation_in_the_viewer(office_data):
    """Place a landmark with a click in one sub-map and one in another (each shown alone), make it
    a control point, move it, delete it, undo each step; re-optimise from the viewer and see the
    progress, the new graph version and how far the trajectory moved; focus on a candidate."""
    from sqlalchemy import select

    from slamdesk.jobs import Worker
    from slamdesk.store import models as m

    store = Store(office_data)
    with socket.socket() as so:
        so.bind(("127.0.0.1", 0))
        port = so.getsockname()[1]
    v = MapViewer(store, port=port, max_cloud_points=10_000, follow_s=None)
    worker = Worker(store, poll_s=0.2).start()
    try:
        first, last = v.lm_submap_a.value, v.lm_submap_b.value
        assert first == "0" and int(last) >= 1
        v.reviewer.value = "lee"
        v.start_placing()
        shown = [h.visible for h in v.handles["sub-maps"]]
        assert sum(shown) == 1 and shown[0]  # only the first sub-map while clicking in it
        p = v.scene.nodes[len(v.scene.nodes) // 2][:2] + [0.5, 0.2]
        v.add_landmark_click([*p, 0.0])
        shown = [h.visible for h in v.handles["sub-maps"]]
        assert sum(shown) == 1 and shown[int(last)]
        v.add_landmark_click([*p, 0.0])
        assert all(h.visible for h in v.handles["sub-maps"]) and not v.lm_save.disabled
        v.lm_name.value = "column"
        lm = v.save_landmark()
        assert [o["submap_index"] for o in lm["observations"]] == [0, int(last)]
        assert lm["created_by"] == "lee" and v.lm_select.value == f"{lm['id']}: column (virtual)"
        assert any(h.name == f"/landmarks/{lm['id']}" for h in v.handles["landmarks"])

        def row():
            with store.session() as s:
                x = s.get(m.Landmark, lm["id"])
                return x.kind, x.surveyed_x, x.deleted, [(o.node_index, o.x_local, o.y_local) for o in x.observations]

        placed = row()
        v.set_surveyed((float(p[0]), float(p[1]), 0.0))
        assert row()[:2] == ("control", float(p[0])) and v.lm_select.value.endswith("(control)")
        assert v.undo() == "change of landmark column" and row() == placed
        v.start_placing()
        v.add_landmark_click([*(p + 1.0), 0.0])
        v.add_landmark_click([*(p + 1.0), 0.0])
        v.move_landmark()
        assert row()[3] != placed[3]
        v.undo()
        assert row() == placed
        v.delete_landmark()
        assert row()[2] is True and not any(h.name == f"/landmarks/{lm['id']}" for h in v.handles["landmarks"])
        v.undo()
        assert row() == placed and v.undo_button.label == "Undo new landmark column"  # the steps before it remain
        # re-optimise from the viewer, with the landmark
        job_id = v.reoptimise()
        assert v.optimise_button.disabled and v.progress.visible
        deadline = time.monotonic() + 300
        early = None  # what the viewer said while the job still ran, once it showed graph version 2
        while v.optimise_button.disabled and time.monotonic() < deadline:
            if early is None and "Graph version 2 shown; the cloud is the last one" in v.job_text.content:
                early = v.scene.graph_version
            time.sleep(0.2)
        assert early == 2  # the new map came up when the optimise stage had committed it, before the cloud
        with store.session() as s:
            job = s.get(m.Job, job_id)
            assert (job.status, job.created_by, job.stages) == ("done", "lee", ["optimise", "cloud"]), job.error
            assert s.scalars(select(m.Trajectory.version).order_by(m.Trajectory.version.desc())).first() == 2
        assert v.scene.graph_version == 2 and v.job_text.content.startswith("Graph version 1 -> 2: the trajectory moved")
        assert v.scene.previous[0] == 1 and v.handles["previous trajectory"] and v.handles["cloud"]
        # the dashboard's "open on the selected candidate"
        with store.session() as s:
            cand = s.scalars(select(m.LoopCandidate).where(m.LoopCandidate.status == "accepted")).first()
        at = v.focus(1, candidate_id=cand.id)
        assert v.candidate.value == str(cand.id) and len(at["at"]) == 2
        with pytest.raises(Exception, match="not found"):
            v.focus(1, candidate_id=99_999)
    finally:
        worker.stop()
        v.stop()


def test_the_viewer_shows_the_map_a_running_job_has_made_so_far(tmp_path):
    """A job mapping (its preview in the store, as the slam stage writes it) appears in the
    viewer's Processing folder, is renewed when a newer one is drawn, and is hidden when the job
    ends."""
    import cv2
    from slamdesk.store import models as m

    store = Store(tmp_path / "data")
    img = np.full((60, 80, 3), 205, np.uint8)
    img[10:50, 10] = 0
    png = cv2.imencode(".png", img)[1].tobytes()
    with store.session() as s:
        p = m.Project(name="p", description="")
        s.add(p)
        s.flush()
        job = m.Job(project_id=p.id, stages=["import", "slam"], status="running", stage="slam")
        s.add(job)
        s.flush()
        s.add(m.JobPreview(job_id=job.id, png=png, scans=120, total=900))
        job_id = job.id
    with socket.socket() as so:
        so.bind(("127.0.0.1", 0))
        port = so.getsockname()[1]
    v = MapViewer(store, port=port, follow_s=None)
    try:
        assert v.follow_preview() == f"job {job_id}: the map so far shown"
        folder, text, image = v._preview
        assert folder.visible and "scan 120 of 900" in text.content and image.image.shape == (60, 80, 3)
        assert v.follow_preview() is None  # nothing newer
        img2 = np.full((90, 120, 3), 205, np.uint8)
        with store.session() as s:
            row = s.get(m.JobPreview, job_id)
            row.png, row.scans, row.at = cv2.imencode(".png", img2)[1].tobytes(), 400, m.utcnow()
        assert v.follow_preview() is not None and image.image.shape == (90, 120, 3) and "scan 400" in text.content
        with store.session() as s:
            s.get(m.Job, job_id).status = "done"
        assert v.follow_preview() == "no job is mapping: preview hidden" and not folder.visible
    finally:
        v.stop()
