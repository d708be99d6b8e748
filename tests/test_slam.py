"""The particle filter and its parts, on real Intel scans."""

import math
import os
import subprocess
import sys

import numba
import numpy as np
import pytest

from datapaths import FR079, FR079_RELATIONS, HOSPITAL, INTEL, INTEL_RELATIONS, MIT
from slamdesk.config import PipelineConfig
from slamdesk.metrics.relations import evaluate_relations, read_relations
from slamdesk.recording import odometry_at_scans, read_recording
from slamdesk import se2
from slamdesk.slam import kernels
from slamdesk.slam.keyframes import select_nodes
from slamdesk.slam.matcher import ScanMatcher
from slamdesk.slam.lidar_odometry import lidar_odometry
from slamdesk.slam.rbpf import ParticleFilter, fused_motion, run_filter
from slamdesk.slam.submaps import build_submaps, split_nodes

CFG = PipelineConfig()


@pytest.fixture(scope="module")
def intel():
    return read_recording(INTEL)


@pytest.fixture(scope="module")
def fr079():
    return read_recording(FR079)


def _matcher(intel, scan_indices, poses) -> ScanMatcher:
    h = intel.horizontal
    sm = ScanMatcher(h.angles(), np.zeros(3), h.range_max)
    for k, pose in zip(scan_indices, poses):
        sm.add_scan(pose, h.ranges[k])
    return sm


@pytest.mark.parametrize("offset", [(0.10, 0.0, 0.0), (-0.08, 0.12, 0.0), (0.0, 0.0, 0.06), (0.07, -0.05, -0.05)])
def test_scan_matcher_recovers_known_offsets_on_real_scans(intel, offset):
    """At the start of the Intel log the robot stands still for seconds: the map is made of the
    first scans; a later scan of the same standstill, matched from an offset start, must come
    back to the origin."""
    h = intel.horizontal
    odo = odometry_at_scans(intel)
    still = np.flatnonzero(np.all(np.abs(odo - odo[0]) < 1e-9, axis=1))
    assert still.size > 10
    sm = _matcher(intel, still[:5], np.zeros((5, 3)))
    res = sm.match(h.ranges[still[-1]], np.array(offset))
    got = res.pose
    assert np.hypot(*got[:2]) < 0.02 and abs(got[2]) < math.radians(0.5), got
    assert res.matched_fraction > 0.8
    # the covariance: positive definite, centimetres and fractions of a degree
    assert np.all(np.linalg.eigvalsh(res.covariance) > 0)
    assert np.sqrt(res.covariance[0, 0]) < 0.05 and np.sqrt(res.covariance[2, 2]) < math.radians(1)


def test_correlative_search_recovers_a_large_offset(intel):
    h = intel.horizontal
    sm = _matcher(intel, range(5), np.zeros((5, 3)))
    got = sm.match(h.ranges[8], np.array([0.25, -0.2, math.radians(8)]), window_xy=0.4, window_theta_deg=12).pose
    assert np.hypot(*got[:2]) < 0.02 and abs(got[2]) < math.radians(0.5), got


def test_filter_map_counts_follow_eq_5_by_hand():
    """One beam straight ahead from the origin, 1.02 m, 3 times: the end cell is hit 3 times,
    every cell on the way missed 3 times; p = hits / (hits + misses)."""
    cfg = CFG.slam.updated({"filter.particles": 2})
    pf = ParticleFilter(cfg.filter, cfg.matching, CFG.map, np.array([0.0]), np.zeros(3), 30.0)
    for _ in range(3):
        pf._integrate(np.array([1.02], np.float32))
    g = pf.maps.count_grid(0)
    H, M, (i0, j0, i1, j1) = g.dense()
    half = CFG.map.grid_size // 2
    assert (i0, j0, i1, j1) == (half, half, half + 20, half)  # 21 cells of 5 cm, one row
    assert H[:, 0].tolist() == [0] * 20 + [3] and M[:, 0].tolist() == [3] * 20 + [0]
    # the mean hit point is kept inside the cell: 1.02 m, not the cell centre 1.025 m
    m = pf.maps
    s = m.TAB[0, (half + 20) // m.n - m.t0[0], half // m.n - m.t0[1]]
    assert m.C[s, (half + 20) % m.n, half % m.n, 2] / 3 == pytest.approx(0.02, abs=1e-5)


def test_particles_share_tiles_until_they_write(intel):
    h = intel.horizontal
    cfg = CFG.slam.updated({"filter.particles": 4})
    pf = ParticleFilter(cfg.filter, cfg.matching, CFG.map, h.angles(), np.zeros(3), h.range_max)
    pf.start(0, h.ranges[0])
    maps = pf.maps
    used = maps.slots - maps.nfree
    tiles_of_0 = int((maps.TAB[0] >= 0).sum())
    assert used == tiles_of_0  # four particles, one copy of the map
    assert all((maps.TAB[p] == maps.TAB[0]).all() for p in range(4))
    # only particle 0 writes a scan, 30 cm ahead: it copies the tiles it touches, the others keep sharing
    sensors = np.array([[0.3, 0.0, 0.0]])
    maps.FREE, maps.nfree, _ = kernels.integrate_particles(
        maps.TAB, *maps.t0, maps.C, maps.REF, maps.FREE, maps.nfree, 256, maps.shift, pf.res, maps.half, sensors,
        h.ranges[50], pf.cos_all, pf.sin_all, pf.max_free, pf.max_free, 2.0)
    changed = maps.TAB[0] != maps.TAB[1]
    assert all((maps.TAB[p] == maps.TAB[1]).all() for p in (2, 3))
    assert 0 < changed.sum() and maps.slots - maps.nfree == tiles_of_0 + int(changed.sum())
    assert (maps.REF[maps.TAB[1][maps.TAB[1] >= 0]] >= 3).all()


def test_tiles_beyond_the_memory_budget_go_to_disk_and_come_back_the_same(intel):
    """The filter's maps past filter.memory_mib: the tiles out of every particle's reach go to a
    file and are read back where the robot returns. Intel's last 1,500 scans with the free space
    cut at 8 m (so that the loops leave tiles behind and come back to them), a 2 MiB budget: the
    poses and the best particle's map are the ones kept all in memory, bit for bit."""
    a, b = 12000, 13500
    h = intel.horizontal
    odo = odometry_at_scans(intel)[a:b]
    map_cfg = CFG.map.model_copy(update={"max_free_range": 8.0})
    runs = []
    for mib in (1e6, 2.0):
        cfg = CFG.slam.updated({"filter.memory_mib": mib})
        poses, pf = run_filter(h.ranges[a:b], h.angles(), np.zeros(3), h.range_max, odo, cfg, map_cfg, seed=0)
        runs.append((poses, pf.maps.count_grid(pf.best()), pf.stats, pf.maps))
    (p_all, g_all, s_all, _), (p_disk, g_disk, s_disk, maps) = runs
    assert s_all.tiles_to_disk == 0 and maps.store is not None
    assert s_disk.tiles_to_disk > 50 and s_disk.tiles_from_disk > 50, s_disk  # moved out, and came back
    assert np.array_equal(p_all, p_disk)
    assert g_all.tiles.keys() == g_disk.tiles.keys()
    assert all(np.array_equal(g_all.tiles[k][c], g_disk.tiles[k][c]) for k in g_all.tiles for c in (0, 1))
    # what is on disk now is exactly what the tables point at there
    stored = maps.TAB[maps.TAB <= -2]
    assert set((-2 - np.unique(stored)).tolist()) == maps.store.held
    assert (maps.REF[maps.TAB[maps.TAB >= 0]] > 0).all()


def test_the_tables_grow_along_each_axis_on_their_own():
    """A survey down a 2 km street (x) 60 m wide: the particles' tables grow long, not square
    (30 square tables of 2,048 tiles a side were 480 MiB), and keep every tile where it was."""
    from slamdesk.slam.grid import GridSpec
    from slamdesk.slam.rbpf import TileMaps

    spec = GridSpec(0.05, 65536, 32)
    maps = TileMaps(30, spec)
    half, n = maps.half, maps.n
    cell = lambda x, y: (int(np.floor(x / 0.05)) + half, int(np.floor(y / 0.05)) + half)  # noqa: E731
    i, j = cell(-5.0, 3.0)
    maps.TAB[7, i // n - maps.t0[0], j // n - maps.t0[1]] = 1234
    for x in range(0, 2001, 50):  # the rig walks east, seeing 30 m around
        lo, hi = cell(x - 30.0, -30.0), cell(x + 30.0, 60.0)
        maps.ensure_covers(lo[0], lo[1], hi[0], hi[1])
    U, V = maps.TAB.shape[1:]
    assert U * n * 0.05 >= 2060 and V <= 128, (U, V)
    assert maps.TAB.nbytes < 40 * 2 ** 20
    assert maps.TAB[7, i // n - maps.t0[0], j // n - maps.t0[1]] == 1234 and (maps.TAB == 1234).sum() == 1


def test_tiles_only_where_points_fall_and_submap_bounds(intel):
    h = intel.horizontal
    poses = odometry_at_scans(intel)[:400]
    nodes = select_nodes(h.timestamps[:400], se2.compose(se2.inverse(poses[0]), poses), CFG.slam.keyframes)
    groups = split_nodes(nodes, 5.0)
    assert len(groups) >= 2 and all(g[-1].index == n[0].index for g, n in zip(groups[:-1], groups[1:]))
    submaps = build_submaps(h, nodes, CFG.map.model_copy(update={"submap_length_m": 5.0}))
    spec = submaps[0].grid.spec
    for sm, group in zip(submaps, groups):
        idx = [n.scan_index for n in group]
        assert sm.anchor_node == group[0].index and sm.first_scan == idx[0] and sm.last_scan == idx[-1]
        # the bounds enclose every endpoint of the sub-map's scans and the sensor positions
        pts = []
        for n in group:
            pts.append(se2.compose(n.pose, np.c_[h.points(n.scan_index), np.zeros(len(h.points(n.scan_index)))])[:, :2])
            pts.append(n.pose[None, :2])
        cells = spec.cell_of(np.concatenate(pts))
        i0, j0, i1, j1 = sm.grid.bounds()
        assert (i0, j0) == tuple(cells.min(axis=0)) and (i1, j1) == tuple(cells.max(axis=0))
        # a tile exists only where a point or a ray fell: every tile has some count
        assert all((hh + mm).any() for hh, mm in sm.grid.tiles.values())


def test_filter_on_a_stretch_of_intel_beats_its_odometry(intel):
    """The log's last 1,500 scans, where the wheel odometry drifts (0.160 m mean relation error
    on the stretch); the filter on it alone: 0.0234 m (seeds 0 and 1: 0.0234, 0.0237)."""
    a, b = 12000, 13500
    h = intel.horizontal
    odo = odometry_at_scans(intel)[a:b]
    rel = read_relations(INTEL_RELATIONS)
    baseline = evaluate_relations(h.timestamps[a:b], odo, rel)
    poses, pf = run_filter(h.ranges[a:b], h.angles(), np.zeros(3), h.range_max, odo, CFG.slam, CFG.map, seed=0)
    res = evaluate_relations(h.timestamps[a:b], poses, rel)
    assert res.count >= 200 and baseline.trans_mean > 0.12
    assert res.trans_mean < 0.035 and res.trans_mean < baseline.trans_mean / 4, res.summary()
    assert res.rot_mean_deg < 1.1 and res.rot_mean_deg < baseline.rot_mean_deg / 2, res.summary()
    assert pf.stats.updates > 150


def test_fr079_wheel_odometry_checked_against_lidar_odometry(fr079):
    """FR079's wheel odometry reports forward motion when the robot reverses (161 of its 4,933
    scan steps go backwards by LiDAR odometry, none by the wheels): on scans 350-1050, which
    reverse twice, the filter on the wheels alone folds (0.24 m mean relation error, seeds 0
    and 1: 0.242, 0.216; raw odometry 0.81 m); with each update checked against LiDAR odometry
    it holds: 0.0373, 0.0381 m."""
    a, b = 350, 1050
    h = fr079.horizontal
    mount = se2.from_matrix(h.T_base_sensor)
    lo = lidar_odometry(h.timestamps[a:b], h.ranges[a:b], h.angles(), mount, h.range_max, CFG.slam, CFG.map)
    poses, pf = run_filter(h.ranges[a:b], h.angles(), mount, h.range_max, odometry_at_scans(fr079)[a:b],
                           CFG.slam, CFG.map, seed=0, check=lo)
    res = evaluate_relations(h.timestamps[a:b], poses, read_relations(FR079_RELATIONS))
    assert res.count >= 150
    assert res.trans_mean < 0.06 and res.rot_mean_deg < 1.5, res.summary()
    assert pf.stats.checked_motion_chosen > 0 and pf.stats.match_failures == 0


def test_fused_motion_takes_each_stretch_from_the_source_the_filter_chose():
    odo = np.c_[np.arange(6) * 0.1, np.zeros(6), np.zeros(6)]  # forward 10 cm a scan
    check = np.c_[-np.arange(6) * 0.1, np.zeros(6), np.zeros(6)]  # backward
    # updates at scans 0, 2, 4: the motion into 2 from the check, into 4 from odo; after 4, odo
    out = fused_motion(odo, check, np.array([0, 2, 4]), np.array([False, True, False]))
    assert np.allclose(out[:, 0], [0, -0.1, -0.2, -0.1, 0.0, 0.1])


def test_same_seed_same_map(intel):
    h = intel.horizontal
    odo = odometry_at_scans(intel)[:500]
    args = (h.ranges[:500], h.angles(), np.zeros(3), h.range_max, odo, CFG.slam, CFG.map)
    a, _ = run_filter(*args, seed=7)
    b, _ = run_filter(*args, seed=7)
    c, _ = run_filter(*args, seed=8)
    assert np.array_equal(a, b)
    assert not np.array_equal(a, c)


def test_incidence_of_a_wall_and_the_edges_of_a_post_in_front_of_it():
    # a wall along y = 3 seen from the origin: a beam at angle a meets it at incidence a
    a = np.radians(np.linspace(5, 175, 681))
    r = 3.0 / np.sin(a)
    # a post of radius 0.2 at (0, 2): its beams end on it, not on the wall
    b = -2.0 * np.sin(a)
    disc = b * b - (4.0 - 0.04)
    hit = disc >= 0
    t = -b - np.sqrt(np.where(hit, disc, 0))
    on_post = hit & (t > 0) & (t < r)
    r = np.where(on_post, t, r)
    s, _ = kernels.surface_at_hits(r, np.cos(a), np.sin(a), 0.2, 12)
    wall = ~on_post
    # the wall, away from the post's shadow edges: the chord's direction is the wall's
    far = wall & (np.abs(np.degrees(a) - 90) > 12)
    assert np.abs(s[far] - np.sin(a[far])).max() < 0.02
    # the post's beams, its edges included (each keeps its own side), are not taken for grazing
    assert on_post.sum() > 5 and s[on_post].min() > 0.25
    # beams grazing the wall (less than 15 degrees) are found, and only those among the wall's
    grazing = s < math.sin(math.radians(15))
    inc = np.degrees(np.minimum(a, np.pi - a))
    clear = far & (np.abs(inc - 15) > 0.5)
    assert grazing[clear].tolist() == (inc[clear] < 15).tolist() and grazing[clear].sum() > 50


def test_surface_directions_at_hits():
    # a wall along y = 3 seen from the origin: its direction is the x axis (0 or pi) everywhere
    a = np.radians(np.linspace(20, 160, 561))
    r = 3.0 / np.sin(a)
    r[100] = np.nan
    s, d = kernels.surface_at_hits(r, np.cos(a), np.sin(a), 0.2, 12)
    assert np.isnan(d[100]) and np.isnan(s[100])
    ok = np.isfinite(d)
    assert np.all((d[ok] >= 0) & (d[ok] < np.pi))
    assert np.minimum(d[ok], np.pi - d[ok]).max() < 1e-6
    assert np.allclose(s[ok], np.sin(a[ok]), atol=0.02)


def test_weak_direction_held_by_the_few_beams_across_it():
    from slamdesk.slam.lidar_odometry import with_weak_direction_held

    # 1000 beams on walls along x (direction 0), 12 on posts (surfaces facing every way)
    direction = np.zeros(1012)
    direction[500:512] = np.linspace(0.1, 3.0, 12)
    direction[::97] = np.nan
    even = np.arange(0, 1012, 6)
    use = with_weak_direction_held(even, direction, 0.15, len(even))
    # the weak direction is x: all the posts' beams whose surface faces it within 45 degrees are added
    holds_x = np.flatnonzero(np.isfinite(direction) & (np.abs(np.cos(direction)) <= math.cos(math.pi / 4)))
    usable_even = even[np.isfinite(direction[even])]
    assert len(holds_x) >= 4 and use.tolist() == sorted(set(usable_even.tolist()) | set(holds_x.tolist()))
    assert np.all(np.isfinite(direction[use])) and np.all(np.diff(use) > 0)
    # a room: surfaces every way already among the evenly spaced ones, nothing added
    room = np.linspace(0, np.pi, 1012, endpoint=False)
    assert with_weak_direction_held(even, room, 0.15, len(even)).tolist() == even.tolist()
    # ratio 0: never added to, only the unusable beams left out
    assert with_weak_direction_held(even, direction, 0.0, len(even)).tolist() == usable_even.tolist()


def test_a_match_is_not_pulled_towards_a_post():
    """A post of 20 cm radius mapped from all round its near side, and scans of it matched from
    their true poses. The mean of a window's hits on a curved surface lies inside it (here 5 mm:
    the matches came out 6.1 mm towards the post on average); weighed by their closeness to the
    endpoint, 2.6 mm."""

    def post_ranges(sensor, angles, radius=0.2):
        d = np.stack([np.cos(angles + sensor[2]), np.sin(angles + sensor[2])], 1)
        b = d @ sensor[:2]
        disc = b * b - (sensor[:2] @ sensor[:2] - radius ** 2)
        t = -b - np.sqrt(np.where(disc >= 0, disc, 0))
        return np.where((disc >= 0) & (t > 0), t, np.nan)

    angles = np.radians(np.linspace(-135, 135, 1081))
    sm = ScanMatcher(angles, np.zeros(3), 30.0, CFG.slam.matching, CFG.map)
    rng = np.random.default_rng(0)
    for b in np.radians(np.linspace(120, 240, 41)):
        p = np.array([2.5 * math.cos(b), 2.5 * math.sin(b), b + math.pi])
        sm.add_scan(p, post_ranges(p, angles) + rng.normal(0, 0.01, len(angles)))
    towards = []
    for b in np.radians(np.linspace(125, 235, 23)):
        p = np.array([2.0 * math.cos(b), 2.0 * math.sin(b), b + math.pi])
        towards.append(se2.between(p, sm.match(post_ranges(p, angles), p).pose)[0])
    assert abs(np.mean(towards)) < 0.004


def test_slam_along_one_wall_with_posts_keeps_its_pace():
    """A long wall on one side, posts 10 m apart, open on the other, no odometry: the alley of
    walking-street. Scored point to point, the matches were pulled back towards the earlier
    scans' hits (3.9% short here, 5 m short over 10 m there); the distance walked must now
    be right within 1% (0.6% with the defaults), and the heading hold within 1% sideways (35 cm:
    the 60-scan local map bends it more than a 30-scan one, 12 cm, but gains elsewhere, see
    docs/benchmarks.md)."""
    from slamdesk.recording.simulator.sim import simulate
    from slamdesk.recording.simulator.world import Cylinder, Rig, RigPath, Wall, World
    from slamdesk.slam.mapper import run_slam

    world = World(name="alley", ceiling_height=None, walls=[Wall(points=[(-5, -3), (75, -3)], height=3.0)],
                  cylinders=[Cylinder(center=(float(x), -2.2), radius=0.2, height=1.2) for x in range(0, 75, 10)],
                  path=RigPath(waypoints=[(0, 0), (50, 0)], speed=1.4),
                  rig=Rig(vertical=None, camera=None))
    rec = simulate(world, seed=3)
    res = run_slam(rec, CFG)
    assert res.stats["motion"] == "lidar-odometry"
    walked = se2.between(res.poses[0], res.poses[-1])
    truth = se2.between(rec.ground_truth.poses[0], rec.ground_truth.poses[-1])
    assert truth[0] == pytest.approx(50.0, abs=0.5)
    assert walked[0] == pytest.approx(truth[0], rel=0.01)
    assert abs(walked[1]) < 0.01 * truth[0]


def test_odometry_edges_from_the_filter_the_motion_source_or_their_mean():
    """The edges between nodes: the filter's, the motion source's or their mean; by default the
    mean on every edge, and with keyframes.edge_max_disagreement the filter's where the two part."""
    from slamdesk.slam.keyframes import motion_agrees, odometry_edges
    from slamdesk.slam.result import Node

    # 40 nodes 0.25 m apart along x; the motion source in another frame, 0.5% long
    filt = np.c_[np.arange(40) * 0.25, np.zeros(40), np.zeros(40)]
    frame = np.array([5.0, 5.0, 1.0])
    motion = se2.compose(np.repeat(frame[None], 40, 0), np.c_[filt[:, 0] * 1.005, filt[:, 1:]])
    nodes = [Node(i, i, float(i), p) for i, p in enumerate(filt)]
    f = odometry_edges(nodes, CFG.slam.keyframes)
    m = odometry_edges(nodes, CFG.slam.keyframes, motion)
    avg = odometry_edges(nodes, CFG.slam.keyframes, motion, motion_agrees(nodes, motion, CFG.slam.keyframes))
    assert f[0].delta == pytest.approx([0.25, 0, 0])
    assert m[0].delta == pytest.approx([0.25 * 1.005, 0, 0])  # in the first node's frame
    assert all(e.delta == pytest.approx((a.delta + b.delta) / 2) for e, a, b in zip(avg, f, m))
    assert motion_agrees(nodes, motion, CFG.slam.keyframes).all()
    # the motion source jumps 30 cm over one edge: by default that edge is the mean as well, with
    # a limit on the disagreement the edges around the jump are the filter's
    slid = motion.copy()
    slid[30:] = se2.compose(slid[30:], np.array([0.3, 0.0, 0.0]))
    assert motion_agrees(nodes, slid, CFG.slam.keyframes).all()
    jumped = odometry_edges(nodes, CFG.slam.keyframes, slid)[29].delta
    assert odometry_edges(nodes, CFG.slam.keyframes, slid, motion_agrees(nodes, slid, CFG.slam.keyframes))[29].delta \
        == pytest.approx((f[29].delta + jumped) / 2)
    limited = CFG.slam.keyframes.updated({"edge_max_disagreement": 0.01})
    agree = motion_agrees(nodes, slid, limited)
    assert agree[:15].all() and not agree[25:35].any()
    avg = odometry_edges(nodes, limited, slid, agree)
    assert avg[29].delta == pytest.approx(f[29].delta) and avg[5].delta == pytest.approx((f[5].delta + m[5].delta) / 2)


def test_where_the_scans_left_an_axis_unfixed_the_edge_takes_the_wheels_length():
    """With wheel odometry an edge whose scans left an axis unfixed is the information-weighted
    mean of the filter's and the wheels' motion, the wheels weighed by the filter's own motion
    model: along that axis the wheels decide, in heading (which they lose with every turn) the
    scans do. An edge the scans fixed stays theirs."""
    from slamdesk.slam.keyframes import odometry_edges
    from slamdesk.slam.result import Node

    # the filter: 0.25 m and 0.02 rad a step; the wheels 4% longer, 0.03 rad more turn, in another frame
    filt, wheels = np.zeros((5, 3)), np.zeros((5, 3))
    for k in range(1, 5):
        filt[k] = se2.compose(filt[k - 1], np.array([0.25, 0.0, 0.02]))
        wheels[k] = se2.compose(wheels[k - 1], np.array([0.26, 0.0, 0.05]))
    wheels = se2.compose(np.repeat(np.array([[3.0, -2.0, 0.7]]), 5, 0), wheels)
    nodes = [Node(i, i, float(i), p) for i, p in enumerate(filt)]
    axes = [None, np.array([1.0, 0.0]), None, np.array([1.0, 0.0])]
    alone = odometry_edges(nodes, CFG.slam.keyframes, weak_axes=axes)
    fused = odometry_edges(nodes, CFG.slam.keyframes, weak_axes=axes, wheels=wheels, wheel_model=CFG.slam.filter)
    assert fused[0].delta == pytest.approx([0.25, 0.0, 0.02], abs=1e-9)
    assert np.array_equal(fused[2].information, alone[2].information)
    e = fused[1].delta
    share_x, share_th = (e[0] - 0.25) / 0.01, (e[2] - 0.02) / 0.03
    assert share_x > 0.8 and 0 < share_th < 0.05, (share_x, share_th)
    assert np.all(np.linalg.eigvalsh(fused[1].information - alone[1].information) > 0)


def test_where_the_filter_jumps_sideways_back_onto_its_map_the_edges_take_the_wheels_and_the_loop_spreads_it():
    """keyframes.sideways_jumps: over a lap of a 10 m square the filter's estimate creeps 12 cm
    north; coming back along the first side it sheds them sideways in three updates, where the
    wheels went straight on (generated world 1010: 11 cm in a metre). Those edges, and none away
    from the jump, take the wheels' motion across the heading (along it and in heading they stay
    the filter's), and a loop between the two passes of the first side is spread over the lap.
    With the jump kept in the edges the loop agrees with it and the graph has nothing to spread:
    the nodes' worst error stays at 12.7 cm; without it, 7.3 cm (the edges' loose heading bends
    the square a little)."""
    from slamdesk.graph.pose_graph import GraphEdge, optimise
    from slamdesk.slam.keyframes import odometry_edges, sideways_jumps, wheel_disagreement
    from slamdesk.slam.result import Node

    rng = np.random.default_rng(5)
    side, lap = 40, 160  # 0.25 m a step, a quarter turn at each corner; then 3 m along the first side again
    steps = np.array([[0.25, 0.0, (math.pi / 2 if (k + 1) % side == 0 and k < lap else 0.0)] for k in range(lap + 12)])

    def chain(d):
        p = np.zeros((len(d) + 1, 3))
        for k in range(len(d)):
            p[k + 1] = se2.compose(p[k], d[k])
        return p

    truth = chain(steps)
    noise = np.c_[rng.normal(0, 0.001, len(steps)), rng.normal(0, 0.0005, len(steps)), rng.normal(0, 0.0003, len(steps))]
    wheels = chain(steps + noise)
    creep = np.r_[np.linspace(0.0, 0.12, lap + 2), [0.08, 0.04], np.zeros(len(truth) - lap - 4)]
    filt = truth + np.c_[rng.normal(0, 0.001, len(truth)), creep + rng.normal(0, 0.001, len(truth)),
                         rng.normal(0, 0.0003, len(truth))]
    nodes = [Node(i, i, float(i), q) for i, q in enumerate(filt)]
    spread = wheel_disagreement(nodes, wheels, CFG.slam.filter)
    assert spread <= CFG.slam.keyframes.wheels_max_disagreement
    jumps = sideways_jumps(nodes, wheels, CFG.slam.filter, spread)
    assert jumps[lap + 1:lap + 4].all() and not jumps[:lap - 6].any() and not jumps[lap + 10:].any(), np.where(jumps)[0]
    edges = odometry_edges(nodes, CFG.slam.keyframes, wheels=wheels, wheel_model=CFG.slam.filter, jumps=jumps)
    kept = odometry_edges(nodes, CFG.slam.keyframes, wheels=wheels, wheel_model=CFG.slam.filter)
    j = lap + 2
    assert edges[j].delta[1] == pytest.approx(se2.between(wheels[j], wheels[j + 1])[1], abs=1e-12)
    assert edges[j].delta[[0, 2]] == pytest.approx(kept[j].delta[[0, 2]], abs=1e-12)
    assert edges[10].delta == pytest.approx(kept[10].delta, abs=1e-12)
    a, b = 8, lap + 8
    loop = GraphEdge(a, b, se2.between(truth[a], truth[b]), np.diag([1e4, 1e4, 1e4]), "loop")

    def worst(es):
        g = [GraphEdge(e.node_from, e.node_to, e.delta, e.information) for e in es] + [loop]
        out = optimise({n.index: n.pose for n in nodes}, g)
        p = np.array([out.poses[n.index] for n in nodes])
        return float(np.max(np.hypot(*(p[:, :2] - truth[:, :2]).T)))

    before, after = worst(kept), worst(edges)
    assert before > 0.10 and after < 0.65 * before, (before, after)  # measured: 12.7 -> 7.3 cm


def test_a_check_faster_than_the_rig_ever_moves_is_refused_and_wheels_that_lose_their_sign_are_not():
    """rbpf.check_too_fast (filter.check_max_speed_ratio): tuning world 2's LiDAR odometry slid
    53 cm in two scans while the wheels turned on the spot; its wheels' top speed is 8 cm a scan.
    That check is refused; one that reverses the wheels' motion (FR079's wheels lose their sign),
    one that moves while the wheels stall, and one at the walk's pace are kept."""
    from slamdesk.slam.rbpf import check_too_fast, wheels_top_step

    steps = np.r_[np.full(150, 0.081), np.zeros(30), np.full(150, 0.05)]  # 1.2 m/s at 15 Hz, a stop, slower
    wheels = np.c_[np.cumsum(steps), np.zeros(len(steps)), np.zeros(len(steps))]
    top = wheels_top_step(wheels)
    assert top == pytest.approx(0.081, abs=1e-9)
    turn, slid = np.array([0.0, 0.0, math.radians(16)]), np.array([0.399, 0.347, math.radians(16)])
    assert check_too_fast(turn, slid, top, 2, 2.0)
    assert not check_too_fast(turn, slid, top, 2, 0.0)  # 0: never refused
    walk = np.array([0.5, 0.0, 0.0])
    assert not check_too_fast(walk, -walk, top, 6, 2.0)  # the wheels' sign lost
    assert not check_too_fast(np.zeros(3), np.array([0.16, 0.0, 0.0]), top, 2, 2.0)  # the wheels stalled
    assert not check_too_fast(walk, np.array([0.55, 0.04, 0.0]), top, 6, 2.0)
    assert wheels_top_step(wheels[:5]) == 0.0


def test_the_filter_matches_from_the_wheels_alone_where_its_check_slid():
    """A room walked with wheels, checked by a LiDAR odometry that slides 0.5 m in one scan as the
    rig turns at the first corner: with the defaults (filter.check_max_speed_ratio = 2) that one
    update is matched from the wheels alone and the path stays on the truth; every other update
    of the walk keeps its check."""
    from slamdesk.recording.simulator.sim import simulate
    from slamdesk.recording.simulator.world import LidarModel, Rig, RigPath, Wall, World

    sick = LidarModel(fov_deg=180.0, beams=181, rate_hz=15.0, range_max=30.0, range_noise=0.02)
    world = World(name="room", walls=[Wall(points=[(0, 0), (12, 0), (12, 6), (0, 6), (0, 0)]),
                                      Wall(points=[(4, 2), (4, 3)]), Wall(points=[(8, 4), (9, 4)])],
                  path=RigPath(waypoints=[(2, 1.5), (10, 1.5), (10, 4.5), (2, 4.5), (2, 1.5)], speed=1.2),
                  rig=Rig(horizontal=sick, vertical=None, camera=None, odometry=True))
    rec = simulate(world, seed=0)
    h, truth = rec.horizontal, rec.ground_truth.poses
    turn = int(np.argmax(np.abs(np.diff(np.unwrap(truth[:, 2]))) > 0.02)) + 2
    slid = truth.copy()
    slid[turn:, 0] += 0.5
    poses, pf = run_filter(h.ranges, h.angles(), se2.from_matrix(h.T_base_sensor), h.range_max,
                           odometry_at_scans(rec), CFG.slam, CFG.map, seed=0, check=slid, wheels=True)
    assert CFG.slam.filter.check_max_speed_ratio == 2.0
    assert pf.stats.check_too_fast == 1
    est = np.array([se2.between(poses[0], p) for p in poses])
    ref = np.array([se2.between(truth[0], p) for p in truth])
    assert float(np.max(np.hypot(*(est[:, :2] - ref[:, :2]).T))) < 0.06  # measured 3.9 cm


def test_only_wheels_that_track_the_filter_well_inside_their_model_are_fused():
    """keyframes.wheel_disagreement: wheels with millimetres of noise a step pass; wheels 2%
    long (a worn tyre: a metre apart they differ by 2 cm, ten metres apart by 20 cm) and
    wheels that slip now and then do not."""
    from slamdesk.slam.keyframes import wheel_disagreement
    from slamdesk.slam.result import Node

    rng = np.random.default_rng(3)
    n = 400
    steps = np.c_[np.full(n - 1, 0.25), np.zeros(n - 1), rng.normal(0, 0.002, n - 1)]

    def chain(d):
        p = np.zeros((n, 3))
        for k in range(1, n):
            p[k] = se2.compose(p[k - 1], d[k - 1])
        return p

    nodes = [Node(i, i, float(i), q) for i, q in enumerate(chain(steps))]
    good = steps + np.c_[rng.normal(0, 0.002, n - 1), rng.normal(0, 0.001, n - 1), rng.normal(0, 0.001, n - 1)]
    long = steps * [1.02, 1.0, 1.0]
    slips = good.copy()
    slips[rng.random(n - 1) < 0.3, 0] *= 1.3
    limit = CFG.slam.keyframes.wheels_max_disagreement
    assert wheel_disagreement(nodes, chain(good), CFG.slam.filter) < 0.3 * limit
    assert wheel_disagreement(nodes, chain(long), CFG.slam.filter) > limit
    assert wheel_disagreement(nodes, chain(slips), CFG.slam.filter) > limit


def _agreement(h, poses, scans, back=(5, 15), near=0.05):
    """The fraction of each scan's end points within `near` of the end points of the scans
    `back` before it, all placed at `poses`: a map that slid or stretched puts them apart."""
    import open3d as o3d

    def cloud(xy):
        return o3d.geometry.PointCloud(o3d.utility.Vector3dVector(np.c_[xy, np.zeros(len(xy))]))

    mount = se2.from_matrix(h.T_base_sensor)

    def world(k):
        p = h.points(k)
        s = se2.compose(poses[k], mount)
        c, si = math.cos(s[2]), math.sin(s[2])
        return p @ np.array([[c, si], [-si, c]]) + s[:2]

    out = []
    for k in scans:
        ref = cloud(np.concatenate([world(j) for j in range(k - back[1], k - back[0])]))
        d = np.asarray(cloud(world(k)).compute_point_cloud_distance(ref))
        out.append((d < near).mean())
    return float(np.mean(out))


def test_lidar_odometry_on_mit_csail_keeps_its_scans_together():
    """MIT CSAIL has neither odometry nor relations: LiDAR odometry on its first 600 scans (92 m)
    is judged by how many of each scan's end points lie within 5 cm of those of the scans 4-8 s
    before it (0.495 measured; the overlap, not the match, keeps it from 1). The same
    trajectory 3% too long, or turning 0.3 degree too far per metre, drops to 0.35 and 0.36:
    the measure sees a stretch or a bend that size."""
    rec = read_recording(MIT)
    h = rec.horizontal
    n = 600
    lo = lidar_odometry(h.timestamps[:n], h.ranges[:n], h.angles(), se2.from_matrix(h.T_base_sensor), h.range_max,
                        CFG.slam, CFG.map)
    assert float(np.hypot(*np.diff(lo[:, :2], axis=0).T).sum()) > 80.0
    scans, back = range(40, n, 10), (20, 40)
    ok = _agreement(h, lo, scans, back)
    steps = se2.between(lo[:-1], lo[1:])
    bend = np.c_[np.zeros((n - 1, 2)), np.radians(0.3) * np.hypot(steps[:, 0], steps[:, 1])]
    for bad_steps in (steps * [1.03, 1.03, 1.0], steps + bend):
        bad = np.zeros_like(lo)
        for k in range(1, n):
            bad[k] = se2.compose(bad[k - 1], bad_steps[k - 1])
        assert _agreement(h, bad, scans, back) < ok - 0.08
    assert ok > 0.45, ok


def test_lidar_odometry_on_the_hospital_log_follows_its_wheels():
    """The hospital log: four interleaved scan layouts, 1.6 scans a second, halls whose walls
    are 50 m off (beyond the 30 m the local map holds hits to). LiDAR odometry on its first
    1,000 scans (203 m by the robot's own odometry, which it does not use) travels 207 m and
    ends 2.4 m from where the wheels put the robot (113 m east, 100 m south); where the local
    map lost what the laser saw, it started again (lidar_odometry.restart_after) instead of drifting off."""
    rec = read_recording(HOSPITAL, line_odometry=True)
    h = rec.horizontal
    odo = odometry_at_scans(rec)[:1000]
    restarts = []
    lo = lidar_odometry(h.timestamps[:1000], h.ranges[:1000], h.angles(), se2.from_matrix(h.T_base_sensor),
                        h.range_max, CFG.slam, CFG.map, beams=h.match_beams(CFG.slam.matching.max_beams),
                        restarts=restarts)
    travel = np.hypot(*np.diff(lo[:, :2], axis=0).T).sum()
    travel_odo = np.hypot(*np.diff(odo[:, :2], axis=0).T).sum()
    assert abs(travel - travel_odo) < 0.05 * travel_odo, (travel, travel_odo)
    end, end_odo = se2.between(lo[0], lo[-1]), se2.between(odo[0], odo[-1])
    assert np.hypot(*(end - end_odo)[:2]) < 4.0 and abs(se2.wrap(end[2] - end_odo[2])) < math.radians(5), (end, end_odo)
    assert len(restarts) <= 3


@pytest.mark.parametrize("window", [0.5, 0.0])
def test_a_failed_match_is_searched_before_the_motion_model_is_sampled(intel, window):
    """The robot stands still at the start of Intel; an update that claims it moved 54 cm and
    turned 9 degrees puts every particle outside the hill climb's reach (measured: 1.3 cm and
    0.12 degrees off after the rescue, 0.66 m without). The rescue's window
    search brings them back to the standstill pose; without it (window 0) they stay where the
    wrong motion put them."""
    h = intel.horizontal
    odo = odometry_at_scans(intel)
    still = np.flatnonzero(np.all(np.abs(odo - odo[0]) < 1e-9, axis=1))
    cfg = CFG.slam.updated({"filter.particles": 4, "filter.rescue_window_m": window})
    pf = ParticleFilter(cfg.filter, cfg.matching, CFG.map, h.angles(), np.zeros(3), h.range_max, seed=1)
    pf.start(int(still[0]), h.ranges[still[0]])
    pf.update(int(still[-1]), h.ranges[still[-1]], np.array([-0.45, 0.3, math.radians(9)]))
    off = np.hypot(pf.X[:, 0], pf.X[:, 1])
    if window:
        assert pf.stats.rescued == 4 and pf.stats.match_failures == 0
        assert off.max() < 0.05 and np.abs(np.degrees(pf.X[:, 2])).max() < 1.0, pf.X
    else:
        assert pf.stats.match_failures == 4 and off.min() > 0.25, pf.X


def _wall_scan(n=1081, fov_deg=270.0, noise=0.03, seed=0):
    """A laser at (0, 1.2) between two walls y = 0 and y = 2.4 (a corridor along x, no end in
    range) and its beams' (cos, sin)."""
    a = np.radians(np.linspace(-fov_deg / 2, fov_deg / 2, n))
    c, s = np.cos(a), np.sin(a)
    with np.errstate(divide="ignore"):
        r = np.where(s > 0, 1.2 / s, np.where(s < 0, -1.2 / s, np.inf))
    r = r + np.random.default_rng(seed).normal(0, noise, n)
    return np.where(r <= 30, r, np.nan), c, s


def test_a_corridor_scan_leaves_the_translation_along_it_unfixed():
    from slamdesk.slam.information import scan_information, weakest_direction

    r, c, s = _wall_scan()
    even = np.arange(0, len(r), 6)
    weak = weakest_direction(scan_information(r, c, s, even))
    # the weak direction is the corridor's: along x, with almost nothing (range noise tilts the
    # fitted normals a little); across it every beam counts
    assert abs(weak.direction[0]) > 0.99
    assert weak.information < 0.3 and weak.strongest > 100
    # a single wall: the same one weak direction
    one = np.where(s < 0, r, np.nan)
    w1 = weakest_direction(scan_information(one, c, s, even))
    assert abs(w1.direction[0]) > 0.99 and w1.information < 0.3 and w1.strongest > 50
    # an end wall 8 m ahead closes the corridor: now the scan fixes x too
    with np.errstate(divide="ignore", invalid="ignore"):
        end = np.where(c > 0, 8.0 / c, np.inf)
    closed = np.where(np.isfinite(r) & (np.nan_to_num(r, nan=np.inf) < end), r, np.where(end <= 30, end, np.nan))
    closed = closed + np.random.default_rng(1).normal(0, 0.03, len(r)) * np.isfinite(end)
    w2 = weakest_direction(scan_information(closed, c, s, even))
    assert w2.information > 3


def _raycast(segments, origin, c, s):
    """Ranges from `origin` along (c, s) to the nearest of the segments [(x0, y0, x1, y1)]."""
    r = np.full(len(c), np.inf)
    for x0, y0, x1, y1 in segments:
        ex, ey = x1 - x0, y1 - y0
        ox, oy = x0 - origin[0], y0 - origin[1]
        den = c * ey - s * ex
        with np.errstate(divide="ignore", invalid="ignore"):
            t = (ox * ey - oy * ex) / den
            u = (ox * s - oy * c) / den
        hit = (np.abs(den) > 1e-12) & (t > 0) & (u >= 0) & (u <= 1)
        r = np.where(hit & (t < r), t, r)
    return r


def test_smoothed_ranges_average_the_noise_along_a_surface_and_not_across_an_edge():
    """kernels.smooth_ranges, as the matchers use it for a 1,081-beam laser matched at every 7th
    beam (matching.smooth_ranges): on walls met at every angle the matched beams' range noise
    falls by more than half (sqrt(7): 2.6x for a fit of 7), with no bias; at the edge of a post
    1 m in front of the wall no beam is averaged across the gap."""
    from slamdesk.slam.kernels import smooth_ranges

    a = np.radians(np.linspace(-135, 135, 1081))
    c, s = np.cos(a), np.sin(a)
    segs = [(-40, 2.4, 40, 2.4), (-40, 0, 40, 0), (2.0, 1.4, 2.6, 1.4)]  # a corridor; a post's face ahead
    truth = _raycast(segs, (0.0, 1.2), c, s)
    truth = np.where(truth <= 30, truth, np.nan)
    r = (truth + np.random.default_rng(5).normal(0, 0.03, len(a))).astype(np.float32)
    idx = np.arange(0, len(a), 7)
    sm = smooth_ranges(r, c, s, idx, 3, 1 / math.tan(math.radians(CFG.slam.matching.chord_min_incidence_deg)))
    ok = np.isfinite(truth[idx])
    raw_err, sm_err = (r[idx] - truth[idx])[ok], (sm - truth[idx])[ok]
    assert np.sqrt(np.mean(sm_err ** 2)) < 0.5 * np.sqrt(np.mean(raw_err ** 2))
    assert abs(float(np.mean(sm_err))) < 0.003
    # the beams either side of the post's edges: each stays on its own surface (within 4 noise sigmas)
    edges = np.flatnonzero(np.abs(np.diff(truth)) > 0.5)
    near = [i for i, k in enumerate(idx) if ok[i] and np.min(np.abs(edges - k)) <= 3]
    assert near and np.max(np.abs(sm[near] - truth[idx][near])) < 0.12
    assert np.array_equal(smooth_ranges(r, c, s, idx, 0, 7.1), r[idx], equal_nan=True)  # half 0: as they are


def test_a_door_frame_is_more_than_the_noise_of_a_plain_wall():
    from slamdesk.slam.information import scan_information, weakest_direction

    a = np.radians(np.linspace(-135, 135, 1081))
    c, s = np.cos(a), np.sin(a)
    walls = [(-40, 2.4, 40, 2.4)]
    plain = walls + [(-40, 0, 40, 0)]
    # a door recess 15 cm deep, 1 m wide, 2 m ahead in the wall y = 0: its far jamb faces the laser
    door = walls + [(-40, 0, 2, 0), (2, 0, 2, -0.15), (2, -0.15, 3, -0.15), (3, -0.15, 3, 0), (3, 0, 40, 0)]
    even = np.arange(0, len(a), 6)
    info = {}
    for name, segs in (("plain", plain), ("door", door)):
        r = _raycast(segs, (0.0, 1.2), c, s) + np.random.default_rng(3).normal(0, 0.03, len(a))
        info[name] = weakest_direction(scan_information(np.where(r <= 30, r, np.nan), c, s, even)).information
    assert info["plain"] < 0.3 and info["door"] > 3 * info["plain"]


def test_a_far_end_wall_seen_by_beams_far_apart_fixes_the_corridor():
    """A 2.4 m corridor seen by a 1-degree laser: the end wall 18 m ahead is hit by 7 beams 0.3 m
    apart, too few for the 0.25 m neighbourhood a surface is fitted to; fitted to the 5 nearest
    hits within 2 m it is a surface across the corridor, and the scan fixes the motion along
    it. Without the end wall the corridor is as unconstrained as before."""
    from slamdesk.slam.information import scan_information, weakest_direction

    a = np.radians(np.linspace(-90, 90, 181))
    c, s = np.cos(a), np.sin(a)
    sides = [(-40, 0, 40, 0), (-40, 2.4, 40, 2.4)]
    info = {}
    for name, segs in (("end wall", sides + [(18, 0, 18, 2.4)]), ("open", sides)):
        r = _raycast(segs, (0.0, 1.2), c, s) + np.random.default_rng(5).normal(0, 0.02, len(a))
        w = weakest_direction(scan_information(np.where(r <= 30, r, np.nan), c, s, np.arange(len(a))))
        info[name] = (w.information, abs(w.direction[0]))
    assert info["open"][0] < CFG.slam.matching.weak_information and info["open"][1] > 0.99
    assert info["end wall"][0] > 3


def test_an_end_wall_hit_by_three_beams_fixes_the_corridor():
    """A 1.8 m corridor seen by a 1-degree laser, the end wall 31 m ahead: 3 hits on it, 0.54 m
    apart. The middle one, fitted to its two neighbours, fixes the motion along the corridor (one
    beam's worth); its neighbours, the wall's last hits, fix nothing, nor does a wall 0.9 m wide
    there (one hit). With 5 hits needed for a fit, as before, the 3 fixed nothing."""
    from slamdesk.slam.information import scan_information, weakest_direction

    a = np.radians(np.linspace(-90, 90, 181))
    c, s = np.cos(a), np.sin(a)
    sides = [(-40, 0, 40, 0), (-40, 1.8, 40, 1.8)]
    info = {}
    for name, segs in (("3 hits", sides + [(31, 0, 31, 1.8)]), ("1 hit", sides + [(31, 0.45, 31, 1.35)]),
                       ("open", sides)):
        r = _raycast(segs, (0.0, 0.9), c, s) + np.random.default_rng(5).normal(0, 0.02, len(a))
        info[name] = weakest_direction(scan_information(np.where(r <= 80, r, np.nan), c, s, np.arange(len(a))))
    weak = CFG.slam.matching.weak_information
    assert info["open"].information < weak and abs(info["open"].direction[0]) > 0.99
    assert info["1 hit"].information < weak
    assert 0.8 < info["3 hits"].information < 1.5


def test_with_wheels_the_particles_maps_keep_the_hits_alone():
    """With wheel odometry the filter's maps do not join neighbouring hits
    (slam.filter.chords_with_wheels: the wheels hold the motion along a corridor, and generated
    worlds 1006 and 1008 mapped better without the chords); without wheels they do. A 1-degree scan of a wall 20 m ahead: its 41 hits alone, or the wall between them."""
    from slamdesk.slam.rbpf import ParticleFilter

    a = np.radians(np.linspace(-20, 20, 41))
    r = _raycast([(20, -8, 20, 8)], (0.0, 0.0), np.cos(a), np.sin(a))
    r = np.where(np.isfinite(r), r, np.nan)
    cells = {}
    for wheels in (False, True):
        pf = ParticleFilter(CFG.slam.filter.model_copy(update={"particles": 1}), CFG.slam.matching, CFG.map, a,
                            np.zeros(3), 30.0, 0, None, wheels)
        pf.start(0, r)
        C = pf.maps.C
        cells[wheels] = sum(int((C[sl, :, :, 0] > 0).sum()) for sl in pf.maps.TAB[0].ravel() if sl >= 0)
    assert cells[True] <= 41 + 2, cells
    assert cells[False] > 4 * cells[True], cells


def test_the_maps_join_neighbouring_hits_along_a_surface_and_not_across_an_edge():
    """A 1-degree scan of a wall 20 m ahead with a gap onto a wall 28 m ahead: the cells between
    neighbouring hits on each wall are hits too (the chords), the cells between the near wall's
    last hit and the far wall's first (an edge and what lies behind it) are not; without chords
    (90 degrees) only the beams' own cells are."""
    from slamdesk.slam.grid import GridSpec
    from slamdesk.slam.rbpf import TileMaps

    a = np.radians(np.linspace(-20, 20, 41))
    c, s = np.cos(a), np.sin(a)
    r = _raycast([(20, -8, 20, 1.0), (28, 2.0, 28, 12)], (0.0, 0.0), c, s)
    r = np.where(np.isfinite(r), r, np.nan)
    hits = {}
    for deg in (8.0, 90.0):
        maps = TileMaps(1, GridSpec(0.05, CFG.map.grid_size, 64), slots=512)
        maps.ensure_covers(-100, -400, 800, 400)
        maps.ensure_free(2048)
        sin_ = 2.0 if deg >= 90 else math.sin(math.radians(deg))
        maps.FREE, maps.nfree, _ = kernels.integrate_particles(
            maps.TAB, *maps.t0, maps.C, maps.REF, maps.FREE, maps.nfree, 2048, maps.shift, 0.05, maps.half,
            np.zeros((1, 3)), r, c, s, 30.0, 30.0, sin_)
        grid = np.zeros((900, 800))
        for (u, v), sl in np.ndenumerate(maps.TAB[0]):
            if sl >= 0:
                ti, tj = u + maps.t0[0], v + maps.t0[1]
                i0, j0 = ti * maps.n - maps.half + 100, tj * maps.n - maps.half + 400
                blk = maps.C[sl, :, :, 0]
                ok = (i0 >= 0) & (j0 >= 0) & (i0 + maps.n <= 900) & (j0 + maps.n <= 800)
                if ok:
                    grid[i0:i0 + maps.n, j0:j0 + maps.n] = blk
        hits[deg] = grid
    cell = lambda x, y: (int(np.floor(x / 0.05)) + 100, int(np.floor(y / 0.05)) + 400)  # noqa: E731
    near = [cell(20.0, y) for y in np.arange(-6.9, 0.6, 0.05)]  # along the near wall, between its hits
    along = np.mean([hits[8.0][i - 1:i + 2, j].max() > 0 for i, j in near])
    assert along > 0.95, along
    assert np.mean([hits[90.0][i - 1:i + 2, j].max() > 0 for i, j in near]) < 0.3
    # the edge: from the near wall's last hit (y < 1) to the far wall's first (y > 2), x 20.5-27.5
    gap = [cell(x, 1.0 + (x - 20) / 8 * 1.2) for x in np.arange(20.5, 27.5, 0.05)]
    assert not any(hits[8.0][i - 1:i + 2, j - 1:j + 2].max() > 0 for i, j in gap)


def test_weak_stretches_are_runs_of_unfixed_scans_and_failed_updates():
    from slamdesk.config import SlamConfig
    from slamdesk.slam.uncertainty import weak_stretches

    cfg, weak_information = SlamConfig().uncertainty, SlamConfig().matching.weak_information
    # 400 scans along x at 1 cm each (4 m), the rig heading north (pi / 2), the laser turned
    # back by 90 degrees on its mount: the sensor frame's x is the map's x
    N = 400
    poses = np.stack([np.arange(N) * 0.01, np.zeros(N), np.full(N, np.pi / 2)], 1)
    mount = np.array([0.0, 0.0, -np.pi / 2])
    weakness = np.column_stack([np.full(N, 50.0), np.zeros(N), np.ones(N)])
    weakness[100:250] = [0.1, 1.0, 0.0]  # 1.5 m unconstrained along the sensor's x
    weakness[385:400] = [0.1, 1.0, 0.0]  # 0.15 m, 1.4 m on: too short alone
    weakness[5] = np.nan  # no surfaces: not a sign either way
    got = weak_stretches(poses, mount, weakness, [], cfg, weak_information)
    assert [(w.first_scan, w.last_scan, w.reasons) for w in got] == [(100, 249, ["unconstrained"])]
    assert got[0].length_m == pytest.approx(1.49) and got[0].information == pytest.approx(0.1)
    assert got[0].direction_deg == pytest.approx(0.0, abs=1e-6) or got[0].direction_deg == pytest.approx(180.0)
    # an update whose particles' matches mostly failed covers the scans since the update before
    # it; runs closer than uncertainty.merge_gap_m are one stretch
    got = weak_stretches(poses, mount, weakness, [(250, 0.0, 0.01), (270, 0.8, 0.02), (290, 0.0, 0.01)], cfg,
                         weak_information)
    assert [(w.first_scan, w.last_scan) for w in got] == [(100, 270)]
    assert got[0].reasons == ["unconstrained", "failed_match"] and got[0].failed_fraction == pytest.approx(0.8)
    # particles that lost track (spread over uncertainty.spread_m), however short the stretch
    got = weak_stretches(poses, mount, np.column_stack([np.full(N, 50.0), np.zeros(N), np.ones(N)]),
                         [(10, 0.0, 0.01), (20, 0.0, 0.9)], cfg, weak_information)
    assert [(w.first_scan, w.last_scan, w.reasons) for w in got] == [(11, 20, ["particles_disagree"])]


def test_the_odometry_check_keeps_the_wheels_along_a_weak_axis():
    """Where a scan leaves a direction unfixed, the LiDAR-odometry check of the wheels' motion
    takes the wheels' component along it and its own across it."""
    from slamdesk.slam.rbpf import hold_weak_axis

    u, lo = np.array([0.50, 0.01, 0.02]), np.array([0.30, 0.03, 0.025])  # LiDAR odometry stalled along x
    held = hold_weak_axis(lo, u, np.array([1.0, 0.0]))
    np.testing.assert_allclose(held, [0.50, 0.03, 0.025])
    d = np.array([math.cos(0.3), math.sin(0.3)])  # any axis: only the component along it changes
    held = hold_weak_axis(lo, u, d)
    assert (held[:2] - u[:2]) @ d == pytest.approx(0.0, abs=1e-12)
    assert (held[:2] - lo[:2]) @ np.array([-d[1], d[0]]) == pytest.approx(0.0, abs=1e-12)


def _corridor(L: float, odometry: bool, laser=None):
    from slamdesk.recording.simulator.world import LidarModel, Rig, RigPath, Wall, World

    lower = [(0.0, 0.0), (4.0, 0.0), (4.0, -0.15), (5.0, -0.15), (5.0, 0.0), (L, 0.0)]  # a door near the start
    return World(name="corridor", walls=[Wall(points=lower), Wall(points=[(L, 0), (L, 2.4)]),
                                         Wall(points=[(L, 2.4), (0, 2.4)]), Wall(points=[(0, 2.4), (0, 0)])],
                 path=RigPath(waypoints=[(2.0, 1.2), (L - 2.0, 1.2)], speed=1.5),
                 rig=Rig(horizontal=laser or LidarModel(), vertical=None, camera=None, odometry=odometry))


def test_a_walk_that_starts_with_the_end_wall_beyond_the_free_range_keeps_its_length():
    """A plain 40 m corridor walked without odometry with a SICK-like laser (181 beams, 1 degree,
    80 m): from the start the end wall is 38 m ahead, past the maps' 30 m of free space, and its
    hits are 0.65 m apart. LiDAR odometry's local maps keep those hits, joined along the wall,
    so the walk is measured from the first step; matched against hits alone it stood still
    until the wall came within 30 m (8 m of the walk lost; generated worlds 17 and 38 diverged
    so). LiDAR odometry keeps the length within 1% (measured 0.05%), the whole slam stage within
    2% (1.4%: the filter's own maps keep hits to 30 m only, and for the first 8 m see nothing
    along the corridor)."""
    from slamdesk.recording.simulator.sim import simulate
    from slamdesk.recording.simulator.world import LidarModel
    from slamdesk.slam.mapper import run_slam

    sick = LidarModel(fov_deg=180.0, beams=181, rate_hz=15.0, range_max=80.0, range_noise=0.02)
    rec = simulate(_corridor(40.0, odometry=False, laser=sick), seed=0)
    h = rec.horizontal
    walked = rec.ground_truth.poses[-1, 0] - rec.ground_truth.poses[0, 0]
    lo = lidar_odometry(h.timestamps, h.ranges, h.angles(), se2.from_matrix(h.T_base_sensor), h.range_max, CFG.slam,
                        CFG.map, beams=h.match_beams(CFG.slam.matching.max_beams))
    assert abs(float(np.hypot(*(lo[-1, :2] - lo[0, :2]))) - walked) < 0.01 * walked
    res = run_slam(rec, CFG)
    est = float(np.hypot(*(res.poses[-1, :2] - res.poses[0, :2])))
    assert abs(est - walked) < 0.02 * walked, (est, walked)


def test_a_corridor_longer_than_the_range_with_odometry_keeps_its_length():
    """The 70 m plain corridor with drifting wheel odometry (0.3 degrees a metre): LiDAR
    odometry stalls there, and the check used to pick it; now the filter keeps the wheels along
    the corridor: the along-track error stays below 1% of the walk, and the stretch is flagged."""
    from slamdesk.config import PipelineConfig
    from slamdesk.recording.simulator.sim import simulate
    from slamdesk.slam.mapper import run_slam

    rec = simulate(_corridor(70.0, odometry=True), seed=0)
    res = run_slam(rec, PipelineConfig())
    truth = rec.ground_truth.poses
    walked = truth[-1, 0] - truth[0, 0]
    est = float(np.hypot(*(res.poses[-1, :2] - res.poses[0, :2])))
    assert abs(est - walked) < 0.01 * walked, (est, walked)
    assert res.stats["weak_axis_held"] > 10
    assert any("unconstrained" in w.reasons for w in res.weak_stretches)
    # the simulated wheels track the filter, so the graph's edges along the corridor carry them too
    assert res.stats["wheel_disagreement"] < CFG.slam.keyframes.wheels_max_disagreement
    assert res.stats["edges_fused_with_wheels"] > 10
    # a straight walk has no jump back onto an earlier pass: no edge takes the wheels' sideways motion
    assert res.stats["edges_where_the_filter_jumped_sideways"] == 0


def test_lidar_odometry_keeps_walking_when_a_far_wall_comes_into_range():
    """The 70 m plain corridor without odometry: LiDAR odometry holds the walker's velocity where
    no end wall is in range, and where the end wall comes into range (30 m ahead) the scan looks
    fixed along the corridor, but the wall is not yet in the local map. Counted as fixed, the
    match there followed its own prediction and slid back 34 cm in four scans (generated world 5
    did so in both of its corridors at each lap). The scan's information is now that of the
    beams that found the local map: over every quarter of a second the rig moves on by more than
    half of what it walked (measured: at least 0.73 of it; before, 0.16), and the length is
    within 1% (measured 0.57%; 1.2% before)."""
    from slamdesk.recording.model import interpolate_poses
    from slamdesk.recording.simulator.sim import simulate

    rec = simulate(_corridor(70.0, odometry=False), seed=0)
    h = rec.horizontal
    lo = lidar_odometry(h.timestamps, h.ranges, h.angles(), se2.from_matrix(h.T_base_sensor), h.range_max, CFG.slam,
                        CFG.map, beams=h.match_beams(CFG.slam.matching.max_beams))
    along = np.array([se2.between(lo[0], p)[0] for p in lo])
    truth = interpolate_poses(rec.ground_truth.timestamps, rec.ground_truth.poses, h.timestamps)[:, 0]
    w = int(round(0.25 / float(np.median(np.diff(h.timestamps)))))
    ratio = (along[w:] - along[:-w]) / (truth[w:] - truth[:-w])
    assert ratio.min() > 0.5, (ratio.argmin(), ratio.min())
    walked = rec.ground_truth.poses[-1, 0] - rec.ground_truth.poses[0, 0]
    assert abs(float(np.hypot(*(lo[-1, :2] - lo[0, :2]))) - walked) < 0.01 * walked


def test_a_corridor_longer_than_the_range_is_flagged(tmp_path):
    """A 70 m plain corridor walked without odometry (the laser's 30 m never reaches both ends):
    the slam stage flags the stretch where no end is in range, and only around there; and
    LiDAR odometry keeps the walker's velocity along it (it used to stall there: 52% short), and
    so does the filter (its matches keep LiDAR odometry's motion along the corridor where the
    scan leaves it unfixed): the length within 1% (measured 0.66%; 1.3% with the filter's
    matches free along it)."""
    from slamdesk.config import PipelineConfig
    from slamdesk.recording.simulator.sim import simulate
    from slamdesk.slam.mapper import run_slam

    L = 70.0
    rec = simulate(_corridor(L, odometry=False), seed=0)
    res = run_slam(rec, PipelineConfig())
    x = rec.ground_truth.poses[:, 0]
    flagged = np.zeros(len(x), bool)
    for w in res.weak_stretches:
        flagged[w.first_scan:w.last_scan + 1] = True
    assert res.stats["weak_stretches"] >= 1 and any("unconstrained" in w.reasons for w in res.weak_stretches)
    # the laser looks ahead (270 degrees): from 10 m on the start's door is behind it and the end
    # wall further than 30 m ahead until x = 40; all of that is flagged
    blind = (x > 12) & (x < 38)
    assert flagged[blind].mean() > 0.95, flagged[blind].mean()
    # the last stretch of the walk sees the end wall: not flagged
    assert not flagged[x > L - 10].any()
    walked = x[-1] - x[0]
    est = float(np.hypot(*(res.poses[-1, :2] - res.poses[0, :2])))
    assert abs(est - walked) < 0.01 * walked, (est, walked)


def test_the_parallel_climb_is_the_same_climb_and_the_tile_count_is_exact():
    """LiDAR odometry's climb scores each round's moves on every core: it must end where the
    serial climb ends, bit for bit, from starts all round a room's true pose. The tiles a scan
    reaches (scan_tile_box, a bitmap) against numpy's count of the same samples."""
    if numba.get_num_threads() < 2:  # a pytest-xdist worker keeps numba to one thread (conftest.py)
        env = {k: v for k, v in os.environ.items() if k != "PYTEST_XDIST_WORKER"} | {"NUMBA_NUM_THREADS": "2"}
        r = subprocess.run([sys.executable, "-m", "pytest", "-q", "-n0", "-p", "no:cacheprovider",
                            f"{__file__}::test_the_parallel_climb_is_the_same_climb_and_the_tile_count_is_exact"],
                           env=env, capture_output=True, text=True)
        assert r.returncode == 0, r.stdout[-3000:]
        return
    angles = np.radians(np.linspace(-135, 135, 1081))

    def room(sensor, half=(6.0, 4.0)):  # a box room seen from inside
        d = np.stack([np.cos(angles + sensor[2]), np.sin(angles + sensor[2])], 1)
        with np.errstate(divide="ignore", invalid="ignore"):
            tx = np.where(d[:, 0] > 0, (half[0] - sensor[0]) / d[:, 0], (-half[0] - sensor[0]) / d[:, 0])
            ty = np.where(d[:, 1] > 0, (half[1] - sensor[1]) / d[:, 1], (-half[1] - sensor[1]) / d[:, 1])
        return np.minimum(tx, ty)

    sm = ScanMatcher(angles, np.zeros(3), 30.0, CFG.slam.matching, CFG.map)
    rng = np.random.default_rng(1)
    for _ in range(8):
        p = np.array([rng.uniform(-2, 2), rng.uniform(-1, 1), rng.uniform(-3, 3)])
        sm.add_scan(p, room(p) + rng.normal(0, 0.01, len(angles)))
    pf = sm._pf
    tm = pf.tile_map(pf.maps.TAB[0])
    truth = np.array([0.5, -0.3, 0.4])
    beams = pf.beam_set(pf.matchable(room(truth)[pf.match_idx] + rng.normal(0, 0.01, len(pf.match_idx))))
    lik = pf.likelihood()
    for _ in range(12):
        x, y, th = truth + rng.normal(0, [0.05, 0.05, 0.03])
        serial = kernels.hill_climb(tm, x, y, th, beams, lik, 0.05, 0.05, 5, 0)
        parallel = kernels.hill_climb_parallel(tm, x, y, th, beams, lik, 0.05, 0.05, 5, 0)
        assert serial == parallel
        assert math.hypot(serial[0] - truth[0], serial[1] - truth[1]) < 0.02
    n, res, half, step, max_free = 32, 0.05, 1 << 15, 0.8, 20.0
    r = kernels.as_ranges(room(truth))  # float32, as the readers give them
    r[::7] = np.nan
    i_min, j_min, i_max, j_max, tiles = kernels.scan_tile_box(truth[0], truth[1], truth[2], r, angles, max_free,
                                                              step, res, half, n)
    ok = np.isfinite(r)
    d = np.minimum(np.arange(int(np.ceil(max_free / step)) + 1)[None] * step, np.minimum(r[ok], max_free)[:, None])
    a = angles[ok, None] + truth[2]
    ci = np.floor((truth[0] + d * np.cos(a)) / res).astype(np.int64) + half
    cj = np.floor((truth[1] + d * np.sin(a)) / res).astype(np.int64) + half
    assert (i_min, j_min, i_max, j_max) == (ci.min(), cj.min(), ci.max(), cj.max())
    assert tiles == np.unique((ci // n) * (1 << 20) + cj // n).size


def _box_room(angles, sensor, half=(6.0, 4.0)):
    """The ranges of a box room seen from inside, from sensor pose (x, y, theta)."""
    d = np.stack([np.cos(angles + sensor[2]), np.sin(angles + sensor[2])], 1)
    with np.errstate(divide="ignore", invalid="ignore"):
        tx = np.where(d[:, 0] > 0, (half[0] - sensor[0]) / d[:, 0], (-half[0] - sensor[0]) / d[:, 0])
        ty = np.where(d[:, 1] > 0, (half[1] - sensor[1]) / d[:, 1], (-half[1] - sensor[1]) / d[:, 1])
    return np.minimum(tx, ty)


def test_gauss_newton_finishes_the_climb_at_the_peak_of_its_score():
    """A box room mapped from 8 scans, a ninth matched from 60 starts up to ~5 cm and 2 degrees
    off. The climb alone (5 halvings) ends wherever its 1.6 mm steps stop (0.5 mm spread); two
    levels of climb and the Gauss-Newton steps (slam.matching.finished_map_gauss_newton = 4) end on the score's
    peak from every start, scoring at least as much, on one core and
    on two."""
    angles = np.radians(np.linspace(-135, 135, 1081))
    sm = ScanMatcher(angles, np.zeros(3), 30.0, CFG.slam.matching, CFG.map)
    rng = np.random.default_rng(1)
    for _ in range(8):
        p = np.array([rng.uniform(-2, 2), rng.uniform(-1, 1), rng.uniform(-3, 3)])
        sm.add_scan(p, _box_room(angles, p) + rng.normal(0, 0.01, len(angles)))
    pf = sm._pf
    tm, lik = pf.tile_map(pf.maps.TAB[0]), pf.likelihood()
    truth = np.array([0.5, -0.3, 0.4])
    beams = pf.beam_set(pf.matchable(_box_room(angles, truth)[pf.match_idx] + rng.normal(0, 0.01, len(pf.match_idx))))
    fast = CFG.slam.updated({"matching.finished_map_gauss_newton": 4})
    halvings, polish = fast.matching.climb(fast.matching.iterations, finished_map=True)
    assert (halvings, polish) == (1, 4) and CFG.slam.matching.climb(5, finished_map=True) == (5, 0)
    climbed, polished = [], []
    for _ in range(60):
        x, y, th = truth + rng.normal(0, [0.05, 0.05, 0.03])
        climbed.append(kernels.hill_climb(tm, x, y, th, beams, lik, 0.05, 0.05, 5, 0))
        polished.append(kernels.hill_climb(tm, x, y, th, beams, lik, 0.05, 0.05, halvings, polish))
        on_two = kernels.hill_climb_parallel(tm, x, y, th, beams, lik, 0.05, 0.05, halvings, polish)
        assert np.allclose(on_two, polished[-1], atol=1e-7)
    climbed, polished = np.array(climbed), np.array(polished)
    assert np.all(polished[:, 3] >= climbed[:, 3] - 1e-6)
    assert climbed[:, :2].std(0).max() > 3e-4  # the climb's own quantisation, which the polish removes
    assert polished[:, :2].std(0).max() < 1e-4 and polished[:, 2].std() < math.radians(0.005)
    assert np.abs(polished[:, :2].mean(0) - truth[:2]).max() < 0.002


def test_gauss_newton_along_a_wall_that_nothing_fixes_goes_no_further_than_its_reach():
    """A scan of one straight wall fixes the distance to it and the heading, hardly the position
    along it: the normal equations have almost no information along the wall (the far hits, too
    sparse for a line, give a little). Undamped, a step along it could be anything; the steps
    stay within the reach they are given (the climb's last step) and bring the match onto the
    wall. Where the scan leaves a direction unfixed, the filter keeps the motion's prediction
    along it anyway (slam.filter.weak_axis_from_odometry, lidar_odometry.weak_axis_from_prediction)."""
    angles = np.radians(np.linspace(-135, 135, 1081))

    def wall(sensor, y=2.0):  # the wall y = 2, endless
        dy = np.sin(angles + sensor[2])
        with np.errstate(divide="ignore", invalid="ignore"):
            t = (y - sensor[1]) / dy
        return np.where((dy > 1e-6) & (t < 20.0), t, np.nan)

    sm = ScanMatcher(angles, np.zeros(3), 30.0, CFG.slam.matching, CFG.map)
    rng = np.random.default_rng(2)
    for x in np.linspace(-3, 3, 13):
        p = np.array([x, 0.0, math.pi / 2])
        sm.add_scan(p, wall(p) + rng.normal(0, 0.01, len(angles)))
    pf = sm._pf
    tm, lik = pf.tile_map(pf.maps.TAB[0]), pf.likelihood()
    truth = np.array([0.37, 0.0, math.pi / 2])
    beams = pf.beam_set(pf.matchable(wall(truth)[pf.match_idx] + rng.normal(0, 0.01, len(pf.match_idx))))
    q = np.zeros(10)
    kernels.normal_equations(tm, *truth, beams, lik, 0, len(beams.ranges), q)
    H = np.array([[q[0], q[1], q[2]], [q[1], q[3], q[4]], [q[2], q[4], q[5]]])
    assert H[0, 0] < 0.02 * H[1, 1]  # along the wall
    for along in (0.03, 0.0, -0.03):
        start = truth + np.array([along, 0.012, 0.004])  # 1.2 cm off the wall, 0.23 degrees
        reach = 0.025
        score = kernels.score_pose(tm, *start, beams, lik)[0]
        one = kernels.gauss_newton_polish(tm, *start, score, beams, lik, reach, 0.025, 1)
        assert math.hypot(one[0] - start[0], one[1] - start[1]) <= reach + 1e-9
        x, y, th, _ = kernels.gauss_newton_polish(tm, *start, score, beams, lik, reach, 0.025, 4)
        assert abs(y - truth[1]) < 0.002 and abs(th - truth[2]) < math.radians(0.05)


def test_with_wheel_odometry_the_particles_are_drawn_narrower():
    """Along a corridor the proposal's fitted spread is its 1 cm grid's own (~8 mm), not the
    scan's; with wheel odometry the particles are drawn with slam.filter.proposal_spread_wheels of it
    (docs/slam.md), with LiDAR odometry as the motion with all of it."""
    from slamdesk.config import PipelineConfig
    from slamdesk.recording.simulator.sim import simulate
    from slamdesk.slam.rbpf import ParticleFilter
    from slamdesk import se2

    rec = simulate(_corridor(14.0, odometry=True), seed=0)
    h, truth = rec.horizontal, rec.ground_truth.poses
    k = int(np.searchsorted(truth[:, 0] - truth[0, 0], 0.5))
    cfg = PipelineConfig()
    mount = se2.from_matrix(h.T_base_sensor)
    spread = {}
    for wheels in (True, False):
        pf = ParticleFilter(cfg.slam.filter, cfg.slam.matching, cfg.map, h.angles(), mount, h.range_max, seed=3,
                            beams=h.match_beams(cfg.slam.matching.max_beams), wheels=wheels)
        pf.start(0, h.ranges[0])
        pf.update(k, h.ranges[k], se2.between(truth[0], truth[k]))
        spread[wheels] = float(pf.X[:, 0].std())
    ratio = spread[True] / spread[False]
    assert abs(ratio - cfg.slam.filter.proposal_spread_wheels) < 0.05, spread
    assert spread[False] > 0.004, spread  # the grid's own spread along the corridor
