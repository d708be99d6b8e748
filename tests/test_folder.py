import json

import cv2
import numpy as np
import pytest

from datapaths import HOSPITAL, INTEL
from slamdesk.errors import InputError
from slamdesk.recording import (Camera, CameraModel, GroundTruth, Recording, ScanStream, Target, read_recording)
from slamdesk.recording.folder import read_cloud_source, read_recording_folder, write_recording_folder


def _assert_same(a: Recording, b: Recording):
    for sa, sb in ((a.horizontal, b.horizontal), (a.vertical, b.vertical)):
        if sa is None:
            assert sb is None
            continue
        assert sa.timestamps.dtype == sb.timestamps.dtype and np.array_equal(sa.timestamps, sb.timestamps)
        assert sa.ranges.dtype == sb.ranges.dtype and np.array_equal(sa.ranges, sb.ranges, equal_nan=True)
        assert (sa.angle_min, sa.angle_increment, sa.range_min, sa.range_max) == \
               (sb.angle_min, sb.angle_increment, sb.range_min, sb.range_max)
        assert np.array_equal(sa.T_base_sensor, sb.T_base_sensor)
        for x, y in ((sa.layouts, sb.layouts), (sa.scan_layout, sb.scan_layout)):
            assert (x is None and y is None) or np.array_equal(x, y)
        assert (sa.odom_poses is None) == (sb.odom_poses is None)
        if sa.odom_poses is not None:
            assert np.array_equal(sa.odom_poses, sb.odom_poses)
    if a.odometry is not None:
        assert np.array_equal(a.odometry.timestamps, b.odometry.timestamps)
        assert np.array_equal(a.odometry.poses, b.odometry.poses)
    assert len(a.cameras) == len(b.cameras)
    for ca, cb in zip(a.cameras, b.cameras):
        assert ca.name == cb.name and ca.model == cb.model
        assert np.array_equal(ca.timestamps, cb.timestamps) and np.array_equal(ca.T_base_camera, cb.T_base_camera)
        for pa, pb in zip(ca.image_paths, cb.image_paths):
            assert pa.read_bytes() == pb.read_bytes()
    if a.ground_truth:
        assert np.array_equal(a.ground_truth.timestamps, b.ground_truth.timestamps)
        assert np.array_equal(a.ground_truth.poses, b.ground_truth.poses)
        assert a.ground_truth.targets == b.ground_truth.targets
    assert a.metadata == b.metadata and a.name == b.name and a.source_format == b.source_format


def test_intel_round_trip_is_exact(tmp_path):
    rec = read_recording(INTEL)
    out = write_recording_folder(rec, tmp_path / "intel")
    _assert_same(rec, read_recording(out))


def test_hospital_round_trip_keeps_each_scans_layout(tmp_path):
    rec = read_recording(HOSPITAL)
    out = write_recording_folder(rec, tmp_path / "clinic")
    back = read_recording(out)
    _assert_same(rec, back)
    assert back.horizontal.layouts is not None and len(back.horizontal.layouts) == 4
    # a layout table that points past the beams is refused, naming the field
    meta = json.loads((out / "recording.json").read_text())
    meta["horizontal"]["layouts"][0][2] = 999
    (out / "recording.json").write_text(json.dumps(meta))
    with pytest.raises(InputError, match="layouts"):
        read_recording(out)


def test_full_rig_round_trip_is_exact(tmp_path):
    rng = np.random.default_rng(3)
    img_dir = tmp_path / "src"
    img_dir.mkdir()
    paths = []
    for k in range(3):
        p = img_dir / f"pano{k}.png"
        cv2.imwrite(str(p), rng.integers(0, 255, (8, 16, 3), dtype=np.uint8))
        paths.append(p)

    def stream(n, b):
        r = rng.uniform(0.1, 30, (n, b)).astype(np.float32)
        r[r > 25] = np.nan
        T = np.eye(4)
        T[:3, 3] = rng.normal(size=3)
        return ScanStream(np.cumsum(rng.uniform(0.02, 0.03, n)) + 1.7e9, r, -2.356194490192345,
                          0.004363323129985824, 0.1, 30.0, T, "laser")

    rec = Recording(
        name="rig", horizontal=stream(50, 1081), vertical=stream(50, 1081),
        cameras=[Camera("pano", CameraModel("equirectangular", 16, 8), np.array([1.7e9 + 0.1, 1.7e9 + 0.3, 1.7e9 + 0.5]),
                        paths, np.diag([1.0, -1.0, -1.0, 1.0]))],
        ground_truth=GroundTruth(np.linspace(0, 1, 50) + 1.7e9, rng.normal(size=(50, 3)),
                                 [Target("T1", 1.0, 2.5, 0.3), Target("T2", -4.0, 0.1 + 0.2, 1.7)]),
        source_format="simulator", metadata={"world": "office-loop", "seed": 7})
    out = write_recording_folder(rec, tmp_path / "rig")
    back = read_recording_folder(out)
    _assert_same(rec, back)
    assert (out / "ground_truth" / "trajectory.tum").is_file() and (out / "ground_truth" / "targets.csv").is_file()

    # the cloud stage's reading: the vertical scans a window at a time, forward and back
    src = read_cloud_source(out)
    v = src.vertical
    try:
        assert src.name == "rig" and len(src.cameras) == 1 and v.num_scans == 50
        assert np.array_equal(v.timestamps, rec.vertical.timestamps) and v.header.ranges.shape == (0, 1081)
        for j0, j1 in ((0, 7), (3, 20), (20, 20), (25, 49), (49, 60), (2, 9), (-5, 3)):
            w = v.window(j0, j1)
            want = rec.vertical.ranges[max(j0, 0):min(j1, 50)]
            assert w.ranges.dtype == np.float32 and np.array_equal(w.ranges, want, equal_nan=True), (j0, j1)
            assert np.array_equal(w.timestamps, rec.vertical.timestamps[max(j0, 0):j1])
            assert np.array_equal(w.T_base_sensor, rec.vertical.T_base_sensor)
        assert np.array_equal(v.whole().ranges, rec.vertical.ranges, equal_nan=True)
    finally:
        v.close()


def test_write_refuses_to_overwrite(tmp_path):
    rec = read_recording(INTEL)
    write_recording_folder(rec, tmp_path / "a")
    with pytest.raises(InputError, match="already exists"):
        write_recording_folder(rec, tmp_path / "a")


def test_bad_folder_errors(tmp_path):
    rec = read_recording(INTEL)
    out = write_recording_folder(rec, tmp_path / "a")
    meta = json.loads((out / "recording.json").read_text())
    (out / "recording.json").write_text(json.dumps({**meta, "format": "other"}))
    with pytest.raises(InputError, match="recording.json, field format: expected format"):
        read_recording_folder(out)
    (out / "recording.json").write_text("{ not json")
    with pytest.raises(InputError, match="recording.json, line 1: is not valid JSON"):
        read_recording_folder(out)
    (out / "recording.json").write_text(json.dumps(meta))
    (out / "horizontal.npz").unlink()
    with pytest.raises(InputError, match="horizontal.npz: is missing"):
        read_recording_folder(out)
