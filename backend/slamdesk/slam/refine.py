"""Scan-to-map refinement: every scan hill-climbed against the map made of the keyframe nodes'
scans at their (optimised) poses, the way Cartographer matches every scan against its sub-map.

Between the filter's updates, scans take their poses from the motion source (odometry or LiDAR
odometry) with the correction interpolated; that motion's rotational error is what the filter's
per-scan poses keep. A scan that finds the map well, and does not move far, takes the refined
pose; the others keep theirs (a corridor that slides, a scan that sees little)."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ..config import MapConfig, MatchConfig, RefinementConfig
from ..recording.model import ScanStream, ScanWindows
from .. import se2
from .matcher import ScanMatcher
from .result import Node


# scans hill-climbed per call: enough for both cores, and an hour's ranges are never copied
# whole (108,478 scans of 1,081 beams: 0.44 GiB)
REFINE_CHUNK = 8192
# beyond twice the free range: the climb's steps and the likelihood's kernel reach a little further
REACH_MARGIN_M = 2.0


@dataclass
class RefineStats:
    scans: int
    refined: int
    median_shift_m: float
    median_turn_deg: float


def refine_scan_poses(scans: ScanStream, nodes: list[Node], poses: np.ndarray, cfg: RefinementConfig,
                      matching: MatchConfig, map_cfg: MapConfig, only: np.ndarray | None = None,
                      windows: ScanWindows | None = None) -> tuple[np.ndarray, RefineStats]:
    """`only`: the indices of the scans to refine (None: every scan); the others keep their poses.
    `windows`: where `scans` holds only the nodes' scans (ScanStream.held), the stream's scans
    read a window at a time for the others."""
    which = np.arange(len(poses)) if only is None else np.asarray(only, np.int64)
    out = poses.copy()
    if len(which) == 0:
        return out, RefineStats(len(poses), 0, 0.0, 0.0)
    mount = se2.from_matrix(scans.T_base_sensor)
    matcher = ScanMatcher(scans.angles(), mount, scans.range_max, matching, map_cfg,
                          beams=scans.match_beams(matching.max_beams))
    reach = 2 * min(map_cfg.max_free_range, scans.range_max) + REACH_MARGIN_M
    for n in nodes if only is None else nodes_in_reach(nodes, poses[which], mount, reach):
        matcher.add_scan(n.pose, scans.scan(n.scan_index))
    start = poses[which]
    refined, matched = np.empty_like(start), np.empty(len(which))
    for a in range(0, len(which), REFINE_CHUNK):  # each scan alone: a chunk's ranges at a time
        c = slice(a, a + REFINE_CHUNK)
        refined[c], matched[c] = matcher.refine(_chunk(scans, windows, which[c]), start[c])
    d = se2.between(start, refined)
    shift = np.hypot(d[:, 0], d[:, 1])
    turn = np.abs(d[:, 2])
    ok = ((matched >= cfg.min_matched) & (shift <= cfg.max_shift)
          & (turn <= math.radians(cfg.max_turn_deg)))
    out[which[ok]] = refined[ok]
    stats = RefineStats(len(poses), int(ok.sum()), float(np.median(shift[ok])) if ok.any() else 0.0,
                        float(np.degrees(np.median(turn[ok]))) if ok.any() else 0.0)
    return out, stats


def nodes_in_reach(nodes: list[Node], scan_poses: np.ndarray, mount: np.ndarray, reach: float) -> list[Node]:
    """The nodes whose sensor is within `reach` of some scan's sensor (scan_poses: base poses).
    A scan's match reads the map's cells within the free range of its sensor, and a cell's counts
    come from the node scans whose sensor lies within the free range of it: the map of these
    nodes is, around those scans, the map of all of them, count for count. (A re-optimisation
    after a review refines the few scans its graph moved: it need not map every node's scan.)"""
    if not nodes or len(scan_poses) == 0:
        return []
    cell = 1.0  # the scans' sensors on a 1 m grid: a stretch of moved scans is a few cells
    at = se2.compose(scan_poses, mount)[:, :2]
    centres = (np.unique(np.floor(at / cell), axis=0) + 0.5) * cell
    sensors = se2.compose(np.stack([n.pose for n in nodes]), mount)[:, :2]
    near = np.zeros(len(nodes), bool)
    limit = (reach + cell * math.sqrt(0.5)) ** 2
    for a in range(0, len(centres), 256):
        d2 = ((sensors[:, None, :] - centres[None, a:a + 256, :]) ** 2).sum(-1)
        near |= (d2 <= limit).any(1)
    return [n for n, k in zip(nodes, near) if k]


def _chunk(scans: ScanStream, windows: ScanWindows | None, idx: np.ndarray) -> np.ndarray:
    """The ranges of the scans idx (in order): from `scans` where it holds them all, else read
    from the stream's windows, REFINE_CHUNK scans at a time."""
    if windows is None or scans.held is None:
        return scans.scans(idx)
    return windows.rows_of(idx, REFINE_CHUNK)
