import bz2
import gzip
import math

import numpy as np
import pytest

from datapaths import HOSPITAL, INTEL, INTEL_RELATIONS, MIT
from slamdesk.errors import InputError
from slamdesk.recording import detect_format, odometry_at_scans, read_recording
from slamdesk.recording.carmen import read_carmen


def test_intel_reads_completely():
    rec = read_recording(INTEL)
    h = rec.horizontal
    assert rec.source_format == "carmen"
    assert h.num_scans == 13631 and h.num_beams == 180
    assert len(rec.odometry) == 26915
    assert h.angle_min == pytest.approx(-np.pi / 2) and h.angle_increment == pytest.approx(np.radians(1.0))
    # 81.83 m is the SICK's "no return"; real readings stay below 50 m here.
    assert np.nanmax(h.ranges) < 50 and np.isnan(h.ranges).sum() == 68313
    assert h.odom_poses.shape == (13631, 3)
    assert h.timestamps[0] == 976052857.337530  # kept exactly
    # every benchmark relation is keyed by FLASER ipc timestamps that we kept exactly
    rel = np.loadtxt(INTEL_RELATIONS)
    keys = set(np.round(h.timestamps * 1e6).astype(np.int64).tolist())
    assert all(int(round(t * 1e6)) in keys for t in rel[:, :2].ravel())


def test_mit_reads_completely_without_odometry():
    rec = read_recording(MIT)
    assert rec.horizontal.num_scans == 1988 and rec.horizontal.num_beams == 361
    assert rec.odometry is None and odometry_at_scans(rec) is None
    assert rec.horizontal.angle_increment == pytest.approx(np.radians(0.5))


@pytest.mark.parametrize("compress", ["plain", "gz", "bz2"])
def test_compressions(tmp_path, intel_lines, compress):
    text = "".join(intel_lines[:400])
    p = tmp_path / f"x.log.{compress}"
    if compress == "gz":
        p.write_bytes(gzip.compress(text.encode()))
    elif compress == "bz2":
        p.write_bytes(bz2.compress(text.encode()))
    else:
        p.write_text(text)
    assert detect_format(p) == "carmen"
    rec = read_carmen(p)
    assert rec.horizontal.num_scans == sum(1 for line in intel_lines[:400] if line.startswith("FLASER"))


def test_robotlaser1_and_rlaser(tmp_path):
    r = " ".join(["1.5"] * 5)
    lines = [
        f"ROBOTLASER1 0 -1.0 2.0 0.5 30.0 0.01 0 5 {r} 0 0.1 0.0 0.0 0.0 0.0 0.0 0 0 0.5 0.5 0 100.5 host 0.1",
        f"ROBOTLASER1 0 -1.0 2.0 0.5 30.0 0.01 0 5 {r} 0 0.2 0.0 0.0 0.1 0.0 0.0 0 0 0.5 0.5 0 100.6 host 0.2",
        f"RLASER 5 {r} 0 0 0 0 0 0 100.55 host 0.15",
    ]
    p = tmp_path / "new.clf"
    p.write_text("\n".join(lines) + "\n")
    rec = read_carmen(p)
    assert rec.horizontal.frame_id == "ROBOTLASER1" and rec.horizontal.num_scans == 2
    assert rec.horizontal.angle_min == -1.0 and rec.horizontal.angle_increment == 0.5
    assert rec.metadata["other_lasers"] == {"RLASER": 1}
    rear = read_carmen(p, laser="RLASER")
    assert rear.horizontal.T_base_sensor[0, 0] == -1.0  # faces backwards


def _write(tmp_path, lines, name="bad.clf"):
    p = tmp_path / name
    p.write_text("".join(lines))
    return p


def _flaser_lines(intel_lines, n):
    return [line for line in intel_lines[:200] if line.startswith("FLASER")][:n]


def test_truncated_line(tmp_path, intel_lines):
    lines = _flaser_lines(intel_lines, 3)
    lines[2] = " ".join(lines[2].split()[:120]) + "\n"
    p = _write(tmp_path, lines)
    with pytest.raises(InputError) as e:
        read_carmen(p)
    assert e.value.line == 3 and "bad.clf, line 3" in str(e.value) and "truncated" in str(e.value)


def test_a_beam_count_that_fits_no_common_grid(tmp_path, intel_lines):
    """FLASER with 179 readings among scans of 180: 180/179 degree steps share no angular grid
    with 1 degree steps, so the scan cannot be laid beside the others."""
    lines = _flaser_lines(intel_lines, 3)
    f = lines[1].split()
    f[1] = "179"
    del f[2]
    lines[1] = " ".join(f) + "\n"
    with pytest.raises(InputError, match=r"line 2: FLASER: a scan layout .* shares no angular grid"):
        read_carmen(_write(tmp_path, lines))


def _robotlaser(start_deg: float, ranges: list[float], t: float) -> str:
    r = " ".join(f"{v:.3f}" for v in ranges)
    return (f"ROBOTLASER1 0 {math.radians(start_deg):.9f} {math.radians(180):.9f} {math.radians(1.0):.9f} 81.9 0.01 0 "
            f"{len(ranges)} {r} 0 0.0 0.0 0.0 0.0 0.0 0.0 0 0 0.5 0.5 0 {t:.6f} host {t:.6f}\n")


def test_scan_layouts_that_change_mid_log(tmp_path):
    """Two layouts interleaved as in the hospital log: 181 readings from -90 degrees and 180 from
    -89.5, both in 1 degree steps. They share a 0.5 degree grid; each scan's readings sit at
    its own angles, the others' slots are empty, and the matcher takes each layout's share."""
    rng = np.random.default_rng(3)
    scans = [(-90.0, rng.uniform(1, 20, 181)), (-89.5, rng.uniform(1, 20, 180)), (-90.0, rng.uniform(1, 20, 181))]
    p = _write(tmp_path, [_robotlaser(a, r, 100.0 + 0.1 * k) for k, (a, r) in enumerate(scans)], "layouts.clf")
    h = read_carmen(p).horizontal
    assert h.num_beams == 361 and h.angle_increment == pytest.approx(math.radians(0.5))
    assert h.angle_min == pytest.approx(math.radians(-90))
    assert h.layouts.tolist() == [[0, 2, 181], [1, 2, 180]] and h.scan_layout.tolist() == [0, 1, 0]
    for k, (start, r) in enumerate(scans):
        a = np.radians(start + np.arange(len(r)))
        expect = np.stack([r * np.cos(a), r * np.sin(a)], 1)
        np.testing.assert_allclose(h.points(k), expect, atol=2e-3)  # ranges written to the mm
        assert np.isfinite(h.ranges[k]).sum() == len(r)
    assert np.isfinite(h.ranges[1][h.own_beams(1)]).all() and len(h.own_beams(1)) == 180
    beams = h.match_beams(90)
    on = [np.isin(beams, np.flatnonzero(np.isfinite(h.ranges[k]))).sum() for k in range(2)]
    assert on == [61, 90]  # each layout its own share: 181 -> every 3rd, 180 -> every 2nd


def test_the_hospital_log_reads_with_its_four_layouts():
    h = read_recording(HOSPITAL).horizontal
    assert h.num_scans == 6917 and h.num_beams == 721
    assert h.angle_increment == pytest.approx(math.radians(0.25), abs=1e-6)
    starts = sorted(np.degrees(h.angle_min + h.angle_increment * h.layouts[:, 0]).round(2).tolist())
    assert starts == [-90.0, -89.75, -89.5, -89.25] and set(h.layouts[:, 1]) == {4}
    assert np.bincount(h.scan_layout).min() > 1600  # all four in use, interleaved
    # every reading lies on its own scan's layout
    for k in range(0, h.num_scans, 97):
        f, step, n = h.layouts[h.scan_layout[k]]
        off = np.ones(h.num_beams, bool)
        off[f: f + step * n: step] = False
        assert not np.isfinite(h.ranges[k][off]).any()


def test_non_numeric_field(tmp_path, intel_lines):
    lines = _flaser_lines(intel_lines, 3)
    f = lines[2].split()
    f[10] = "1.2x"
    lines[2] = " ".join(f) + "\n"
    with pytest.raises(InputError, match=r"line 3: FLASER: field 11 is '1.2x', expected a number"):
        read_carmen(_write(tmp_path, lines))


def test_timestamps_going_backwards(tmp_path, intel_lines):
    lines = _flaser_lines(intel_lines, 3)
    f = lines[2].split()
    f[-3] = f"{float(f[-3]) - 60:.6f}"
    lines[2] = " ".join(f) + "\n"
    with pytest.raises(InputError, match=r"line 3: FLASER timestamp .* goes back 59\.8\d+ s from line 2"):
        read_carmen(_write(tmp_path, lines))


def test_small_clock_jitter_is_kept_in_file_order(tmp_path, intel_lines):
    lines = _flaser_lines(intel_lines, 3)
    f = lines[2].split()
    f[-3] = f"{float(f[-3]) - 0.5 - (float(f[-3]) - float(lines[1].split()[-3])):.6f}"
    lines[2] = " ".join(f) + "\n"
    rec = read_carmen(_write(tmp_path, lines))
    assert rec.horizontal.timestamps[2] < rec.horizontal.timestamps[1]


def test_empty_file(tmp_path):
    p = tmp_path / "empty.clf"
    p.write_text("")
    with pytest.raises(InputError, match="empty.clf: file is empty"):
        read_recording(p)


def test_unknown_file(tmp_path):
    p = tmp_path / "notes.txt"
    p.write_text("hello\nworld\n")
    with pytest.raises(InputError, match="notes.txt: unknown recording format"):
        read_recording(p)


def test_log_without_lasers(tmp_path):
    p = tmp_path / "odo.clf"
    p.write_text("ODOM 0 0 0 0 0 0 1.0 host 0\n")
    with pytest.raises(InputError, match="no laser messages found"):
        read_recording(p)


def test_laser_line_poses_give_the_mount_and_on_request_the_odometry():
    """The hospital log has no ODOM lines and no PARAM offset; its laser lines carry the laser
    pose 0.22 m ahead of the robot pose. The mount comes from them; the robot poses become the
    odometry only when asked (line_odometry), since some logs store corrected poses there."""
    plain = read_recording(HOSPITAL)
    assert plain.odometry is None and odometry_at_scans(plain) is None
    assert plain.horizontal.T_base_sensor[0, 3] == pytest.approx(0.22, abs=1e-3)
    rec = read_recording(HOSPITAL, line_odometry=True)
    odo = odometry_at_scans(rec)
    assert odo.shape == (6917, 3) and rec.horizontal.T_base_sensor[0, 3] == pytest.approx(0.22, abs=1e-3)
    assert np.hypot(*np.diff(odo[:, :2], axis=0).T).sum() > 1000  # the robot's own account of a long walk
    # Intel's laser and odometry poses are the same: no offset there
    assert read_recording(INTEL).horizontal.T_base_sensor[0, 3] == 0.0
