import math
import shutil
import tempfile

import cv2
import numpy as np
import pytest

from slamdesk.errors import InputError
from slamdesk.recording import read_recording

from bagtools import H_BEAMS, V_BEAMS, write_bag


@pytest.mark.parametrize("ros1", [True, False], ids=["ros1", "ros2"])
def test_bag_reads_scans_odometry_images_and_tf(tmp_path, ros1):
    path = tmp_path / ("survey.bag" if ros1 else "survey")
    truth = write_bag(path, ros1)
    rec = read_recording(path, image_dir=tmp_path / "images")
    assert rec.source_format == ("ros1-bag" if ros1 else "ros2-bag")
    h, v = rec.horizontal, rec.vertical
    assert h.num_scans == 20 and h.num_beams == H_BEAMS
    assert v is not None and v.num_scans == 20 and v.num_beams == V_BEAMS
    np.testing.assert_allclose(h.timestamps, truth["stamps"], atol=1e-9)
    expected = np.array(truth["h_ranges"])
    expected[:, 3] = np.nan  # inf -> no return
    np.testing.assert_array_equal(h.ranges, expected)
    # MultiEchoLaserScan: the nearest echo of each beam
    np.testing.assert_array_equal(v.ranges, np.array(truth["v_ranges"]))
    assert h.angle_min == pytest.approx(-math.pi / 2)
    # Mounting transforms from /tf_static, relative to the odometry child frame
    np.testing.assert_allclose(h.T_base_sensor[:3, 3], [0.1, 0.0, 0.3])
    np.testing.assert_allclose(v.T_base_sensor[:3, 3], [0.0, 0.2, 0.5])
    np.testing.assert_allclose(v.T_base_sensor[:2, :2], [[0, -1], [1, 0]], atol=1e-12)
    np.testing.assert_allclose(rec.odometry.poses, truth["odom"], atol=1e-12)
    cams = {c.name: c for c in rec.cameras}
    raw, pano = cams["camera_front_image_raw"], cams["camera_pano_image_compressed"]
    assert len(raw.image_paths) == len(pano.image_paths) == 4
    assert pano.model.kind == "equirectangular" and raw.model.kind == "pinhole"
    np.testing.assert_allclose(raw.T_base_camera[:3, 3], [0.2, 0.0, 0.8])
    img0, pano0 = truth["images"][0]
    back = cv2.cvtColor(cv2.imread(str(raw.image_paths[0])), cv2.COLOR_BGR2RGB)
    np.testing.assert_array_equal(back, img0)
    np.testing.assert_array_equal(cv2.imread(str(pano.image_paths[0])), pano0)


def test_bag_whose_scan_layout_changes(tmp_path):
    """Every second LaserScan starts half a step later with a beam fewer: both read, each
    reading at its own angle, on a grid of half steps."""
    truth = write_bag(tmp_path / "survey.bag", True, n_scans=6, alternate_layout=True)
    h = read_recording(tmp_path / "survey.bag", image_dir=tmp_path / "images").horizontal
    inc = math.pi / (H_BEAMS - 1)
    assert h.num_beams == 2 * H_BEAMS - 1 and h.angle_increment == pytest.approx(inc / 2, rel=1e-6)
    assert h.layouts.tolist() == [[0, 2, H_BEAMS], [1, 2, H_BEAMS - 1]]
    assert h.scan_layout.tolist() == [0, 1] * 3
    for k, r in enumerate(truth["h_ranges"]):
        r = np.asarray(r, np.float64)
        a = -math.pi / 2 + (k % 2) * inc / 2 + inc * np.arange(len(r))
        ok = np.isfinite(r)
        np.testing.assert_allclose(h.points(k), np.c_[r[ok] * np.cos(a[ok]), r[ok] * np.sin(a[ok])], atol=1e-5)


def test_bag_topic_choice_and_errors(tmp_path):
    path = tmp_path / "b.bag"
    write_bag(path, ros1=True, n_scans=3, multi_echo_vertical=False)
    rec = read_recording(path, horizontal_topic="/vertical_laser_2d", vertical_topic="/horizontal_laser_2d",
                         image_dir=tmp_path / "i")
    assert rec.horizontal.num_beams == V_BEAMS
    with pytest.raises(InputError, match="/nope.*is not a laser scan topic"):
        read_recording(path, horizontal_topic="/nope", image_dir=tmp_path / "j")


def test_the_reader_own_image_folder_goes_when_the_read_fails(tmp_path, monkeypatch):
    path = tmp_path / "b.bag"
    write_bag(path, ros1=True, n_scans=3)
    temp = tmp_path / "temp"
    temp.mkdir()
    monkeypatch.setattr(tempfile, "tempdir", str(temp))
    rec = read_recording(path)  # no image_dir: a temporary folder the caller now owns
    folders = list(temp.iterdir())
    assert len(folders) == 1 and rec.cameras and all(p.is_file() for c in rec.cameras for p in c.image_paths)
    shutil.rmtree(folders[0])
    # a message that cannot be decoded half-way through, after images were written
    from slamdesk.recording import rosbag

    decode, calls = rosbag._scan_ranges, []

    def fails_on_the_fifth(*a):
        calls.append(1)
        if len(calls) == 5:
            raise ValueError("a damaged message")
        return decode(*a)

    monkeypatch.setattr(rosbag, "_scan_ranges", fails_on_the_fifth)
    with pytest.raises(InputError, match="b.bag.*cannot be read as a ROS bag: ValueError: a damaged message"):
        read_recording(path)
    assert not any(temp.iterdir())


def test_bad_bag_is_an_input_error(tmp_path):
    p = tmp_path / "broken.bag"
    p.write_bytes(b"#ROSBAG V2.0\n" + b"\x00" * 40)
    with pytest.raises(InputError, match="broken.bag.*cannot be opened as a ROS bag"):
        read_recording(p)
