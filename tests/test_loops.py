"""Loop closure from the LiDAR: verification by scan matching and ICP, the candidate search, and
what the loops stage found on the simulated office loop, against its ground truth."""

from __future__ import annotations

import math

import numpy as np
import pytest
from sqlalchemy import select

from slamdesk.config import PipelineConfig
from slamdesk.loops.lidar import lidar_candidates
from slamdesk.loops.verify import LoopVerifier
from slamdesk.recording import read_recording
from slamdesk import se2
from slamdesk.slam.keyframes import select_nodes
from slamdesk.store import Store, repo
from slamdesk.store import models as m

CFG = PipelineConfig()


@pytest.fixture(scope="module")
def office_truth(office):
    rec = read_recording(office)
    truth = se2.compose(se2.inverse(rec.ground_truth.poses[0]), rec.ground_truth.poses)
    return rec, truth


def _revisit(nodes, truth):
    """A node of the first pass and the node of the second pass nearest to it."""
    P = np.stack([truth[n.scan_index] for n in nodes])
    a = 5
    later = np.arange(len(nodes) // 2, len(nodes))
    b = int(later[np.argmin(np.hypot(*(P[later, :2] - P[a, :2]).T))])
    return a, b


def test_verification_recovers_the_true_relative_pose(office_truth):
    """Node b's pose is put 0.4 m and 4 degrees off; matching against the first pass's local map
    finds where it really is."""
    rec, truth = office_truth
    nodes = select_nodes(rec.horizontal.timestamps, truth, CFG.slam.keyframes)
    a, b = _revisit(nodes, truth)
    nodes[b].pose = se2.compose(nodes[b].pose, [0.4, -0.3, math.radians(4)])
    ver = LoopVerifier(rec.horizontal, nodes, CFG.loops, CFG.slam.matching, CFG.map)
    cand = ver.verify(a, b, window_xy=0.8, window_theta_deg=8, method="lidar")
    assert cand is not None and cand.status == "accepted"
    want = se2.between(truth[nodes[a].scan_index], truth[nodes[b].scan_index])
    d = se2.between(want, cand.delta)
    assert math.hypot(d[0], d[1]) < 0.03 and abs(math.degrees(d[2])) < 0.3, (d, cand.evidence)
    assert cand.correction > 0.4  # the evidence says how far the match moved b
    assert cand.icp_fitness > 0.9 and cand.icp_rmse < 0.03
    # the same match with both ends in weak stretches of the map: held for review, and it says why
    ka, kb = nodes[a].scan_index, nodes[b].scan_index
    held = LoopVerifier(rec.horizontal, nodes, CFG.loops, CFG.slam.matching, CFG.map, [(ka - 5, ka + 5), (kb - 5, kb + 5)])
    c2 = held.verify(a, b, window_xy=0.8, window_theta_deg=8, method="lidar")
    assert c2.status == "pending" and "both ends lie in weak stretches" in c2.evidence["ambiguous"]
    assert c2.evidence["held_for_review"].startswith("ambiguous")
    np.testing.assert_allclose(c2.delta, cand.delta, atol=1e-9)
    # one end only: the loop is what ties the weak stretch down, it stays accepted
    one = LoopVerifier(rec.horizontal, nodes, CFG.loops, CFG.slam.matching, CFG.map, [(kb - 5, kb + 5)])
    assert one.verify(a, b, window_xy=0.8, window_theta_deg=8, method="lidar").status == "accepted"


def test_a_loop_that_moves_the_map_further_than_it_can_drift_goes_to_review(office_truth):
    """The right match, but the map has node b 10 m away from it after some 100 m walked (a map
    drifts by a fraction of a percent of that): held for review with the reason, not accepted."""
    rec, truth = office_truth
    nodes = select_nodes(rec.horizontal.timestamps, truth, CFG.slam.keyframes)
    a, b = _revisit(nodes, truth)
    right = nodes[b].pose.copy()
    nodes[b].pose = se2.compose(nodes[b].pose, [10.0, 0.0, 0.0])
    ver = LoopVerifier(rec.horizontal, nodes, CFG.loops, CFG.slam.matching, CFG.map)
    cand = ver.verify(a, b, window_xy=0.5, window_theta_deg=5, method="visual", initial=right)
    assert cand is not None and cand.status == "pending", cand.evidence
    assert cand.evidence["held_for_review"].startswith("implausible") and "10.0" in cand.evidence["implausible"]
    want = se2.between(truth[nodes[a].scan_index], truth[nodes[b].scan_index])
    assert math.hypot(*se2.between(want, cand.delta)[:2]) < 0.03  # the match itself is right: a reviewer approves it
    # within what the map can drift, the same match is accepted
    nodes[b].pose = se2.compose(right, [0.6, 0.0, 0.0])
    ver = LoopVerifier(rec.horizontal, nodes, CFG.loops, CFG.slam.matching, CFG.map)
    assert ver.verify(a, b, window_xy=0.5, window_theta_deg=5, method="visual", initial=right).status == "accepted"


def test_a_wrong_place_is_not_accepted(office_truth):
    """Node b taken to be where node a is, though it is 10 m away: no candidate, or one for review."""
    rec, truth = office_truth
    nodes = select_nodes(rec.horizontal.timestamps, truth, CFG.slam.keyframes)
    a = 5
    P = np.stack([n.pose for n in nodes])
    far = np.flatnonzero(np.hypot(*(P[:, :2] - P[a, :2]).T) > 10)
    b = int(far[len(far) // 2])
    nodes[b].pose = nodes[a].pose.copy()
    ver = LoopVerifier(rec.horizontal, nodes, CFG.loops, CFG.slam.matching, CFG.map)
    cand = ver.verify(a, b, window_xy=0.5, window_theta_deg=5, method="visual")
    assert cand is None or cand.status == "pending"


def test_candidate_search_finds_the_loop_closure(office_truth):
    """On the true trajectory, every candidate found joins nodes that see the same place."""
    rec, truth = office_truth
    nodes = select_nodes(rec.horizontal.timestamps, truth, CFG.slam.keyframes)
    ver = LoopVerifier(rec.horizontal, nodes, CFG.loops, CFG.slam.matching, CFG.map)
    cands = lidar_candidates(ver, CFG.loops)
    assert len(cands) >= 5
    for c in cands:
        want = se2.between(truth[nodes[c.node_a].scan_index], truth[nodes[c.node_b].scan_index])
        d = se2.between(want, c.delta)
        assert math.hypot(d[0], d[1]) < 0.05, c
        assert ver.travelled[c.node_b] - ver.travelled[c.node_a] >= CFG.loops.min_travel_m


def test_loops_stage_on_the_office_loop(office_map, office_truth):
    """What `slamdesk map` stored: candidates with their evidence, the accepted ones as loop edges
    with residuals, each close to the true relative pose."""
    _, truth = office_truth
    store = Store(office_map, url=f"sqlite:///{(office_map / 'project.sqlite').as_posix()}")
    with store.session() as s:
        rid = s.scalars(select(m.Recording.id)).one()
        nodes = {n.index: n for n in repo.load_nodes(s, rid)}
        cands = s.scalars(select(m.LoopCandidate)).all()
        accepted = [c for c in cands if c.status == "accepted"]
        assert len(accepted) >= 5
        for c in accepted:
            want = se2.between(truth[nodes[c.node_a].scan_index], truth[nodes[c.node_b].scan_index])
            d = se2.between(want, np.array([c.dx, c.dy, c.dtheta]))
            assert math.hypot(d[0], d[1]) < 0.08 and abs(math.degrees(d[2])) < 1.0
            assert {"matched_fraction", "sigma_xy", "correction_m"} <= set(c.evidence)
            assert c.icp_fitness is not None and c.time_gap > 0 and c.method in ("lidar", "visual")
        loop_edges = s.scalars(select(m.Edge).where(m.Edge.kind == "loop")).all()
        assert {e.loop_candidate_id for e in loop_edges} == {c.id for c in accepted}
        assert all(e.residual is not None for e in loop_edges)


def test_the_overlay_puts_the_second_scan_on_the_first_at_the_match():
    """Scan b is scan a seen from 1 m further on and turned 10 degrees: at the right relative
    pose its points fall on a's (the red and blue pixels of the 'after' panel overlap), at the
    graph's wrong estimate they do not."""
    from slamdesk.loops.overlay import overlay_image

    rng = np.random.default_rng(0)
    wall = np.c_[np.linspace(-5, 5, 400), np.full(400, 2.0)]
    side = np.c_[np.full(200, 4.0), np.linspace(-3, 2, 200)]
    pa = np.vstack([wall, side]) + rng.normal(0, 0.005, (600, 2))
    true = np.array([1.0, 0.0, math.radians(10)])
    c, s = math.cos(true[2]), math.sin(true[2])
    pb = (pa - true[:2]) @ np.array([[c, -s], [s, c]])  # the same walls in b's frame
    img = overlay_image(pa, pb, before=np.array([0.6, 0.3, 0.0]), after=true, size=300, extent=12.0)
    half = (img.shape[1] - 6) // 2
    before, after = img[:, :half], img[:, half + 6:]

    def red_visible(panel):  # blue is drawn over red: where the scans coincide only blue shows
        return int(((panel[..., 2] > 180) & (panel[..., 0] < 80)).sum())

    assert red_visible(after) < 0.3 * red_visible(before)


def _two_laps(drift_per_m: float, scale: float = 1.0):
    """Nodes every 0.25 m round a 20 x 10 m rectangle, twice, and the estimate of them: the truth's
    steps `scale` times as long, with a heading drift of `drift_per_m` rad per metre walked."""
    corners = np.array([[0, 0], [20, 0], [20, 10], [0, 10], [0, 0]], float)
    pts = []
    for _ in range(2):
        for p, q in zip(corners[:-1], corners[1:]):
            n = int(np.hypot(*(q - p)) / 0.25)
            pts += [p + (q - p) * k / n for k in range(n)]
    xy = np.array(pts)
    heading = np.arctan2(*np.diff(xy, axis=0, append=xy[:1]).T[::-1])
    truth = np.c_[xy, heading]
    steps = se2.between(truth[:-1], truth[1:])
    est = [truth[0]]
    for k, d in enumerate(steps):
        est.append(se2.compose(est[-1], d * [scale, scale, 1] + np.array([0, 0, drift_per_m * np.hypot(d[0], d[1])])))
    est = np.array(est)
    walked = np.concatenate([[0.0], np.cumsum(np.hypot(*np.diff(xy, axis=0).T))])
    return truth, est, walked


def _loop(truth, a, b, shift=(0.0, 0.0)):
    from slamdesk.loops.verify import LoopCandidate
    delta = se2.between(truth[a], truth[b]) + np.array([*shift, 0.0])
    return LoopCandidate(a, b, delta, np.eye(3), "lidar", "accepted", 0.9, 0.9, 0.9, 0.01, 100.0, 0.0)


def test_a_loop_that_disagrees_with_the_loops_around_it_is_held():
    """Right loops along the second lap, one of them matched 2 m along the corridor (the next
    bay): the cycle through it and any right neighbour misses by 2 m, so it alone is held."""
    from slamdesk.loops.consistency import inconsistent_loops

    truth, est, walked = _two_laps(0.0005)
    lap = len(truth) // 2
    cands = [_loop(truth, a, a + lap) for a in range(10, 100, 8)]
    cands.insert(5, _loop(truth, 50, 50 + lap, shift=(2.0, 0.0)))
    held = inconsistent_loops(cands, est, walked, floor_m=0.25, per_m=0.05)
    assert list(held) == [5]
    assert "disagrees with" in held[5] and "loops" in held[5]


def test_loops_that_agree_on_a_large_correction_are_all_kept():
    """An estimate 3% short and bending: every right loop asks for a correction of 0.8-1.5 m, but
    loops near each other ask for the same one, so none is held (a large correction alone is no
    reason to doubt a loop)."""
    from slamdesk.loops.consistency import inconsistent_loops

    truth, est, walked = _two_laps(0.003, scale=0.97)
    lap = len(truth) // 2
    cands = [_loop(truth, a, a + lap) for a in range(10, 100, 8)]
    moved = [np.hypot(*(se2.between(est[c.node_a], est[c.node_b]) - c.delta)[:2]) for c in cands]
    assert min(moved) > 0.8 and max(moved) > 1.5  # the loops do correct the estimate, by up to metres
    assert inconsistent_loops(cands, est, walked, floor_m=0.25, per_m=0.05) == {}
