"""The 3D cloud: every vertical scan placed in the map frame at the trajectory's pose at its
time, then (optionally) thinned and cleaned."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..npz import save_npz
from ..recording.model import ScanStream, interpolate_poses
from . import kernels


@dataclass
class Cloud:
    """Points in the map frame (float64 until they are written), their colours and where they
    came from. `coloured` is False where no image saw the point (its rgb is meaningless)."""

    xyz: np.ndarray  # [N, 3] float64
    rgb: np.ndarray  # [N, 3] uint8
    coloured: np.ndarray  # [N] bool
    scan_index: np.ndarray  # [N] int32: the vertical scan it came from
    image_index: np.ndarray  # [N] int32: the image that coloured it, -1: none

    def __len__(self) -> int:
        return int(self.xyz.shape[0])

    def subset(self, keep: np.ndarray) -> "Cloud":
        return Cloud(self.xyz[keep], self.rgb[keep], self.coloured[keep], self.scan_index[keep],
                     self.image_index[keep])

    def save(self, path) -> None:
        save_npz(path, xyz=self.xyz, rgb=self.rgb, coloured=self.coloured, scan_index=self.scan_index,
                            image_index=self.image_index)

    @classmethod
    def load(cls, path) -> "Cloud":
        with np.load(path) as z:
            return cls(z["xyz"], z["rgb"], z["coloured"], z["scan_index"], z["image_index"])


def assemble(stream: ScanStream, traj_t: np.ndarray, traj_poses: np.ndarray, max_range: float | None = None,
             min_range: float | None = None) -> Cloud:
    """Every valid beam of `stream` in the map frame. A scan's base pose is the trajectory
    interpolated (SE(2)) at its timestamp; scans outside the trajectory's time span are left out
    (a clamped pose would place them wrongly)."""
    t = np.asarray(stream.timestamps, np.float64)
    keep = (t >= traj_t.min()) & (t <= traj_t.max())
    poses = interpolate_poses(traj_t, traj_poses, t)
    r = stream.ranges
    lo = max(stream.range_min, min_range or 0.0)
    hi = min(stream.range_max, max_range or np.inf)
    valid = np.isfinite(r) & (r >= lo) & (r <= hi) & keep[:, None]  # scans left out: all NaN
    ranges = np.where(valid, r, np.nan).astype(np.float64)
    counts = valid.sum(axis=1)
    starts = np.zeros(len(t) + 1, np.int64)
    np.cumsum(counts, out=starts[1:])
    n = int(starts[-1])
    xyz = np.empty((n, 3), np.float64)
    scan_of = np.empty(n, np.int32)
    T = np.asarray(stream.T_base_sensor, np.float64)
    kernels.place_scans(ranges, stream.angles().astype(np.float64), poses, np.ascontiguousarray(T[:3, :3]),
                        np.ascontiguousarray(T[:3, 3]), xyz, scan_of, starts)
    return Cloud(xyz, np.zeros((n, 3), np.uint8), np.zeros(n, bool), scan_of, np.full(n, -1, np.int32))


def voxel_downsample(cloud: Cloud, voxel: float) -> Cloud:
    """One point per voxel: the mean position, the mean colour of its coloured points (coloured
    if any was), the earliest scan."""
    if voxel <= 0 or len(cloud) == 0:
        return cloud
    keys = np.floor(cloud.xyz / voxel).astype(np.int64)
    _, first, inv = np.unique(keys, axis=0, return_index=True, return_inverse=True)
    inv = inv.ravel()
    n = len(first)
    count = np.bincount(inv, minlength=n).astype(np.float64)
    xyz = np.stack([np.bincount(inv, cloud.xyz[:, k], n) for k in range(3)], 1) / count[:, None]
    w = cloud.coloured.astype(np.float64)
    ccount = np.bincount(inv, w, n)
    rgb = np.stack([np.bincount(inv, w * cloud.rgb[:, k], n) for k in range(3)], 1)
    rgb = np.where(ccount[:, None] > 0, rgb / np.maximum(ccount, 1)[:, None], 0.0)
    scan = np.full(n, np.iinfo(np.int32).max, np.int64)
    np.minimum.at(scan, inv, cloud.scan_index)
    return Cloud(xyz, np.round(rgb).astype(np.uint8), ccount > 0, scan.astype(np.int32),
                 cloud.image_index[first].astype(np.int32))


def remove_outliers(cloud: Cloud, neighbours: int, std_ratio: float) -> Cloud:
    """Statistical outlier removal (open3d): a point whose mean distance to its neighbours is
    more than std_ratio standard deviations above the average goes."""
    if neighbours <= 0 or len(cloud) <= neighbours:
        return cloud
    import open3d as o3d

    pc = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(cloud.xyz))
    _, idx = pc.remove_statistical_outlier(nb_neighbors=neighbours, std_ratio=std_ratio)
    keep = np.zeros(len(cloud), bool)
    keep[np.asarray(idx, np.int64)] = True
    return cloud.subset(keep)
