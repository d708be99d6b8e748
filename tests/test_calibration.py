"""LiDAR-camera calibration from simulated checkerboard captures with a known extrinsic."""

from __future__ import annotations

import json
import subprocess
import sys

import numpy as np
import pytest

from slamdesk.cloud.calibration import (CalibrationError, calibrate, check_image, find_board, lidar_points,
                                        transform_error)
from slamdesk.errors import InputError
from slamdesk.recording.captures import read_captures, write_captures
from slamdesk.recording.simulator.calibration import simulate_captures


@pytest.fixture(scope="module")
def captures():
    return simulate_captures(n=24, seed=4)


@pytest.fixture(scope="module")
def calibrated(captures):
    """The calibration of those captures (7 s): the tests below read the one result."""
    return calibrate(captures)


def test_the_board_pose_comes_back_from_the_panorama(captures):
    c = captures
    v = find_board(c.images[0], c.camera, c.board, 0)
    assert v is not None and v.reprojection_px < 0.5
    T_true = np.linalg.inv(c.true_T_base_camera) @ c.board_poses[0]
    n_true = T_true[:3, 2] * np.sign(T_true[:3, 2] @ T_true[:3, 3])
    assert np.degrees(np.arccos(min(1.0, float(v.normal @ n_true)))) < 0.3
    assert abs(v.d - float(n_true @ T_true[:3, 3])) < 0.005


def test_calibration_recovers_the_extrinsic(captures, calibrated):
    c = captures
    nominal = transform_error(c.T_base_camera, c.true_T_base_camera)
    assert nominal[0] > 0.015 and nominal[1] > 1.0  # the nominal mounting is off: there is something to find
    res, views = calibrated
    dt, dr = transform_error(res.T_base_camera, c.true_T_base_camera)
    assert dt < 0.01 and dr < 0.2, (dt, dr)  # the bar: 1 cm, 0.2 degrees
    assert len(res.boards_used) >= 20 and res.rms_m < 0.015  # the LiDAR's 1 cm noise
    assert 0 < res.sigma_rotation_deg < 0.2
    # the LiDAR points land on the board's plane through the estimate, not through its inverse
    v = views[0]
    P = lidar_points(c.ranges[v.capture], c.angles)
    for T, close in ((res.T_camera_lidar, True), (np.linalg.inv(res.T_camera_lidar), False)):
        q = P @ T[:3, :3].T + T[:3, 3]
        on = np.abs(q @ v.normal - v.d) < 0.03
        assert (on.sum() > 40) == close


def test_the_check_image_draws_the_scan_on_the_board(captures, calibrated):
    c = captures
    res, views = calibrated
    img = check_image(c, res.T_camera_lidar, views, capture=views[0].capture)
    assert img.shape == c.images[0].shape
    assert (np.abs(img.astype(int) - c.images[views[0].capture][..., ::-1].astype(int)).sum(axis=2) > 60).sum() > 500


def test_the_cli_writes_the_result_and_reads_its_captures_back(tmp_path):
    out = tmp_path / "caps"
    r = subprocess.run([sys.executable, "-m", "slamdesk.cli", "simulate-calibration", "--out", str(out), "--seed", "2",
                        "--captures", "12"], capture_output=True, text=True)
    assert r.returncode == 0, r.stderr
    caps = read_captures(out)
    assert len(caps.images) == 12 and caps.true_T_base_camera is not None
    r = subprocess.run([sys.executable, "-m", "slamdesk.cli", "calibrate", str(out)], capture_output=True, text=True)
    assert r.returncode == 0, r.stderr
    res = json.loads((out / "extrinsic.json").read_text())
    assert np.array(res["T_base_camera"]).shape == (4, 4)
    assert res["error_vs_truth"]["translation_m"] < 0.01
    assert (out / "calibration-check.png").stat().st_size > 10_000


def test_bad_capture_folders_say_what_is_wrong(tmp_path, captures):
    with pytest.raises(InputError, match="calibration.json"):
        read_captures(tmp_path)
    few = simulate_captures(n=2, seed=1)
    with pytest.raises(CalibrationError, match="at least 3"):
        calibrate(few)
    write_captures(few, tmp_path / "few")
    np.savez_compressed(tmp_path / "few" / "scans.npz", ranges=np.zeros((5, 10), np.float32))
    with pytest.raises(InputError, match="ranges have shape"):
        read_captures(tmp_path / "few")
