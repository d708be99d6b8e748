"""The cloud stage's algorithm: the vertical scans placed along a trajectory, coloured from the
first camera's panoramas, thinned and cleaned as configured."""

from __future__ import annotations

from pathlib import Path
from typing import Callable

import numpy as np

from ..config import CloudConfig
from ..npz import NpzAppender
from ..recording.model import CloudSource, Recording
from .assembly import Cloud, assemble, remove_outliers, voxel_downsample
from .colour import ColourOptions, colour_cloud

# vertical scans placed and coloured at a time by build_cloud_file: 2,000 scans of 1,081 beams
# are about 75 MiB of cloud (an hour of the paper's rig: 54 pieces, 3 GiB in one piece)
PIECE_SCANS = 2000


def build_cloud(rec: Recording | CloudSource, timestamps: np.ndarray, poses: np.ndarray, cfg: CloudConfig,
                progress: Callable[[float, str], None] | None = None) -> tuple[Cloud, dict]:
    """(the cloud, what each step did), built whole in memory. `poses` [N, 3]: the base's pose at
    `timestamps`."""
    src = rec if isinstance(rec, CloudSource) else CloudSource.of(rec)
    report = progress or (lambda f, m: None)
    if src.vertical is None:
        raise ValueError(f"{src.name}: has no vertical LiDAR to build a cloud from")
    vertical = src.vertical.whole()
    cloud = assemble(vertical, timestamps, poses, max_range=cfg.max_range)
    stats: dict = {"assembled": len(cloud)}
    if cfg.colour and src.cameras and len(cloud):
        opts = _colour_options(cfg)
        stats.update(colour_cloud(cloud, vertical.timestamps, src.cameras[0], timestamps, poses, opts,
                                  progress=lambda f, msg: report(0.1 + 0.7 * f, msg)))
    if cfg.voxel_size > 0:
        report(0.82, f"voxel grid {cfg.voxel_size} m")
        cloud = voxel_downsample(cloud, cfg.voxel_size)
    if cfg.outlier_neighbours > 0:
        report(0.86, "removing outliers")
        cloud = remove_outliers(cloud, cfg.outlier_neighbours, cfg.outlier_std_ratio)
    return cloud, stats


def _colour_options(cfg: CloudConfig) -> ColourOptions:
    return ColourOptions(window_s=cfg.colour_window_s, occlusion_window_s=cfg.occlusion_window_s,
                         depth_cell_deg=cfg.depth_cell_deg, tolerance_m=cfg.occlusion_tolerance_m,
                         tolerance_rel=cfg.occlusion_tolerance_rel, max_range=cfg.max_range)


def build_cloud_file(rec: Recording | CloudSource, timestamps: np.ndarray, poses: np.ndarray, cfg: CloudConfig, path: Path,
                     progress: Callable[[float, str], None] | None = None, piece_scans: int = PIECE_SCANS) -> dict:
    """build_cloud, written to `path` (Cloud.save's format) a piece of the vertical scans at a
    time, so that the memory it needs does not grow with the survey's length; the same points,
    colours and counts. Each piece is placed with the scans around it (the colouring window and
    the depth buffer's, either side) and coloured by the images that can colour it: what every
    image sees and hides is what it would see with the whole cloud. Thinning and outlier removal
    work on the whole cloud, and a log out of time order is coloured in time order: those build
    it in memory. Returns build_cloud's counts, with points, coloured_points, bounds_min and
    bounds_max. From a CloudSource read from a folder, only a piece's vertical scans are held."""
    src = rec if isinstance(rec, CloudSource) else CloudSource.of(rec)
    report = progress or (lambda f, m: None)
    v = src.vertical
    if v is None:
        raise ValueError(f"{src.name}: has no vertical LiDAR to build a cloud from")
    t = np.asarray(v.timestamps, np.float64)
    if cfg.voxel_size > 0 or cfg.outlier_neighbours > 0 or (len(t) > 1 and np.any(np.diff(t) < 0)):
        whole, counts = build_cloud(src, timestamps, poses, cfg, progress)
        whole.save(path)
        return {**counts, "points": len(whole), "coloured_points": int(whole.coloured.sum()),
                "bounds_min": whole.xyz.min(axis=0).tolist() if len(whole) else [0.0] * 3,
                "bounds_max": whole.xyz.max(axis=0).tolist() if len(whole) else [0.0] * 3}
    colour = bool(cfg.colour and src.cameras)
    opts = _colour_options(cfg)
    margin = opts.window_s + opts.occlusion_window_s
    out = NpzAppender(path, xyz=(np.float64, (3,)), rgb=(np.uint8, (3,)), coloured=(np.bool_, ()),
                      scan_index=(np.int32, ()), image_index=(np.int32, ()))
    lo, hi = np.full(3, np.inf), np.full(3, -np.inf)
    assembled, coloured, cell = 0, 0, None
    seen: set[int] = set()
    N = len(t)
    try:
        for i0 in range(0, N, piece_scans):
            i1 = min(i0 + piece_scans, N)
            ta, tb = t[i0], (t[i1] if i1 < N else np.inf)
            j0 = int(np.searchsorted(t, ta - margin, side="left")) if colour else i0
            j1 = int(np.searchsorted(t, tb + margin, side="right")) if colour else i1
            piece = v.window(j0, j1)
            cloud = assemble(piece, timestamps, poses, max_range=cfg.max_range)
            if colour and len(cloud):
                done = i0 / N
                st = colour_cloud(cloud, piece.timestamps, src.cameras[0], timestamps, poses, opts,
                                  progress=lambda f, msg: report(0.1 + 0.8 * (done + f * (i1 - i0) / N), msg),
                                  image_times=(ta - opts.window_s, tb + opts.window_s), seen=seen)
                cell = st["depth_cell_px"]
            own = (cloud.scan_index >= i0 - j0) & (cloud.scan_index < i1 - j0)
            cloud = cloud.subset(own)
            cloud.scan_index += j0
            if len(cloud):
                lo, hi = np.minimum(lo, cloud.xyz.min(axis=0)), np.maximum(hi, cloud.xyz.max(axis=0))
            assembled += len(cloud)
            coloured += int(cloud.coloured.sum())
            out.append(xyz=cloud.xyz, rgb=cloud.rgb, coloured=cloud.coloured, scan_index=cloud.scan_index,
                       image_index=cloud.image_index)
            report(0.1 + 0.8 * i1 / N, f"{i1}/{N} vertical scans placed, {assembled:,} points")
        out.close()
    except BaseException:
        out.discard()
        path.unlink(missing_ok=True)
        raise
    stats: dict = {"assembled": assembled}
    if colour and assembled:
        stats.update({"images": len(seen), "coloured": coloured, "uncoloured": assembled - coloured,
                      "depth_cell_px": cell})
    return {**stats, "points": assembled, "coloured_points": coloured,
            "bounds_min": lo.tolist() if assembled else [0.0] * 3, "bounds_max": hi.tolist() if assembled else [0.0] * 3}
