"""The cloud stage's algorithm: the vertical scans placed along a trajectory, coloured from the
first camera's panoramas, thinned and cleaned as configured."""

from __future__ import annotations

from typing import Callable

import numpy as np

from ..config import CloudConfig
from ..recording.model import Recording
from .assembly import Cloud, assemble, remove_outliers, voxel_downsample
from .colour import ColourOptions, colour_cloud


def build_cloud(rec: Recording, timestamps: np.ndarray, poses: np.ndarray, cfg: CloudConfig,
                progress: Callable[[float, str], None] | None = None) -> tuple[Cloud, dict]:
    """(the cloud, what each step did). `poses` [N, 3]: the base's pose at `timestamps`."""
    report = progress or (lambda f, m: None)
    if rec.vertical is None:
        raise ValueError(f"{rec.name}: has no vertical LiDAR to build a cloud from")
    cloud = assemble(rec.vertical, timestamps, poses, max_range=cfg.max_range)
    stats: dict = {"assembled": len(cloud)}
    if cfg.colour and rec.cameras and len(cloud):
        opts = ColourOptions(window_s=cfg.colour_window_s, occlusion_window_s=cfg.occlusion_window_s,
                             depth_cell_deg=cfg.depth_cell_deg, tolerance_m=cfg.occlusion_tolerance_m,
                             tolerance_rel=cfg.occlusion_tolerance_rel, max_range=cfg.max_range)
        stats.update(colour_cloud(cloud, rec.vertical.timestamps, rec.cameras[0], timestamps, poses, opts,
                                  progress=lambda f, msg: report(0.1 + 0.7 * f, msg)))
    if cfg.voxel_size > 0:
        report(0.82, f"voxel grid {cfg.voxel_size} m")
        cloud = voxel_downsample(cloud, cfg.voxel_size)
    if cfg.outlier_neighbours > 0:
        report(0.86, "removing outliers")
        cloud = remove_outliers(cloud, cfg.outlier_neighbours, cfg.outlier_std_ratio)
    return cloud, stats
