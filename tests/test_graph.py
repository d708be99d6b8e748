"""The pose graph (GTSAM): robust loop edges, virtual landmarks, control points, and the per-scan
correction; on the simulated office loop against its ground truth."""

from __future__ import annotations

import math

import numpy as np
import pytest
from sqlalchemy import select

from slamdesk.graph import ControlPoint, GraphEdge, GraphOptions, LandmarkObservation, correct_scan_poses, optimise
from slamdesk.recording import read_recording
from slamdesk import se2
from slamdesk.store import Store, repo
from slamdesk.store import models as m


def _truth(office):
    gt = read_recording(office).ground_truth
    return se2.compose(se2.inverse(gt.poses[0]), gt.poses)


def _drifting_graph(truth: np.ndarray, seed: int = 0):
    """Nodes every 0.25 m along the true trajectory and odometry edges that drift the way wheel
    odometry does (a heading bias per metre, plus noise): the graph's initial estimate is the
    dead-reckoned chain."""
    rng = np.random.default_rng(seed)
    idx = [0]
    for k in range(1, len(truth)):
        if np.hypot(*(truth[k, :2] - truth[idx[-1], :2])) >= 0.25:
            idx.append(k)
    idx = np.array(idx)
    nodes_true = truth[idx]
    edges, est = [], [nodes_true[0]]
    info = np.diag([1 / 0.02 ** 2, 1 / 0.02 ** 2, 1 / math.radians(0.5) ** 2])
    for i in range(len(idx) - 1):
        d = se2.between(nodes_true[i], nodes_true[i + 1])
        dist = math.hypot(d[0], d[1])
        noisy = d + np.array([rng.normal(0, 0.005), rng.normal(0, 0.005),
                              math.radians(0.3) * dist + rng.normal(0, math.radians(0.1))])
        edges.append(GraphEdge(i, i + 1, noisy, info))
        est.append(se2.compose(est[-1], noisy))
    return idx, nodes_true, {i: p for i, p in enumerate(est)}, edges


def _errors(poses: dict, nodes_true: np.ndarray) -> np.ndarray:
    est = np.stack([poses[i] for i in range(len(nodes_true))])
    return np.hypot(*(est[:, :2] - nodes_true[:, :2]).T)


def _observe(nodes_true, node, feature, rng, sigma=0.02):
    local = se2.between(nodes_true[node], np.array([*feature, 0.0]))[:2]
    return LandmarkObservation(0, node, local + rng.normal(0, sigma, 2))


def test_virtual_landmarks_pull_two_submaps_together(office):
    """The office loop dead-reckoned with a drifting odometry ends metres from its start; two
    features clicked in the first and in the last sub-map (the start and the end of the loop
    see the same corridor) pull the end back, and the whole loop with it."""
    truth = _truth(office)
    idx, nodes_true, initial, edges = _drifting_graph(truth)
    # the node of the second pass nearest to the start: where the loop closes
    first = 0
    half = len(idx) // 2
    last = half + int(np.argmin(np.hypot(*(nodes_true[half:, :2] - nodes_true[first, :2]).T)))
    assert np.hypot(*(nodes_true[last, :2] - nodes_true[first, :2])) < 0.3
    drifted = optimise(initial, edges)
    err0 = _errors(drifted.poses, nodes_true)
    assert err0[last] > 0.5  # the drift this test removes
    rng = np.random.default_rng(1)
    features = [se2.compose(nodes_true[first], [2.0, 1.2, 0])[:2], se2.compose(nodes_true[first], [3.0, -1.0, 0])[:2]]
    obs = []
    for lid, f in enumerate(features):
        for node in (first, last):
            o = _observe(nodes_true, node, f, rng)
            o.landmark = lid
            obs.append(o)
    fixed = optimise(initial, edges, obs)
    err1 = _errors(fixed.poses, nodes_true)
    assert err1[last] < 0.08, err1[last]
    loop = slice(first, last + 1)
    assert err1[loop].max() < err0[loop].max() / 3, (err1[loop].max(), err0[loop].max())
    for lid, f in enumerate(features):  # the landmarks land on the features
        assert np.linalg.norm(fixed.landmarks[lid] - f) < 0.05
    assert max(fixed.landmark_residuals.values()) < 0.05


def test_control_points_fix_the_map_frame(office):
    """Surveyed coordinates typed in for three landmarks put the map in the survey's frame."""
    truth = _truth(office)
    idx, nodes_true, initial, edges = _drifting_graph(truth, seed=2)
    survey = np.array([10.0, -5.0, math.radians(30)])  # the survey frame, seen from the map frame
    rng = np.random.default_rng(3)
    obs, controls = [], []
    for lid, node in enumerate([0, len(idx) // 3, 2 * len(idx) // 3]):
        f = se2.compose(nodes_true[node], [1.5, 0.8, 0])[:2]
        o = _observe(nodes_true, node, f, rng)
        o.landmark = lid
        obs.append(o)
        controls.append(ControlPoint(lid, se2.between(survey, np.array([*f, 0.0]))[:2], 0.005))
    res = optimise(initial, edges, obs, controls)
    for c in controls:
        assert np.linalg.norm(res.landmarks[c.landmark] - c.xy) < 0.03
    # every node is where the survey frame has it, up to the drift left between the controls
    expect = se2.between(survey, nodes_true)
    got = np.stack([res.poses[i] for i in range(len(idx))])
    err = np.hypot(*(got[:, :2] - expect[:, :2]).T)
    free = optimise(initial, edges)  # without the controls: the map frame is the first node's
    err_free = np.hypot(*(np.stack([free.poses[i] for i in range(len(idx))])[:, :2] - expect[:, :2]).T)
    assert np.median(err) < 0.3 and np.median(err_free) > 5, (np.median(err), np.median(err_free))


@pytest.fixture(scope="module")
def office_graph(office_map):
    store = Store(office_map, url=f"sqlite:///{(office_map / 'project.sqlite').as_posix()}")
    with store.session() as s:
        rid = s.scalars(select(m.Recording.id)).one()
        nodes, edges, obs, controls = repo.load_graph_inputs(s, rid, 0.05, 0.005)
    return nodes, edges


def test_robust_kernel_down_weights_a_wrong_loop(office_graph):
    """A wrong loop (2 m and 20 degrees off) between two nodes of the real graph: the Cauchy kernel
    leaves the map where the right loops put it; without a kernel the map bends."""
    nodes, edges = office_graph
    poses = {n.index: n.pose for n in nodes}
    n = len(nodes)
    assert sum(e.kind == "loop" for e in edges) >= 3
    a, b = n // 4, 3 * n // 4
    true_delta = se2.between(poses[a], poses[b])
    wrong = GraphEdge(a, b, true_delta + np.array([2.0, -1.0, math.radians(20)]), np.diag([2500, 2500, 1e4]),
                      "loop", ref=999)
    good = optimise(poses, edges)
    robust = optimise(poses, edges + [wrong], opts=GraphOptions(robust_kernel="cauchy"))
    plain = optimise(poses, edges + [wrong], opts=GraphOptions(robust_kernel="none"))

    def shift(res):
        return max(np.hypot(*(res.poses[i][:2] - good.poses[i][:2])) for i in poses)

    # a wrong edge still pulls a little (the kernel's influence falls as 1/residual), on a loop
    # held by a long chain of odometry edges
    assert shift(robust) < 0.15 and shift(plain) > 5 * shift(robust), (shift(robust), shift(plain))
    r = next(r for r in robust.residuals if r.ref == 999)
    assert r.weight < 0.01 and r.translation > 1.5  # QA sees the edge that fights the others
    assert all(r.weight > 0.3 for r in robust.residuals if r.kind == "loop" and r.ref != 999)


def test_scan_poses_follow_their_nodes():
    """Scans between two nodes take the nodes' corrections, interpolated; a rigid move of every
    node moves every scan rigidly."""
    scans = np.stack([np.linspace(0, 4, 9), np.zeros(9), np.zeros(9)], 1)
    node_scans = np.array([0, 4, 8])
    before = scans[node_scans]
    move = np.array([1.0, 2.0, math.radians(90)])
    after = se2.compose(move, before)
    out = correct_scan_poses(scans, node_scans, before, after)
    assert np.allclose(out, se2.compose(move, scans), atol=1e-9)
    # only the last node moves up by 1 m: the scan halfway between nodes 1 and 2 moves 0.5 m
    after = before.copy()
    after[2, 1] += 1.0
    out = correct_scan_poses(scans, node_scans, before, after)
    assert out[6, 1] == pytest.approx(0.5) and out[2, 1] == pytest.approx(0.0)


def test_an_approved_loop_is_trusted_in_full(office):
    """A right loop with a correction of metres: behind the robust kernel it looks like an
    outlier and is ignored; approved by a reviewer (robust=False) it closes the loop."""
    truth = _truth(office)
    idx, nodes_true, initial, edges = _drifting_graph(truth)
    half = len(idx) // 2
    last = half + int(np.argmin(np.hypot(*(nodes_true[half:, :2] - nodes_true[0, :2]).T)))
    info = np.diag([1 / 0.02 ** 2, 1 / 0.02 ** 2, 1 / math.radians(0.5) ** 2])
    loop = GraphEdge(0, last, se2.between(nodes_true[0], nodes_true[last]), info, "loop", ref=1)
    auto = optimise(initial, edges + [loop])
    loop.robust = False
    approved = optimise(initial, edges + [loop])
    assert _errors(auto.poses, nodes_true)[last] > 1.0
    assert _errors(approved.poses, nodes_true)[last] < 0.1
    assert next(r for r in approved.residuals if r.ref == 1).weight == 1.0


def test_trajectory_change_between_two_versions():
    from slamdesk.graph import trajectory_change

    t = np.arange(5.0)
    before = np.c_[t, np.zeros(5), np.full(5, np.pi - 0.01)]
    after = before + [0.0, 0.03, 0.0]
    after[4] += [0.4, -0.3, 0.02]  # the last scan moves 0.5 m and turns across +-pi
    after[:, 2] = (after[:, 2] + np.pi) % (2 * np.pi) - np.pi
    c = trajectory_change(t, before, t, after)
    np.testing.assert_allclose(c.displacement[:4], 0.03)
    assert abs(c.displacement[4] - np.hypot(0.4, -0.27)) < 1e-12
    np.testing.assert_allclose(c.rotation, [0, 0, 0, 0, 0.02], atol=1e-12)  # not 2 pi - 0.02
    s = c.summary()
    assert s["max_at"] == [4.4, -0.27] and s["max_before"] == [4.0, 0.0] and abs(s["max_rotation_deg"] - 1.1459) < 1e-3
    # the version before sampled at other times is interpolated at the scans of the version after
    c2 = trajectory_change(t[::2], before[::2], t, after)
    np.testing.assert_allclose(c2.displacement[:3], 0.03, atol=1e-9)
    assert trajectory_change(t[:0], before[:0], t, after).summary()["scans"] == 0


def test_control_points_stretch_a_corridor_where_the_scans_did_not_fix_it():
    """40 edges of 0.25 m along x; in the middle 20 the scans left x unfixed (LiDAR odometry
    stalled there: they were really 0.275 m). Two control points 10.5 m apart say so. With the
    weak axis on those edges (keyframes.odometry_edges) the graph puts the missing 0.5 m where
    the odometry was never measured and keeps the measured edges as they were; without it the
    error is spread over every edge."""
    from slamdesk.config import KeyframeConfig
    from slamdesk.slam.keyframes import odometry_edges
    from slamdesk.slam.result import Node

    cfg = KeyframeConfig()
    n = 41
    nodes = [Node(i, i, float(i), np.array([0.25 * i, 0.0, 0.0])) for i in range(n)]
    weak = [np.array([1.0, 0.0]) if 10 <= i < 30 else None for i in range(n - 1)]
    obs = [LandmarkObservation(0, 0, np.zeros(2)), LandmarkObservation(1, n - 1, np.zeros(2))]
    controls = [ControlPoint(0, np.zeros(2), 0.005), ControlPoint(1, np.array([10.5, 0.0]), 0.005)]
    lengths = {}
    for name, axes in (("weak", weak), ("isotropic", None)):
        edges = [GraphEdge(e.node_from, e.node_to, e.delta, e.information)
                 for e in odometry_edges(nodes, cfg, weak_axes=axes)]
        res = optimise({nd.index: nd.pose for nd in nodes}, edges, obs, controls)
        xs = np.array([res.poses[i][0] for i in range(n)])
        lengths[name] = np.diff(xs)
        if axes is not None:  # the stiffer isotropic chain pulls the clicks in by 5 cm
            assert xs[-1] - xs[0] == pytest.approx(10.5, abs=0.02)
    measured = np.r_[0:10, 30:40]
    stretch = {k: (v[10:30].mean() - 0.25, v[measured].mean() - 0.25) for k, v in lengths.items()}
    # weak axes: the unmeasured edges take ~9 times what the measured ones do (their variances'
    # ratio), close to the 2.5 cm each they really missed
    assert stretch["weak"][0] > 0.021 and stretch["weak"][0] > 6 * stretch["weak"][1], stretch
    # isotropic edges: every edge the same, the measured ones 1.2 cm too long each
    assert stretch["isotropic"][0] == pytest.approx(stretch["isotropic"][1], abs=1e-4), stretch
    assert stretch["isotropic"][1] > 0.01


def test_the_residuals_are_each_edges_error_and_kernel_weight():
    """The residuals of all edges at once equal each edge's own: its error at the poses, the
    Mahalanobis length under its information, and the robust kernel's weight for robust loops."""
    from slamdesk.graph.pose_graph import _residuals

    rng = np.random.default_rng(1)
    poses = {i: rng.normal(0, 5, 3) for i in range(60)}
    edges = []
    for k in range(150):
        a, b = rng.integers(0, 60, 2)
        M = rng.normal(0, 1, (3, 3))
        edges.append(GraphEdge(int(a), int(b), rng.normal(0, 1, 3), M @ M.T + np.eye(3),
                               "loop" if k % 3 == 0 else "odometry", ref=k, robust=k % 2 == 0))
    for kernel in ("cauchy", "huber", "none"):
        got = _residuals(edges, poses, GraphOptions(robust_kernel=kernel, robust_scale=2.0))
        for e, r in zip(edges, got):
            err = se2.between(se2.compose(poses[e.node_from], e.delta), poses[e.node_to])
            maha = math.sqrt(err @ e.information @ err)
            w = 1.0
            if e.kind == "loop" and e.robust and kernel != "none":
                w = 1 / (1 + (maha / 2.0) ** 2) if kernel == "cauchy" else min(1.0, 2.0 / maha)
            assert r.mahalanobis == pytest.approx(maha, rel=1e-9) and r.weight == pytest.approx(w, rel=1e-12)
            assert r.translation == pytest.approx(math.hypot(err[0], err[1]), abs=1e-9)
            assert r.rotation_deg == pytest.approx(math.degrees(abs(err[2])), abs=1e-9)


def _reject_first_loop(s):
    """A reviewer rejects the first automatically accepted loop (in session s): the graph moves
    the scans near it. Returns (the recording's id, its config, the graph's inputs, the latest
    trajectory's times and poses)."""
    from slamdesk import edits

    cand = s.scalars(select(m.LoopCandidate).where(m.LoopCandidate.status == "accepted")
                     .order_by(m.LoopCandidate.id)).first()
    edits.decide_loop(s, cand.id, "reject", "qa-lee", "accepted", "the walls are doubled")
    rid = s.scalars(select(m.Recording.id)).one()
    cfg = repo.config_of_recording(s, rid)
    inputs = repo.load_graph_inputs(s, rid, cfg.graph.click_sigma, cfg.graph.control_sigma)
    _, t, before = repo.latest_trajectory(s, rid)
    return rid, cfg, inputs, t, before


def test_a_reoptimisation_refines_again_only_the_scans_its_graph_moved(office_data):
    """A reviewer rejects an accepted loop: the re-optimisation refines the scans its graph moved
    and leaves the others where their last refinement put them; refining every scan again gives
    the same map (the bench: bench/review_latency.py)."""
    from slamdesk.graph.reoptimise import moved_scans, reoptimise
    from slamdesk.jobs.context import load_recording_of

    store = Store(office_data)
    with store.session() as s:
        rid, cfg, inputs, t, before = _reject_first_loop(s)
    rec = load_recording_of(store, rid)
    store.close()
    every = cfg.updated({"slam.refinement.rerefine_min_shift": 0.0, "slam.refinement.rerefine_min_turn_deg": 0.0})
    runs = {}
    for name, c in (("moved", cfg), ("every", every)):
        nodes = [n.__class__(**n.__dict__) for n in inputs[0]]  # reoptimise moves the nodes in place
        runs[name] = reoptimise(rec.horizontal, nodes, *inputs[1:], before, c, first=False)
    part, full = runs["moved"], runs["every"]
    assert full.refine.scans == part.refine.scans == len(before)
    assert 0 < part.refine.refined < 0.1 * len(before) and full.refine.refined > 0.9 * len(before)
    # the scans the graph moved less than 2 mm are not refined again: they end where its correction
    # put them, bit for bit
    corrected = correct_scan_poses(before, np.array([n.scan_index for n in inputs[0]]),
                                   np.stack([n.pose for n in inputs[0]]), np.stack([n.pose for n in part.nodes]))
    kept = np.setdiff1d(np.arange(len(before)), moved_scans(before, corrected, 0.002, math.radians(0.05)))
    assert len(kept) > 0.9 * len(before) and np.array_equal(part.poses[kept], corrected[kept])
    assert not np.array_equal(full.poses[kept], corrected[kept])  # refining them again does move some
    # ... and the map is the one a refinement of every scan gives
    gt = rec.ground_truth
    from slamdesk.metrics.alignment import rigid_fit_2d
    from slamdesk.recording.model import interpolate_poses

    truth = interpolate_poses(gt.timestamps, gt.poses, t)
    ate = {}
    for name, r in runs.items():
        R, tr = rigid_fit_2d(r.poses[:, :2], truth[:, :2])
        ate[name] = np.sqrt(np.mean(np.sum((r.poses[:, :2] @ R.T + tr - truth[:, :2]) ** 2, axis=1)))
    assert abs(ate["moved"] - ate["every"]) < 0.001, ate
    # refined again from where it was, a scan moves by the climb's steps (0.6 mm, 1.2 mm, ...)
    gap = np.hypot(*(part.poses[:, :2] - full.poses[:, :2]).T)
    assert np.median(gap) < 1e-4 and np.percentile(gap, 95) < 0.005


def test_the_optimise_stage_holding_only_the_nodes_scans_gives_the_same_map(office_data):
    """The optimise stage holds only the nodes' scans (ScanStream.held) and reads every scan a
    window at a time for the refinement: the first optimisation and a re-optimisation that
    refines only the scans its graph moved give the poses and sub-maps, bit for bit, of the same
    runs on the whole stream; a scan that is not held is refused by name."""
    from slamdesk.graph.reoptimise import reoptimise
    from slamdesk.jobs.context import load_recording_of
    from slamdesk.store.recordings import load_scan_windows_of

    store = Store(office_data)
    with store.session() as s:
        rid, cfg, inputs, t, before = _reject_first_loop(s)
    whole = load_recording_of(store, rid, vertical_scans=False).horizontal
    node_scans = np.array(sorted({n.scan_index for n in inputs[0]}))
    held = load_recording_of(store, rid, vertical_scans=False, held_scans=node_scans).horizontal
    assert held.num_scans == whole.num_scans and len(held.ranges) == len(node_scans) < whole.num_scans / 3
    assert np.array_equal(held.scans(node_scans), whole.ranges[node_scans], equal_nan=True)
    with pytest.raises(KeyError, match=f"scan {node_scans[0] + 1}'s ranges are not held"):
        held.scan(int(node_scans[0]) + 1)
    for first in (True, False):
        runs = []
        for scans, windows in ((whole, None), (held, load_scan_windows_of(store, rid))):
            nodes = [n.__class__(**n.__dict__) for n in inputs[0]]
            try:
                runs.append(reoptimise(scans, nodes, *inputs[1:], before, cfg, first=first, windows=windows))
            finally:
                if windows is not None:
                    windows.close()
        a, b = runs
        assert a.refine.refined == b.refine.refined > (0.9 if first else 0) * len(before), first
        assert np.array_equal(a.poses, b.poses), first
        assert [sm.grid.tiles.blobs for sm in a.submaps] == [sm.grid.tiles.blobs for sm in b.submaps]
    store.close()


def test_refining_a_few_scans_maps_only_the_nodes_in_reach_with_the_same_result(office_data):
    """A re-optimisation refines the few scans its graph moved against a map of only the nodes
    within twice the free range of them (refine.nodes_in_reach): around those scans that map is
    the map of every node, count for count, so each scan ends where a refinement of every scan
    against the whole map puts it, bit for bit. With the free range cut to 3 m the office loop's
    stretch of 40 scans needs a part of its nodes."""
    from slamdesk.jobs.context import load_recording_of
    from slamdesk.slam.refine import nodes_in_reach, refine_scan_poses

    store = Store(office_data)
    with store.session() as s:
        rid = s.scalars(select(m.Recording.id)).one()
        cfg = repo.config_of_recording(s, rid).updated({"map.max_free_range": 3.0})
        nodes = repo.load_nodes(s, rid)
        _, _, poses = repo.latest_trajectory(s, rid)
    store.close()
    scans = load_recording_of(store, rid, vertical_scans=False).horizontal
    which = np.arange(600, 640)
    mount = se2.from_matrix(scans.T_base_sensor)
    near = nodes_in_reach(nodes, poses[which], mount, 2 * 3.0 + 2.0)
    assert 0 < len(near) < 0.8 * len(nodes)
    r = cfg.slam.refinement
    every, _ = refine_scan_poses(scans, nodes, poses, r, cfg.slam.matching, cfg.map)
    few, stats = refine_scan_poses(scans, nodes, poses, r, cfg.slam.matching, cfg.map, only=which)
    assert stats.refined > 20 and np.array_equal(few[which], every[which])
    assert np.array_equal(np.delete(few, which, 0), np.delete(poses, which, 0))  # the others keep theirs


def test_a_reoptimisation_renders_again_only_the_submaps_whose_nodes_moved(office_data):
    """A reviewer rejects an accepted loop: the re-optimisation keeps the sub-maps whose nodes the
    graph moved less than the rerefine limits (2 mm, 0.05 degrees) and renders the others again,
    each the same bytes as when every sub-map is rendered again; the map they make differs from
    that one in only a few cells."""
    from slamdesk.export.occupancy import occupancy_image_of
    from slamdesk.graph.reoptimise import reoptimise
    from slamdesk.jobs.context import load_recording_of
    from slamdesk.slam.submaps import grid_spec

    store = Store(office_data)
    with store.session() as s:
        rid, cfg, inputs, _, before = _reject_first_loop(s)
        previous = repo.load_submaps(s, rid)
    store.close()
    scans = load_recording_of(store, rid, vertical_scans=False).horizontal
    runs = []
    for prev in (previous, None):
        nodes = [n.__class__(**n.__dict__) for n in inputs[0]]
        runs.append(reoptimise(scans, nodes, *inputs[1:], before, cfg, first=False, previous=prev))
    part, full = runs
    assert full.submaps_kept == 0 and 0 < part.submaps_kept < len(part.submaps) == len(full.submaps)
    old = {(sm.first_scan, sm.last_scan): sm.grid for sm in previous}
    for a, b in zip(part.submaps, full.submaps):
        assert (a.first_scan, a.last_scan) == (b.first_scan, b.last_scan)
        if a.grid is old.get((a.first_scan, a.last_scan)):
            moved = [np.hypot(*(p.pose[:2] - q.pose[:2])) for p, q in zip(part.nodes, inputs[0])
                     if a.first_scan <= q.scan_index <= a.last_scan]
            assert max(moved) <= 0.002
        else:
            assert a.grid.tiles.blobs == b.grid.tiles.blobs
    spec = grid_spec(cfg.map)
    img_part, _ = occupancy_image_of([sm.grid for sm in part.submaps], spec, cfg.map.occupied_threshold)
    img_full, _ = occupancy_image_of([sm.grid for sm in full.submaps], spec, cfg.map.occupied_threshold)
    assert img_part.shape == img_full.shape
    assert (img_part != img_full).mean() < 0.002, (img_part != img_full).sum()
