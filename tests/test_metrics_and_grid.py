import math

import numpy as np
import pytest

from slamdesk.metrics.relations import evaluate_relations
from slamdesk import se2
from slamdesk.slam.grid import GridSpec, integrate_scans, occupancy


def test_relation_error_of_a_known_perturbation():
    t = np.array([10.0, 11.0, 12.0])
    truth = np.array([[0, 0, 0], [1, 0, math.pi / 2], [1, 1, math.pi]], dtype=float)
    rel = []
    for a, b in [(0, 1), (1, 2), (0, 2)]:
        d = se2.between(truth[a], truth[b])
        rel.append([t[a], t[b], d[0], d[1], 0, 0, 0, d[2]])
    rel = np.array(rel)
    assert evaluate_relations(t, truth, rel).trans_mean == pytest.approx(0, abs=1e-12)
    est = truth.copy()
    est[2, :2] += [0.3, 0.4]  # the last pose 0.5 m off, 2 degrees turned
    est[2, 2] += math.radians(2)
    res = evaluate_relations(t, est, rel)
    np.testing.assert_allclose(res.trans_errors, [0, 0.5, 0.5], atol=1e-12)
    np.testing.assert_allclose(res.rot_errors_deg, [0, 2, 2], atol=1e-9)
    assert res.missing == 0
    res = evaluate_relations(t[:2], est[:2], rel)
    assert res.count == 1 and res.missing == 2


def test_tiles_only_where_points_fall_and_counts_by_ray():
    spec = GridSpec(resolution=0.1, grid_size=1024, tile_size=16)
    # one beam straight ahead from the origin to a wall 3.05 m away
    g = integrate_scans(spec, np.array([[0.0, 0.0, 0.0]]), np.array([[3.05]]), np.array([0.0]))
    H, M, (i0, j0, i1, j1) = g.dense()
    c = spec.grid_size // 2
    assert (i0, j0, i1, j1) == (c, c, c + 30, c)  # 31 cells along +x, one row
    assert H[-1, 0] == 1 and H.sum() == 1  # the end cell is hit
    assert M[:-1, 0].tolist() == [1] * 30  # each crossed cell missed once per scan
    assert sorted(g.tiles) == [(c // 16, c // 16), (c // 16 + 1, c // 16)]  # 31 cells span two tiles
    g2 = integrate_scans(spec, np.array([[0.0, 0.0, 0.0]] * 3), np.array([[3.05]] * 3), np.array([0.0]), grid=g)
    H, M, _ = g2.dense()
    p = occupancy(H, M)
    assert p[-1, 0] == 1.0 and p[0, 0] == 0.0
    assert np.isnan(occupancy(np.zeros((1, 1)), np.zeros((1, 1))))[0, 0]


def test_no_return_beams_mark_nothing():
    spec = GridSpec(0.1, 1024, 16)
    g = integrate_scans(spec, np.zeros((1, 3)), np.array([[np.nan, np.nan]]), np.array([0.0, 1.0]))
    assert g.tiles == {} and g.bounds() is None


def test_compiled_counts_equal_the_numpy_reference(office):
    """The sub-maps' kernel counts exactly what scan_cells counts, on simulated 1,081-beam scans
    with missing returns, into a grid that already has counts."""
    from slamdesk.recording import read_recording
    from slamdesk.recording.model import interpolate_poses
    from slamdesk.slam.grid import integrate_scans_reference

    rec = read_recording(office)
    h, gt = rec.horizontal, rec.ground_truth
    poses = interpolate_poses(gt.timestamps, gt.poses, h.timestamps)[:600:15]
    spec = GridSpec(0.05, 65536, 32)
    a = integrate_scans(spec, poses[:20], h.ranges[:600:15][:20], h.angles(), 12.0)
    b = integrate_scans_reference(spec, poses[:20], h.ranges[:600:15][:20], h.angles(), 12.0)
    integrate_scans(spec, poses[20:], h.ranges[:600:15][20:], h.angles(), 12.0, a)
    integrate_scans_reference(spec, poses[20:], h.ranges[:600:15][20:], h.angles(), 12.0, b)
    assert set(a.tiles) == set(b.tiles) and len(a.tiles) > 10
    for k in b.tiles:
        assert np.array_equal(a.tiles[k][0], b.tiles[k][0]) and np.array_equal(a.tiles[k][1], b.tiles[k][1]), k


def test_rigid_fit_recovers_a_rotation_and_a_shift():
    from slamdesk.metrics.alignment import rigid_fit_2d

    rng = np.random.default_rng(4)
    est = rng.uniform(-20, 20, (200, 2))
    a = np.radians(0.3)
    R = np.array([[np.cos(a), -np.sin(a)], [np.sin(a), np.cos(a)]])
    truth = est @ R.T + [1.5, -0.7] + rng.normal(0, 0.01, (200, 2))
    R_fit, t_fit = rigid_fit_2d(est, truth)
    assert np.degrees(np.arctan2(R_fit[1, 0], R_fit[0, 0])) == pytest.approx(0.3, abs=0.01)
    assert t_fit == pytest.approx([1.5, -0.7], abs=0.01) and np.linalg.det(R_fit) == pytest.approx(1.0)


def test_the_map_written_a_row_of_tiles_at_a_time_is_the_fused_map(tmp_path):
    """write_pgm_yaml_of (the map export of a job) against write_pgm_yaml of submaps.fuse: three
    overlapping grids of random counts (a cell seen by several, cells never seen, a tile row that
    only one grid reaches), the same PGM and YAML bytes, and the same from the grids packed as
    the sub-maps are kept (PackedGrid), whose tiles cannot be changed by mistake."""
    from slamdesk.export.occupancy import occupancy_image, occupancy_image_of, write_pgm_yaml, write_pgm_yaml_of
    from slamdesk.slam.grid import CountGrid, PackedGrid
    from slamdesk.slam.submaps import Submap, fuse

    spec = GridSpec(0.05, 65536, 16)
    rng = np.random.default_rng(3)
    grids = []
    for k in range(3):
        g = CountGrid(spec)
        for _ in range(12):
            key = (2048 + int(rng.integers(-4, 5)), 2048 + int(rng.integers(-3, 3)) + 2 * k)
            h = rng.integers(0, 3, (16, 16)).astype(np.uint32) * (rng.random((16, 16)) < 0.3)
            m = rng.integers(0, 6, (16, 16)).astype(np.uint32) * (rng.random((16, 16)) < 0.6)
            g.tiles[key] = (h.astype(np.uint32), m.astype(np.uint32))
        grids.append(g)
    whole = fuse([Submap(k, 0, 0, 0, g) for k, g in enumerate(grids)], spec)
    write_pgm_yaml(tmp_path / "whole.pgm", whole, 0.25)
    write_pgm_yaml_of(tmp_path / "rows.pgm", grids, spec, 0.25)
    assert (tmp_path / "whole.pgm").read_bytes() == (tmp_path / "rows.pgm").read_bytes()
    assert (tmp_path / "whole.yaml").read_text().replace("whole", "rows") == (tmp_path / "rows.yaml").read_text()
    assert len((tmp_path / "whole.pgm").read_bytes()) > 10_000
    packed = [PackedGrid.of(g) for g in grids]
    write_pgm_yaml_of(tmp_path / "packed.pgm", packed, spec, 0.25)
    assert (tmp_path / "packed.pgm").read_bytes() == (tmp_path / "whole.pgm").read_bytes()
    img, origin = occupancy_image(whole, 0.25)
    img_of, origin_of = occupancy_image_of(packed, spec, 0.25)
    assert np.array_equal(img, img_of) and origin == origin_of
    assert [p.bounds() for p in packed] == [g.bounds() for g in grids]
    key = next(iter(packed[0].tiles))
    with pytest.raises(ValueError):
        packed[0].tiles[key][0][0, 0] += 1  # a change to an unpacked copy would be lost
    with pytest.raises(TypeError):
        packed[0].merge(grids[1])
