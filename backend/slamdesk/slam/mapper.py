"""The slam stage's algorithm: recording in, SlamResult out."""

from __future__ import annotations

from typing import Callable

from ..config import PipelineConfig
from ..errors import InputError
from ..recording.model import Recording, odometry_at_scans
from .. import se2
from .keyframes import motion_agrees, odometry_edges, select_nodes, sideways_jumps, wheel_disagreement
from .lidar_odometry import LidarOdometry
from .passthrough import odometry_passthrough
from .rbpf import run_filter
from .result import SlamResult
from .submaps import build_submaps
from .uncertainty import scan_weakness, weak_axes_of_edges, weak_stretches

Progress = Callable[[float, str], None]


def run_slam(rec: Recording, cfg: PipelineConfig, seed: int = 0, progress: Progress | None = None,
             live: Callable | None = None) -> SlamResult:
    """Poses for every scan, keyframe nodes, odometry edges and sub-maps. `live`: handed the map
    and path so far as it goes (LidarOdometry.run, then rbpf.run_filter), for a look at them.

    The motion source: wheel odometry checked against LiDAR odometry when the recording has
    both (`slam.motion = "auto"`: wherever the two differ, each particle's map picks the one
    its scan matches better, rbpf.ParticleFilter.update), LiDAR odometry alone otherwise."""
    report = progress or (lambda f, m: None)
    if cfg.slam.method == "odometry-passthrough":
        res = odometry_passthrough(rec, cfg.slam.keyframes)
        res.submaps = build_submaps(rec.horizontal, res.nodes, cfg.map, lambda f, m: report(0.5 + 0.5 * f, m))
        return res
    h = rec.horizontal
    mount = se2.from_matrix(h.T_base_sensor)
    angles = h.angles()
    beams = h.match_beams(cfg.slam.matching.max_beams)
    odo = None if cfg.slam.motion == "lidar" else odometry_at_scans(rec)
    if odo is None and cfg.slam.motion == "odometry":
        raise InputError(rec.name, "has no odometry, and the config asks for odometry as the motion source "
                                   "(slam.motion = \"odometry\"); use \"auto\" or \"lidar\"")
    motion, check = "odometry", None
    run_stats: dict = {}
    span = (0.0, 0.85)
    if odo is None or cfg.slam.motion == "auto":
        # with wheels, they hold along the axes the scans leave unfixed (filter.weak_axis_from_odometry);
        # LiDAR odometry's own hold is for when it is the motion source
        lo_cfg = cfg.slam.lidar_odometry
        if odo is not None:
            lo_cfg = lo_cfg.updated({"weak_axis_from_prediction": False})
        lidar_odo = LidarOdometry(angles, mount, h.range_max, lo_cfg, cfg.slam.matching, cfg.map, beams,
                                  cfg.slam.filter.tile_size)
        lo = lidar_odo.run(h.timestamps, h.ranges, lambda f, m: report(0.3 * f, m), live=live)
        run_stats["lidar_odometry_weak_axis_held"] = lidar_odo.held
        span = (0.3, 0.85)
        if odo is None:
            motion, odo = "lidar-odometry", lo
        else:
            motion, check = "odometry+lidar-odometry", lo
    poses, pf = run_filter(h.ranges, angles, mount, h.range_max, odo, cfg.slam, cfg.map, seed,
                           lambda f, m: report(span[0] + (span[1] - span[0]) * f, m), check=check, beams=beams,
                           wheels=motion != "lidar-odometry", live=live)
    max_free, doubts, filter_stats = pf.max_free, pf.doubts, pf.stats
    del pf  # the particles' maps (slam.filter.memory_mib and more) are not needed past here
    nodes = select_nodes(h.timestamps, poses, cfg.slam.keyframes)
    report(0.85, "finding where the scans leave the map unsure")
    weakness = scan_weakness(h.ranges, angles, beams, max_free)
    weak_axes = weak_axes_of_edges([n.scan_index for n in nodes], poses, mount, weakness,
                                   cfg.slam.matching.weak_information)
    # The edges between consecutive nodes. Where LiDAR odometry drives the filter, the mean of
    # the two's relative motions: LiDAR odometry matches every scan against a fresh local map
    # and is locally more accurate than the filter, whose maps hold every earlier pass
    # and whose poses are samples (office-loop: 1.5 vs 2.6 cm per 10 m), but its local map can
    # slide where little constrains it, where the filter's best particle random-walks along the
    # corridor as well (keyframes.edge_max_disagreement). Wheel odometry is locally worse than
    # the filter (Intel): there the filter's own.
    source = cfg.slam.keyframes.edge_source
    if source == "auto":
        source = "mean" if motion == "lidar-odometry" else "filter"
    run_stats["edge_source"] = source
    agree = None
    if source == "mean":
        agree = motion_agrees(nodes, odo, cfg.slam.keyframes)
        run_stats["edges_from_the_filter"] = int((~agree).sum())
    # Along an axis the scans left unfixed the filter's edge says little (keyframes.weak_edge_sigma_per_m),
    # so that a loop or a control point can stretch it; wheels that measured the motion there
    # hold it instead (docs/slam.md, "The wheels in the graph"). Only into the filter's own edges:
    # a motion or mean edge holds the wheels already.
    # Only wheels that track the filter well inside their model's width are trusted with it:
    # the 20 generated worlds with wheels 0.018-0.115 of its variance; FR079's 1.17, Intel's 2.22.
    wheels = jumps = None
    if cfg.slam.keyframes.edges_with_wheels and motion != "lidar-odometry" and source == "filter":
        spread = wheel_disagreement(nodes, odo, cfg.slam.filter)
        run_stats["wheel_disagreement"] = round(spread, 4)
        if spread <= cfg.slam.keyframes.wheels_max_disagreement:
            wheels = odo
            if cfg.slam.keyframes.jump_gate_sigma > 0:
                jumps = sideways_jumps(nodes, odo, cfg.slam.filter, spread,
                                       cfg.slam.keyframes.jump_window, cfg.slam.keyframes.jump_gate_sigma)
                run_stats["edges_where_the_filter_jumped_sideways"] = int(jumps.sum())
    edges = odometry_edges(nodes, cfg.slam.keyframes, None if source == "filter" else odo, agree, weak_axes, wheels,
                           cfg.slam.filter, jumps)
    run_stats["edges_fused_with_wheels"] = 0 if wheels is None else sum(a is not None for a in weak_axes)
    run_stats["edges_weak_along_an_axis"] = sum(a is not None for a in weak_axes)
    res = SlamResult(f"rbpf+{motion}", h.timestamps.copy(), poses, nodes, edges)
    res.weak_stretches = weak_stretches(poses, mount, weakness, doubts, cfg.slam.uncertainty,
                                        cfg.slam.matching.weak_information)
    res.submaps = build_submaps(h, nodes, cfg.map, lambda f, m: report(0.86 + 0.14 * f, m))
    res.stats = {"particles": cfg.slam.filter.particles, "motion": motion, **run_stats, **filter_stats.__dict__,
                 "weak_stretches": len(res.weak_stretches),
                 "weak_length_m": round(sum(w.length_m for w in res.weak_stretches), 2)}
    return res
