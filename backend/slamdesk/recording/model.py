"""The `Recording`: what a survey rig captured, independent of the file format it came in.

All arrays are numpy; timestamps are float64 seconds exactly as the source gave them (CARMEN
ipc timestamps key the Freiburg benchmark relations, so they are never shifted or re-based).
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Callable, Literal

import numpy as np

from .. import se2


def identity4() -> np.ndarray:
    return np.eye(4, dtype=np.float64)


@dataclass
class ScanStream:
    """One 2D LiDAR: ranges [N, B] in metres (float32, NaN where there was no return)."""

    timestamps: np.ndarray  # [N] float64, in sensor (file) order
    ranges: np.ndarray  # [N, B] float32
    angle_min: float
    angle_increment: float
    range_min: float
    range_max: float
    T_base_sensor: np.ndarray = field(default_factory=identity4)  # 4x4 mounting
    frame_id: str = ""
    # Odometry pose the logger attached to each scan (CARMEN FLASER), [N, 3] x, y, theta.
    odom_poses: np.ndarray | None = None
    # Where the scans' layouts differ (layouts.py): the layouts on the grid of angles() [L, 3]
    # (first beam, beam step, count) and each scan's layout [N]; None: every beam of one layout.
    layouts: np.ndarray | None = None
    scan_layout: np.ndarray | None = None
    # Where only some scans' ranges are held (the stages that read only the nodes' scans): their
    # indices [K], sorted, ranges[j] being scan held[j]'s; None: every scan's, ranges[i] scan i's.
    held: np.ndarray | None = None

    @property
    def num_scans(self) -> int:
        return int(self.timestamps.shape[0])

    def scan(self, i: int) -> np.ndarray:
        """Scan i's ranges [B]."""
        return self.ranges[self._rows(np.array([i]))[0]]

    def scans(self, idx: np.ndarray) -> np.ndarray:
        """The ranges [len(idx), B] of the scans idx."""
        return self.ranges[self._rows(np.asarray(idx, np.int64))]

    def _rows(self, idx: np.ndarray) -> np.ndarray:
        if self.held is None:
            return idx
        j = np.minimum(np.searchsorted(self.held, idx), len(self.held) - 1)
        missing = self.held[j] != idx if len(self.held) else np.ones(len(idx), bool)
        if missing.any():
            raise KeyError(f"scan {int(idx[missing][0])}'s ranges are not held (only {len(self.held)} scans' are)")
        return j

    @property
    def num_beams(self) -> int:
        return int(self.ranges.shape[1])

    def angles(self) -> np.ndarray:
        return self.angle_min + self.angle_increment * np.arange(self.num_beams)

    def match_beams(self, max_beams: int) -> np.ndarray:
        """The beams a scan matcher uses, evenly subsampled to at most max_beams per scan: of each
        layout its own share, so that each scan keeps max_beams whatever its layout (the others'
        slots are NaN in it)."""
        sets = [np.arange(self.num_beams)] if self.layouts is None else \
            [np.arange(f, f + s * n, s) for f, s, n in self.layouts]
        picked = [b[:: max(1, int(np.ceil(len(b) / max_beams)))] for b in sets]
        return np.unique(np.concatenate(picked))

    def own_beams(self, i: int) -> np.ndarray | slice:
        """The beams of scan i's own layout, in order (neighbours in it are neighbours in the scan)."""
        if self.layouts is None or self.scan_layout is None:
            return slice(None)
        f, s, n = self.layouts[self.scan_layout[i]]
        return np.arange(f, f + s * n, s)

    def points(self, i: int) -> np.ndarray:
        """Scan i as [K, 2] points in the sensor frame (no-return beams dropped)."""
        r = self.scan(i).astype(np.float64)
        a = self.angles()
        ok = np.isfinite(r)
        return np.stack([r[ok] * np.cos(a[ok]), r[ok] * np.sin(a[ok])], axis=1)


@dataclass
class ScanWindows:
    """A scan stream read a window of scans at a time, for work that walks a long recording once
    and must not hold its ranges whole (the cloud stage). `header`: the stream's every field but
    the scans (its timestamps and ranges hold none); `read(j0, j1)`: scans j0..j1's ranges."""

    header: ScanStream
    timestamps: np.ndarray  # [N] float64, every scan's
    read: Callable[[int, int], np.ndarray]
    close: Callable[[], None] = lambda: None  # lets go of the file the windows are read from

    @classmethod
    def of(cls, stream: ScanStream) -> "ScanWindows":
        """Windows onto a stream held in memory."""
        empty = replace(stream, timestamps=stream.timestamps[:0], ranges=stream.ranges[:0], odom_poses=None,
                        scan_layout=None)
        return cls(empty, stream.timestamps, lambda j0, j1: stream.ranges[j0:j1])

    @property
    def num_scans(self) -> int:
        return int(len(self.timestamps))

    def window(self, j0: int, j1: int) -> ScanStream:
        """Scans j0..j1 (clipped to the stream) as a stream of their own (layouts dropped: each
        beam keeps its angle)."""
        j0, j1 = max(0, min(j0, self.num_scans)), max(0, min(j1, self.num_scans))
        return replace(self.header, timestamps=self.timestamps[j0:j1], ranges=self.read(j0, j1), layouts=None)

    def whole(self) -> ScanStream:
        return self.window(0, self.num_scans)

    def rows_of(self, idx: np.ndarray, step: int = 8192) -> np.ndarray:
        """The ranges [len(idx), B] of the scans idx (ascending), read `step` scans at a time
        (the scans wanted can lie anywhere along a long stream)."""
        idx = np.asarray(idx, np.int64)
        if not (np.diff(idx) > 0).all():
            raise ValueError("ScanWindows.rows_of: the scans must be in ascending order, each once")
        out = np.empty((len(idx), self.header.num_beams), self.header.ranges.dtype)
        for j0 in range(int(idx[0]), int(idx[-1]) + 1, step) if len(idx) else ():
            sel = np.flatnonzero((idx >= j0) & (idx < j0 + step))
            if len(sel):
                out[sel] = self.read(j0, int(idx[sel[-1]]) + 1)[idx[sel] - j0]
        return out


@dataclass
class Odometry:
    timestamps: np.ndarray  # [M] float64
    poses: np.ndarray  # [M, 3] x, y, theta in the odometry frame

    def __len__(self) -> int:
        return int(self.timestamps.shape[0])


@dataclass
class CameraModel:
    kind: Literal["equirectangular", "pinhole"]
    width: int
    height: int
    fx: float = 0.0
    fy: float = 0.0
    cx: float = 0.0
    cy: float = 0.0
    distortion: list[float] = field(default_factory=list)  # OpenCV order k1 k2 p1 p2 k3


@dataclass
class Camera:
    name: str
    model: CameraModel
    timestamps: np.ndarray  # [K] float64
    image_paths: list[Path]  # absolute paths, one per timestamp
    T_base_camera: np.ndarray = field(default_factory=identity4)


@dataclass
class Target:
    id: str
    x: float
    y: float
    z: float


@dataclass
class GroundTruth:
    timestamps: np.ndarray  # [N] float64
    poses: np.ndarray  # [N, 3] x, y, theta of the base in the world frame
    targets: list[Target] = field(default_factory=list)


@dataclass
class Recording:
    name: str
    horizontal: ScanStream
    vertical: ScanStream | None = None
    odometry: Odometry | None = None
    cameras: list[Camera] = field(default_factory=list)
    ground_truth: GroundTruth | None = None
    source_format: str = ""
    metadata: dict = field(default_factory=dict)

    def summary(self) -> dict:
        h = self.horizontal
        t = h.timestamps
        return {
            "name": self.name,
            "source_format": self.source_format,
            "horizontal_scans": h.num_scans,
            "horizontal_beams": h.num_beams,
            "vertical_scans": self.vertical.num_scans if self.vertical else 0,
            "odometry_messages": len(self.odometry) if self.odometry else 0,
            "has_scan_odometry": h.odom_poses is not None,
            "cameras": {c.name: len(c.image_paths) for c in self.cameras},
            "has_ground_truth": self.ground_truth is not None,
            "duration_s": float(t.max() - t.min()) if len(t) else 0.0,
        }


@dataclass
class CloudSource:
    """What the 3D cloud is made from: the vertical LiDAR, read a window at a time, and the cameras."""

    name: str
    vertical: ScanWindows | None
    cameras: list[Camera] = field(default_factory=list)

    @classmethod
    def of(cls, rec: Recording) -> "CloudSource":
        return cls(rec.name, ScanWindows.of(rec.vertical) if rec.vertical is not None else None, rec.cameras)


def odometry_at_scans(rec: Recording) -> np.ndarray | None:
    """Odometry pose [N, 3] for every horizontal scan, or None if the recording has none.

    Uses the pose the logger attached to each scan when there is one (exact), otherwise
    interpolates the odometry stream at the scan timestamps (SE(2): linear in x, y, unwrapped
    linear in theta).
    """
    h = rec.horizontal
    if h.odom_poses is not None:
        return h.odom_poses.astype(np.float64, copy=True)
    if rec.odometry is None or len(rec.odometry) == 0:
        return None
    return interpolate_poses(rec.odometry.timestamps, rec.odometry.poses, h.timestamps)


def interpolate_poses(t_src: np.ndarray, poses: np.ndarray, t_query: np.ndarray) -> np.ndarray:
    """SE(2) interpolation of a pose stream at query times (clamped at the ends)."""
    order = np.argsort(t_src, kind="stable")
    ts = t_src[order]
    p = poses[order]
    th = np.unwrap(p[:, 2])
    out = np.empty((len(t_query), 3))
    out[:, 0] = np.interp(t_query, ts, p[:, 0])
    out[:, 1] = np.interp(t_query, ts, p[:, 1])
    out[:, 2] = np.interp(t_query, ts, th)
    out[:, 2] = se2.wrap(out[:, 2])
    return out
