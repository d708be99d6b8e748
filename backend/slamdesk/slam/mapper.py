"""The slam stage's algorithm: recording in, SlamResult out."""

from __future__ import annotations

from typing import Callable

from ..config import PipelineConfig
from ..errors import InputError
from ..recording.model import Recording, odometry_at_scans
from . import se2
from .keyframes import odometry_edges, select_nodes
from .lidar_odometry import lidar_odometry
from .passthrough import odometry_passthrough
from .rbpf import run_filter
from .result import SlamResult
from .submaps import build_submaps

Progress = Callable[[float, str], None]


def run_slam(rec: Recording, cfg: PipelineConfig, seed: int = 0, progress: Progress | None = None) -> SlamResult:
    """Poses for every scan, keyframe nodes, odometry edges and sub-maps.

    The motion source is the wheel odometry when the recording has it, LiDAR odometry otherwise."""
    report = progress or (lambda f, m: None)
    if cfg.slam.method == "odometry-passthrough":
        res = odometry_passthrough(rec, cfg.slam)
        res.submaps = build_submaps(rec.horizontal, res.nodes, cfg.map, lambda f, m: report(0.5 + 0.5 * f, m))
        return res
    h = rec.horizontal
    mount = se2.from_matrix(h.T_base_sensor)
    angles = h.angles()
    odo = None if cfg.slam.motion == "lidar" else odometry_at_scans(rec)
    if odo is None and cfg.slam.motion == "odometry":
        raise InputError(rec.name, "has no odometry, and the config asks for odometry as the motion source "
                                   "(slam.motion = \"odometry\"); use \"auto\" or \"lidar\"")
    motion = "odometry"
    span = (0.0, 0.85)
    if odo is None:
        motion = "lidar-odometry"
        odo = lidar_odometry(h.timestamps, h.ranges, angles, mount, h.range_max, cfg.slam, cfg.map,
                             lambda f, m: report(0.3 * f, m))
        span = (0.3, 0.85)
    poses, pf = run_filter(h.ranges, angles, mount, h.range_max, odo, cfg.slam, cfg.map, seed,
                           lambda f, m: report(span[0] + (span[1] - span[0]) * f, m))
    nodes = select_nodes(h.timestamps, poses, cfg.slam)
    res = SlamResult(f"rbpf+{motion}", h.timestamps.copy(), poses, nodes, odometry_edges(nodes, cfg.slam))
    res.submaps = build_submaps(h, nodes, cfg.map, lambda f, m: report(0.85 + 0.15 * f, m))
    res.stats = {"particles": cfg.slam.particles, "motion": motion, **pf.stats.__dict__}
    return res
