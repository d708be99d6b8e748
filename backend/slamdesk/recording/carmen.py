"""CARMEN log reader (`.clf` / `.log`, plain, gzip or bzip2).

Messages read: FLASER, RLASER (old style: n ranges, laser pose, odometry pose), ROBOTLASER1
(new style with explicit angles), ODOM and PARAM. Other messages (SYNC, TRUEPOS, NMEA, ...)
are counted and skipped. Every message ends with `ipc_timestamp ipc_hostname logger_timestamp`;
the ipc timestamp is kept exactly, as the benchmark relations are keyed on it.
"""

from __future__ import annotations

import bz2
import gzip
import math
from pathlib import Path
from typing import IO, overload

import numpy as np

from ..errors import InputError
from .layouts import Layout, LayoutError, merge_layouts
from .model import Odometry, Recording, ScanStream

LASER_MESSAGES = ("FLASER", "ROBOTLASER1", "RLASER")
# SICK LMS lasers report "no return" as their maximum code (81.83 m, 81.91 m in the Freiburg
# logs); no CARMEN-era laser measures beyond 80 m, so readings at or past this are no return.
CARMEN_NO_RETURN_M = 80.0
# CARMEN's IPC clock is not monotonic: the Intel log's ipc timestamps step back by up to 0.9 s
# in 631 places while the file order stays the sensor order. Small steps back are kept as they
# are; a bigger one means a corrupted or concatenated log.
MAX_BACKWARDS_S = 2.0


def open_text(path: Path) -> IO[str]:
    """Open plain, gzip or bzip2 text by its magic bytes, not its extension."""
    with open(path, "rb") as f:
        magic = f.read(3)
    if magic[:2] == b"\x1f\x8b":
        return gzip.open(path, "rt", encoding="utf-8", errors="replace")
    if magic == b"BZh":
        return bz2.open(path, "rt", encoding="utf-8", errors="replace")
    return open(path, "rt", encoding="utf-8", errors="replace")


def looks_like_carmen(path: Path) -> bool:
    try:
        with open_text(path) as f:
            for _, line in zip(range(200), f):
                word = line.split(maxsplit=1)[0] if line.strip() else ""
                if word in LASER_MESSAGES or word in ("ODOM", "PARAM"):
                    return True
                if line.startswith("#") and "message_name" in line:
                    return True
    except (OSError, EOFError, ValueError):
        return False
    return False


class _Laser:
    """Accumulates one laser stream while the log is read."""

    def __init__(self, name: str):
        self.name = name
        self.ranges: list[np.ndarray] = []
        self.stamps: list[float] = []
        self.odom: list[tuple[float, float, float]] = []
        self.laser_pose: list[tuple[float, float, float]] = []
        self.layouts: list[Layout] = []  # each scan's own (layouts.py)
        self.lines: list[int] = []
        self.range_max: float = CARMEN_NO_RETURN_M  # set again from the first scan's line
        self.first_line = 0


def _numbers(path: Path, lineno: int, fields: list[str], start: int, stop: int) -> list[float]:
    out = []
    for i in range(start, stop):
        try:
            v = float(fields[i])
        except ValueError:
            raise InputError(
                path, f"{fields[0]}: field {i + 1} is {fields[i]!r}, expected a number", line=lineno
            ) from None
        if not math.isfinite(v):
            raise InputError(path, f"{fields[0]}: field {i + 1} is {fields[i]!r}, expected a finite number",
                             line=lineno)
        out.append(v)
    return out


@overload
def _param_number(path: Path, params: dict[str, str], name: str, default: float) -> float: ...
@overload
def _param_number(path: Path, params: dict[str, str], name: str, default: None) -> float | None: ...
def _param_number(path: Path, params: dict[str, str], name: str, default: float | None) -> float | None:
    raw = params.get(name)
    if raw is None:
        return default
    try:
        v = float(raw)
    except ValueError:
        v = math.nan
    if not math.isfinite(v):
        raise InputError(path, f"PARAM {name} is {raw!r}, expected a finite number", field=name)
    return v


def _old_style_fov(path: Path, n: int, params: dict[str, str], prefix: str) -> tuple[float, float]:
    """Angles of an FLASER/RLASER scan: CARMEN's SICK default is a 180 degree field of view."""
    fov = math.radians(_param_number(path, params, f"laser_{prefix}_laser_fov", 180.0))
    res_param = _param_number(path, params, f"laser_{prefix}_laser_resolution", None)
    if res_param is not None:
        inc = math.radians(res_param)
    elif n % 2 == 1:  # 181 / 361 / 721 beams: both ends of the field of view are measured
        inc = fov / (n - 1)
    else:  # 180 / 360 beams: 1 or 0.5 degree steps starting at -fov/2
        inc = fov / n
    return -fov / 2.0, inc


def read_carmen(path: str | Path, laser: str | None = None, line_odometry: bool = False) -> Recording:
    """Read a whole CARMEN log. `laser` picks the horizontal stream (default: the first of
    FLASER, ROBOTLASER1, RLASER that the log has). `line_odometry`: in a log without ODOM lines,
    take the robot pose each laser line carries as its odometry (some logs store corrected poses
    there, so not by default)."""
    path = Path(path)
    if not path.exists():
        raise InputError(path, "file does not exist")
    if path.stat().st_size == 0:
        raise InputError(path, "file is empty")
    lasers = {name: _Laser(name) for name in LASER_MESSAGES}
    odo_t: list[float] = []
    odo_p: list[tuple[float, float, float]] = []
    params: dict[str, str] = {}
    skipped: dict[str, int] = {}
    last_t: dict[str, tuple[float, int]] = {}
    n_lines = 0

    def check_time(kind: str, t: float, lineno: int) -> None:
        prev = last_t.get(kind)
        if prev is not None and t < prev[0] - MAX_BACKWARDS_S:
            raise InputError(
                path,
                f"{kind} timestamp {t:.6f} goes back {prev[0] - t:.3f} s from line {prev[1]} "
                f"({prev[0]:.6f}); at most {MAX_BACKWARDS_S} s of clock jitter is accepted",
                line=lineno,
            )
        if prev is None or t > prev[0]:
            last_t[kind] = (t, lineno)

    try:
        with open_text(path) as f:
            for lineno, line in enumerate(f, start=1):
                n_lines = lineno
                fields = line.split()
                if not fields or fields[0].startswith("#"):
                    continue
                kind = fields[0]
                if kind in ("FLASER", "RLASER"):
                    _read_old_laser(path, lineno, fields, lasers[kind], params, check_time)
                elif kind == "ROBOTLASER1":
                    _read_robotlaser(path, lineno, fields, lasers[kind], check_time)
                elif kind == "ODOM":
                    if len(fields) < 10:
                        raise InputError(
                            path, f"ODOM line has {len(fields)} fields, expected 10 (truncated?)",
                            line=lineno,
                        )
                    v = _numbers(path, lineno, fields, 1, 4)
                    t = _numbers(path, lineno, fields, 7, 8)[0]
                    check_time("ODOM", t, lineno)
                    odo_t.append(t)
                    odo_p.append((v[0], v[1], v[2]))
                elif kind == "PARAM":
                    if len(fields) >= 3:
                        params[fields[1]] = fields[2]
                else:
                    skipped[kind] = skipped.get(kind, 0) + 1
    except (OSError, EOFError) as e:  # corrupt compressed stream
        raise InputError(path, f"cannot be read as a CARMEN log: {e}", line=n_lines or None) from e

    if n_lines == 0:
        raise InputError(path, "file is empty")
    present = [k for k in LASER_MESSAGES if lasers[k].ranges]
    if not present:
        raise InputError(
            path, "no laser messages found: expected FLASER, RLASER or ROBOTLASER1 lines "
            "(is this a CARMEN log?)"
        )
    if laser is None:
        laser = present[0]
    if laser not in present:
        raise InputError(path, f"the log has no {laser} messages (it has {', '.join(present)})")
    L = lasers[laser]
    odometry = None
    odom_poses = None
    if odo_t:
        odometry = Odometry(np.array(odo_t, dtype=np.float64), np.array(odo_p, dtype=np.float64))
        odom_poses = np.array(L.odom, dtype=np.float64)
    elif line_odometry:
        odom_poses = np.array(L.odom, dtype=np.float64)
        odometry = Odometry(np.array(L.stamps, dtype=np.float64), odom_poses.copy())
    T = np.eye(4)
    # Mounting of the laser on the base: PARAM robot_<front|rear>laser_offset (x only in CARMEN),
    # else the laser pose each line carries against its robot pose (the hospital log: 0.22 m ahead)
    side = "rear" if laser == "RLASER" else "front"
    offset = _param_number(path, params, f"robot_{side}laser_offset", None)
    T[0, 3] = _line_offset(np.array(L.laser_pose), np.array(L.odom)) if offset is None else offset
    if laser == "RLASER":
        T[:2, :2] = [[-1.0, 0.0], [0.0, -1.0]]
    try:
        ranges, angle_min, angle_increment, layouts, scan_layout = merge_layouts(L.layouts, L.ranges)
    except LayoutError as e:
        raise InputError(path, f"{laser}: {e}", line=L.lines[e.index]) from None
    horizontal = ScanStream(
        timestamps=np.array(L.stamps, dtype=np.float64),
        ranges=ranges,
        angle_min=float(angle_min),
        angle_increment=float(angle_increment),
        range_min=0.0,
        range_max=float(L.range_max),
        T_base_sensor=T,
        frame_id=laser,
        odom_poses=odom_poses,
        layouts=layouts,
        scan_layout=scan_layout,
    )
    meta = {
        "carmen_params": params,
        "laser_message": laser,
        "other_lasers": {k: len(lasers[k].ranges) for k in present if k != laser},
        "skipped_messages": skipped,
    }
    if not odo_t:
        meta["note"] = ("no ODOM messages: the robot poses of the laser lines are the odometry (line_odometry)"
                        if line_odometry else "no ODOM messages: the poses stored in the laser lines are not used "
                        "as odometry (line_odometry = true to use them)")
    return Recording(
        name=path.name.split(".")[0],
        horizontal=horizontal,
        odometry=odometry,
        source_format="carmen",
        metadata=meta,
    )


def _line_offset(laser_pose: np.ndarray, robot_pose: np.ndarray) -> float:
    """How far ahead of the robot the laser lines put the laser (median over the lines)."""
    d = laser_pose[:, :2] - robot_pose[:, :2]
    ahead = d[:, 0] * np.cos(robot_pose[:, 2]) + d[:, 1] * np.sin(robot_pose[:, 2])
    return float(np.median(ahead)) if len(ahead) else 0.0


MAX_READINGS = 100_000  # beams per scan: the densest 2D LiDARs have a few thousand


def _check_count(path, lineno, kind, n: float) -> int:
    if n != int(n) or not 1 <= n <= MAX_READINGS:
        raise InputError(path, f"{kind}: the reading count {n:g} is not a count of 1 to {MAX_READINGS}", line=lineno)
    return int(n)


def _to_ranges(vals: list[float], range_max: float) -> np.ndarray:
    r = np.array(vals, dtype=np.float32)
    r[(r <= 0.0) | (r >= range_max)] = np.nan
    return r


def _read_old_laser(path, lineno, fields, L: _Laser, params, check_time) -> None:
    kind = fields[0]
    if len(fields) < 2:
        raise InputError(path, f"{kind} line has no reading count (truncated?)", line=lineno)
    try:
        n = int(fields[1])
    except ValueError:
        raise InputError(
            path, f"{kind}: field 2 is {fields[1]!r}, expected the number of readings", line=lineno
        ) from None
    _check_count(path, lineno, kind, n)
    expected = 2 + n + 6 + 3
    if len(fields) < expected:
        raise InputError(
            path,
            f"{kind} line has {len(fields)} fields, expected {expected} for {n} readings (truncated?)",
            line=lineno,
        )
    vals = _numbers(path, lineno, fields, 2, 2 + n)
    poses = _numbers(path, lineno, fields, 2 + n, 2 + n + 6)
    t = _numbers(path, lineno, fields, 2 + n + 6, 2 + n + 7)[0]
    check_time(kind, t, lineno)
    if not L.ranges:
        L.first_line = lineno
        L.range_max = CARMEN_NO_RETURN_M
    L.layouts.append(Layout(*_old_style_fov(path, n, params, "rear" if kind == "RLASER" else "front"), n))
    L.lines.append(lineno)
    L.ranges.append(_to_ranges(vals, L.range_max))
    L.laser_pose.append((poses[0], poses[1], poses[2]))
    L.odom.append((poses[3], poses[4], poses[5]))
    L.stamps.append(t)


def _read_robotlaser(path, lineno, fields, L: _Laser, check_time) -> None:
    # ROBOTLASER1 type start_angle fov resolution max_range accuracy remission_mode
    #   n [ranges] n_rem [remissions] laser_x laser_y laser_theta robot_x robot_y robot_theta
    #   tv rv forward_safety side_safety turn_axis ipc_timestamp ipc_hostname logger_timestamp
    if len(fields) < 9:
        raise InputError(path, f"ROBOTLASER1 line has {len(fields)} fields (truncated?)", line=lineno)
    head = _numbers(path, lineno, fields, 1, 9)
    n = _check_count(path, lineno, "ROBOTLASER1", head[7])
    if len(fields) < 9 + n + 1:
        raise InputError(path, f"ROBOTLASER1 line ends inside its {n} readings (truncated?)", line=lineno)
    n_rem = _numbers(path, lineno, fields, 9 + n, 10 + n)[0]
    if n_rem < 0 or n_rem != int(n_rem) or n_rem > MAX_READINGS:
        raise InputError(path, f"ROBOTLASER1: the remission count {n_rem:g} is not a count of 0 to {MAX_READINGS}",
                         line=lineno)
    base = 10 + n + int(n_rem)
    expected = base + 11 + 3
    if len(fields) < expected:
        raise InputError(
            path, f"ROBOTLASER1 line has {len(fields)} fields, expected {expected} (truncated?)",
            line=lineno,
        )
    vals = _numbers(path, lineno, fields, 9, 9 + n)
    poses = _numbers(path, lineno, fields, base, base + 6)
    t = _numbers(path, lineno, fields, base + 11, base + 12)[0]
    check_time("ROBOTLASER1", t, lineno)
    if not L.ranges:
        L.first_line = lineno
        L.range_max = min(head[4], CARMEN_NO_RETURN_M) if head[4] > 0 else CARMEN_NO_RETURN_M
    # each scan its own layout: start angle and increment from its own line (the hospital log
    # interleaves four)
    L.layouts.append(Layout(head[1], head[3], n))
    L.lines.append(lineno)
    L.ranges.append(_to_ranges(vals, L.range_max))
    L.laser_pose.append((poses[0], poses[1], poses[2]))
    L.odom.append((poses[3], poses[4], poses[5]))
    L.stamps.append(t)
