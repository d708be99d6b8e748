"""The 3D cloud: assembly along the trajectory, colouring with occlusion, the exports read back
by other libraries, and the cloud stage on the simulated office loop against the world's truth."""

from __future__ import annotations

import math

import numpy as np
import pytest

from slamdesk.cloud import Cloud, ColourOptions, assemble, colour_cloud, voxel_downsample
from slamdesk.export.pointcloud import write_cloud
from slamdesk.recording.model import Camera, CameraModel, ScanStream
from slamdesk.recording.simulator.sim import (R_BASE_VERTICAL, compile_world, mount, render_panorama,
                                              world_from_base)
from slamdesk.recording.simulator.truth import surface_distance
from slamdesk.recording.simulator.world import Appearance, Cylinder, RigPath, Wall, World


def _one_beam_stream(r: float, angle: float, t: float, T_bs: np.ndarray) -> ScanStream:
    return ScanStream(np.array([t]), np.array([[r]], np.float32), angle, 0.01, 0.1, 30.0, T_bs)


def test_a_beam_lands_where_the_pose_and_the_mounting_put_it():
    # the vertical LiDAR turned 90 degrees (its x axis up), 0.3 m behind and 1.2 m above the base
    T_bs = mount((-0.3, 0.0, 1.2), R_BASE_VERTICAL)
    # a beam at +60 degrees from the sensor's x axis (up) towards its y axis (the base's left)
    stream = _one_beam_stream(2.0, math.radians(60), 5.0, T_bs)
    # the base moves from (1, 2) heading 90 degrees to (3, 2) heading 90 degrees + 20: at t = 5,
    # halfway, it is at (2, 2) heading 100 degrees
    traj_t = np.array([4.0, 6.0])
    traj = np.array([[1.0, 2.0, math.radians(90)], [3.0, 2.0, math.radians(110)]])
    cloud = assemble(stream, traj_t, traj)
    # by hand: in the base frame the beam goes 2 sin 60 to the left and 2 cos 60 up from the sensor
    base = np.array([-0.3, 2 * math.sin(math.radians(60)), 1.2 + 2 * math.cos(math.radians(60))])
    th = math.radians(100)
    expected = np.array([2 + math.cos(th) * base[0] - math.sin(th) * base[1],
                         2 + math.sin(th) * base[0] + math.cos(th) * base[1], base[2]])
    assert len(cloud) == 1
    np.testing.assert_allclose(cloud.xyz[0], expected, atol=1e-9)
    # the mounting inverted lands elsewhere (so the test would catch it)
    wrong = assemble(_one_beam_stream(2.0, math.radians(60), 5.0, np.linalg.inv(T_bs)), traj_t, traj)
    assert np.linalg.norm(wrong.xyz[0] - expected) > 0.5
    # scans outside the trajectory's time span are left out, not clamped
    assert len(assemble(_one_beam_stream(2.0, 0.0, 7.0, T_bs), traj_t, traj)) == 0


def _street() -> World:
    """A red wall along y = 2 and a blue pillar at (0, 1) in front of it."""
    return World(name="occlusion", ceiling_height=None,
                 appearances={"red": Appearance(style="plain", colour=(200, 30, 30)),
                              "blue": Appearance(style="plain", colour=(30, 30, 200))},
                 walls=[Wall(points=[(-10, 2), (10, 2)], appearance="red", height=4.0)],
                 cylinders=[Cylinder(center=(0.0, 1.0), radius=0.3, appearance="blue", height=4.0)],
                 path=RigPath(waypoints=[(0, 0), (2, 0)]))


def test_a_simulated_wall_scan_lands_on_the_wall():
    """A vertical scan simulated from a known pose, assembled along that pose: every point lies
    on the world's surfaces (the wall, the pillar, the floor)."""
    from slamdesk.recording.simulator.sim import scan_lidar
    from slamdesk.recording.simulator.world import LidarModel

    world = _street()
    cw = compile_world(world)
    T_bs = mount((-0.1, 0.0, 1.3), R_BASE_VERTICAL)
    model = LidarModel(range_noise=0.0, dropout=0.0)
    poses = np.array([[0.5, 0.0, math.radians(10)], [1.5, 0.0, math.radians(-5)]])
    ranges, a0, da = scan_lidar(cw, world_from_base(poses), T_bs, model, np.random.default_rng(0))
    stream = ScanStream(np.array([0.0, 1.0]), ranges, a0, da, model.range_min, model.range_max, T_bs)
    cloud = assemble(stream, np.array([0.0, 1.0]), poses)
    assert len(cloud) > 500
    assert surface_distance(cw, cloud.xyz).max() < 1e-6
    wall = cloud.xyz[np.abs(cloud.xyz[:, 1] - 2.0) < 1e-6]
    assert len(wall) > 100 and wall[:, 2].max() > 3.0  # the wall, up to near its top


def test_an_occluded_point_takes_the_colour_of_its_own_surface():
    """Camera 0 sees the wall point (0, 2, 1.5) straight through the pillar, from nearer than
    camera 1, which sees it past the pillar: the point must be red (the wall) from camera 1, not
    blue (the pillar) from camera 0."""
    world = _street()
    cw = compile_world(world)
    T_bc = mount((0.0, 0.0, 1.5))
    traj_t = np.array([0.0, 1.0])
    traj = np.array([[0.0, 0.0, 0.0], [2.0, 0.0, 0.0]])
    images = [render_panorama(cw, world_from_base(traj[k:k + 1])[0] @ T_bc, 512, 256) for k in range(2)]
    cam = Camera("panorama", CameraModel("equirectangular", 512, 256), traj_t.copy(), [], T_bc)
    # the cloud: the pillar's face towards camera 0 scanned at t = 0, the wall behind it at t = 0.05
    ang = np.linspace(-math.pi, 0, 60)
    z = np.linspace(1.0, 2.0, 21)
    pillar = np.array([(0.3 * math.cos(a), 1.0 + 0.3 * math.sin(a), h) for a in ang for h in z])
    wall = np.array([(x, 2.0, h) for x in np.linspace(-0.5, 0.5, 41) for h in z])
    target = np.flatnonzero((np.abs(wall[:, 0]) < 1e-9) & (np.abs(wall[:, 2] - 1.5) < 1e-9))[0] + len(pillar)
    xyz = np.vstack([pillar, wall])
    scan = np.r_[np.zeros(len(pillar), np.int32), np.ones(len(wall), np.int32)]
    n = len(xyz)

    def coloured(options):
        c = Cloud(xyz.copy(), np.zeros((n, 3), np.uint8), np.zeros(n, bool), scan, np.full(n, -1, np.int32))
        colour_cloud(c, np.array([0.0, 0.05]), cam, traj_t, traj, options, load_image=lambda k: images[k])
        return c

    c = coloured(ColourOptions(window_s=1.5, occlusion_window_s=1.5))
    assert c.coloured[target] and c.image_index[target] == 1
    r, g, b = c.rgb[target].astype(int)
    assert r > 100 and b < 80, c.rgb[target]  # red: the wall
    front = np.flatnonzero(np.repeat((ang > -0.75 * math.pi) & (ang < -0.25 * math.pi), len(z)))
    assert c.coloured[front].all() and (c.rgb[front, 2] > 100).all()  # the pillar's face is blue
    # without the depth test (anything counts as seen) the nearer camera 0 paints it blue
    blind = coloured(ColourOptions(window_s=1.5, occlusion_window_s=1.5, tolerance_m=100.0))
    assert blind.image_index[target] == 0 and blind.rgb[target, 2] > 100


def _random_cloud(n: int = 20_000) -> Cloud:
    rng = np.random.default_rng(3)
    xyz = rng.normal(size=(n, 3)) * 20 + np.array([512_345.678, 5_401_234.567, 210.0])  # survey coordinates
    return Cloud(xyz, rng.integers(0, 256, (n, 3)).astype(np.uint8), rng.random(n) < 0.8,
                 np.arange(n, dtype=np.int32), np.zeros(n, np.int32))


def test_ply_reads_back_in_open3d(tmp_path):
    import open3d as o3d

    c = _random_cloud()
    write_cloud(c, tmp_path / "c.ply")
    pc = o3d.io.read_point_cloud(str(tmp_path / "c.ply"))
    assert len(pc.points) == len(c)
    np.testing.assert_allclose(np.asarray(pc.points), c.xyz, atol=1e-9)
    np.testing.assert_array_equal(np.round(np.asarray(pc.colors) * 255).astype(np.uint8), c.rgb)
    from plyfile import PlyData

    v = PlyData.read(str(tmp_path / "c.ply"))["vertex"]
    np.testing.assert_array_equal(v["coloured"].astype(bool), c.coloured)


@pytest.mark.parametrize("suffix", ["las", "laz"])
def test_las_reads_back_in_laspy(tmp_path, suffix):
    import laspy

    c = _random_cloud()
    write_cloud(c, tmp_path / f"c.{suffix}")
    las = laspy.read(str(tmp_path / f"c.{suffix}"))
    assert las.header.point_count == len(c)
    xyz = np.stack([np.asarray(las.x), np.asarray(las.y), np.asarray(las.z)], 1)
    assert np.abs(xyz - c.xyz).max() <= 0.5e-4 + 1e-9  # 0.1 mm steps
    np.testing.assert_array_equal(np.asarray(las.red), c.rgb[:, 0].astype(np.uint16) * 257)
    np.testing.assert_array_equal(np.asarray(las.blue) >> 8, c.rgb[:, 2])
    np.testing.assert_array_equal(np.asarray(las.coloured).astype(bool), c.coloured)


def test_e57_reads_back_in_pye57(tmp_path):
    import pye57

    c = _random_cloud()
    write_cloud(c, tmp_path / "c.e57")
    e57 = pye57.E57(str(tmp_path / "c.e57"))
    assert e57.scan_count == 2
    col = e57.read_scan(0, colors=True, ignore_missing_fields=True)  # the pose applied: map coordinates
    unc = e57.read_scan(1, ignore_missing_fields=True)
    assert len(col["cartesianX"]) + len(unc["cartesianX"]) == len(c)
    got = np.stack([col["cartesianX"], col["cartesianY"], col["cartesianZ"]], 1)
    assert np.abs(got - c.xyz[c.coloured]).max() < 1e-4  # float32 in a local frame, not at 5e6 m
    np.testing.assert_array_equal(col["colorGreen"], c.rgb[c.coloured, 1])
    assert "colorRed" not in unc


def test_voxel_downsample_keeps_one_mean_point_per_voxel():
    xyz = np.array([[0.01, 0.01, 0.01], [0.03, 0.03, 0.03], [0.51, 0.0, 0.0]])
    c = Cloud(xyz, np.array([[10, 20, 30], [30, 40, 50], [0, 0, 0]], np.uint8), np.array([True, True, False]),
              np.array([4, 2, 7], np.int32), np.zeros(3, np.int32))
    d = voxel_downsample(c, 0.1)
    assert len(d) == 2
    i = int(np.argmin(d.xyz[:, 0]))
    np.testing.assert_allclose(d.xyz[i], [0.02, 0.02, 0.02])
    np.testing.assert_array_equal(d.rgb[i], [20, 30, 40])
    assert d.scan_index[i] == 2 and d.coloured[i] and not d.coloured[1 - i]


def test_the_cloud_stage_on_the_office_loop(office, office_map):
    """`slamdesk map` built the cloud from the optimised trajectory: it lies on the world's
    surfaces, almost all of it coloured, and its PLY product reads back."""
    import open3d as o3d
    from sqlalchemy import select

    from slamdesk.recording import read_recording
    from slamdesk.store import Store
    from slamdesk.store import models as m

    store = Store(office_map, url=f"sqlite:///{office_map / 'project.sqlite'}")
    with store.session() as s:
        row = s.scalars(select(m.Cloud)).one()
        path, summary = store.path(row.path), dict(row.summary)
    store.close()
    cloud = Cloud.load(path)
    assert len(cloud) == summary["points"] > 1_000_000
    assert summary["coloured_points"] / summary["points"] > 0.95
    from slamdesk.metrics.alignment import rigid_fit_2d
    from slamdesk.recording.model import interpolate_poses
    from slamdesk.recording.tum import read_tum
    from slamdesk import se2

    world = World.model_validate_json((office / "ground_truth" / "world.json").read_text())
    gt = read_recording(office).ground_truth
    T = world_from_base(gt.poses[:1])[0]  # the map frame is the start pose ...
    # ... up to the error of the first metres' heading, which turns the whole map (0.2 degrees is
    # 8 cm at 25 m): the map laid on the truth as a survey would (a rigid fit of the trajectory)
    t, est = read_tum(office_map / "trajectory.tum")
    true = se2.compose(se2.inverse(gt.poses[0]), interpolate_poses(gt.timestamps, gt.poses, t))
    fit = np.eye(4)
    fit[:2, :2], fit[:2, 3] = rigid_fit_2d(est[:, :2], true[:, :2])
    T = T @ fit
    pts = cloud.xyz[::20] @ T[:3, :3].T + T[:3, 3]
    d = surface_distance(compile_world(world), pts)
    assert np.median(d) < 0.015 and (d < 0.05).mean() > 0.95, (np.median(d), (d < 0.05).mean())  # the bar
    pc = o3d.io.read_point_cloud(str(office_map / "cloud.ply"))
    assert len(pc.points) == len(cloud)


def test_pinhole_projection_matches_opencv():
    """A pinhole camera with distortion projects as cv2.projectPoints does (OpenCV's optical frame)."""
    import cv2

    from slamdesk.cloud import kernels

    rng = np.random.default_rng(5)
    pts = np.c_[rng.uniform(-1, 1, (500, 2)), rng.uniform(2, 6, 500)]
    K = dict(fx=600.0, fy=590.0, cx=320.0, cy=240.0)
    dist = np.array([-0.21, 0.05, 0.001, -0.002, 0.01])
    intr = np.array([K["fx"], K["fy"], K["cx"], K["cy"], *dist])
    U, V, D, _ = kernels.project_window(pts, 0, len(pts), np.eye(3), np.zeros(3), kernels.PINHOLE, intr, 640, 480, 8)
    ref, _ = cv2.projectPoints(pts, np.zeros(3), np.zeros(3),
                               np.array([[K["fx"], 0, K["cx"]], [0, K["fy"], K["cy"]], [0, 0, 1]]), dist)
    ref = ref.reshape(-1, 2)
    inside = (ref[:, 0] >= 0) & (ref[:, 0] < 639) & (ref[:, 1] >= 0) & (ref[:, 1] < 479)
    assert inside.sum() > 100
    np.testing.assert_allclose(U[inside], ref[inside, 0], atol=1e-6)
    np.testing.assert_allclose(V[inside], ref[inside, 1], atol=1e-6)
    np.testing.assert_allclose(D[inside], pts[inside, 2])
    assert np.isinf(D[~inside]).all()


def test_the_cloud_written_a_piece_at_a_time_is_the_cloud_built_whole(office, tmp_path):
    """build_cloud_file (pieces of 120 vertical scans, each with the scans and images around it)
    against build_cloud on the office loop's first 15 s: the same points, colours, scans and
    images that coloured them, the same counts; its PLY, streamed from the file, the same bytes
    as the one written from the whole cloud. Read from the recording folder as the cloud stage
    reads it (the vertical scans a window at a time from their file, the horizontal ones not at
    all), the same file."""
    from slamdesk.cloud.build import build_cloud, build_cloud_file
    from slamdesk.config import CloudConfig
    from slamdesk.export.pointcloud import write_ply, write_ply_from_file
    from slamdesk.recording import read_recording
    from slamdesk.recording.folder import read_cloud_source

    rec = read_recording(office)
    gt = rec.ground_truth
    keep = gt.timestamps <= gt.timestamps[0] + 15.0
    t, poses = gt.timestamps[keep], gt.poses[keep]
    cfg = CloudConfig()
    whole, counts = build_cloud(rec, t, poses, cfg)
    summary = build_cloud_file(rec, t, poses, cfg, tmp_path / "c.npz", piece_scans=120)
    pieces = Cloud.load(tmp_path / "c.npz")
    assert (rec.vertical.timestamps <= t[-1]).sum() > 3 * 120 and len(whole) > 150_000  # several pieces
    for name in ("xyz", "rgb", "coloured", "scan_index", "image_index"):
        a, b = getattr(whole, name), getattr(pieces, name)
        assert a.dtype == b.dtype and np.array_equal(a, b), name
    assert summary == {**counts, "points": len(whole), "coloured_points": int(whole.coloured.sum()),
                       "bounds_min": whole.xyz.min(axis=0).tolist(), "bounds_max": whole.xyz.max(axis=0).tolist()}
    write_ply(whole, tmp_path / "whole.ply")
    write_ply_from_file(tmp_path / "c.npz", tmp_path / "streamed.ply", rows=100_000)
    assert (tmp_path / "whole.ply").read_bytes() == (tmp_path / "streamed.ply").read_bytes()

    src = read_cloud_source(office)
    assert src.vertical.header.ranges.shape == (0, rec.vertical.num_beams)  # no scans read yet
    try:
        assert build_cloud_file(src, t, poses, cfg, tmp_path / "f.npz", piece_scans=120) == summary
    finally:
        src.vertical.close()
    assert (tmp_path / "f.npz").read_bytes() == (tmp_path / "c.npz").read_bytes()
