"""Where the map is unsure: the stretches of a trajectory that the scans did not fix.

Three signs, each measured where it arises: a scan that leaves a direction of motion unfixed
(information.py: a plain corridor, an open hall with one wall in range), a filter update
whose particles' matches failed (they fell back to the motion model), and particles that
disagree about where the rig is (their spread). A run of such scans is a weak stretch: stored
with the trajectory, drawn on the map, listed in the accuracy report, sent to review with the
advice to tie it down (a landmark or a control point), and a reason to hold a loop whose ends
lie in one for review."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ..config import UncertaintyConfig
from .information import WeakDirection, scan_information, weakest_direction

REASONS = {
    "unconstrained": "the scans do not fix the motion along one direction (a plain corridor, one wall in range)",
    "failed_match": "the scans did not match the map; the motion model carried the pose",
    "particles_disagree": "the filter's particles disagree about the pose",
}


@dataclass
class WeakStretch:
    first_scan: int
    last_scan: int
    reasons: list[str]  # keys of REASONS
    length_m: float  # travelled along the trajectory
    direction_deg: float | None = None  # map frame, the weak axis (mod 180) where unconstrained
    information: float | None = None  # beams: the least any of its scans gave along its weak direction
    failed_fraction: float = 0.0  # the most particles whose match failed at one update
    spread_m: float = 0.0  # the particles' largest spread


def scan_weak_direction(ranges: np.ndarray, cosa: np.ndarray, sina: np.ndarray, beams: np.ndarray,
                        max_free: float, sparse: bool = False) -> WeakDirection | None:
    """One scan's weakest direction (sensor frame) over its matched `beams`, returns beyond
    `max_free` left out as the matchers leave them; None with fewer than 3 returns. `sparse`:
    with surfaces fitted to hits far apart (information.SPARSE_RADIUS_M), for LiDAR odometry,
    whose local maps keep far walls. Not for the filter, the weak stretches or the loops: on
    generated world 1008 (a SICK at 0.5 degrees, wheels) they left no scan weak and the filter's
    matches slid where its wheels had held them (1-second error 1.06 -> 1.45 cm RMS)."""
    r = np.where(ranges <= max_free, ranges, np.nan)
    if np.isfinite(r[beams]).sum() < 3:
        return None
    return weakest_direction(scan_information(r, cosa, sina, beams, sparse))


def scan_weakness(ranges: np.ndarray, angles: np.ndarray, beams: np.ndarray, max_free: float) -> np.ndarray:
    """Every scan's information along its weakest direction and that direction in the sensor
    frame: [N, 3] (beams, dx, dy); NaN where a scan has fewer than 3 returns."""
    cosa, sina = np.cos(angles), np.sin(angles)
    out = np.full((ranges.shape[0], 3), np.nan)
    for k in range(ranges.shape[0]):
        w = scan_weak_direction(ranges[k], cosa, sina, beams, max_free)
        if w is not None:
            out[k] = w.information, w.direction[0], w.direction[1]
    return out


def _mean_axis(angles: np.ndarray) -> float:
    """The mean of axes (an angle and its opposite are the same axis): half the mean of the
    doubled angles, radians."""
    return 0.5 * math.atan2(np.sin(2 * angles).sum(), np.cos(2 * angles).sum())


def _runs(flag: np.ndarray) -> list[tuple[int, int]]:
    """(first, last) of each run of True."""
    d = np.diff(np.concatenate([[0], flag.astype(np.int8), [0]]))
    return list(zip(np.flatnonzero(d == 1), np.flatnonzero(d == -1) - 1))


def weak_stretches(poses: np.ndarray, mount: np.ndarray, weakness: np.ndarray,
                   doubts: list[tuple[int, float, float]], cfg: UncertaintyConfig,
                   weak_information: float) -> list[WeakStretch]:
    """The weak stretches of a trajectory `poses` [N, 3] (base, map frame): runs of scans that
    are unconstrained (weakness[:, 0] under `weak_information`: slam.matching's), or that lie between
    two filter updates the later of which had failed matches (at least `cfg.failed_fraction` of the
    particles) or particles spread over more than `cfg.spread_m`. Runs closer than `cfg.merge_gap_m`
    along the path are one stretch; an unconstrained run shorter than `cfg.min_length_m` is dropped
    (a scan or two with a door opening in front of a wall)."""
    N = poses.shape[0]
    if N == 0:
        return []
    step = np.concatenate([[0.0], np.hypot(*np.diff(poses[:, :2], axis=0).T)])
    travelled = np.cumsum(step)
    info = weakness[:, 0]
    unconstrained = np.isfinite(info) & (info < weak_information)
    failed = np.zeros(N)
    spread = np.zeros(N)
    last = 0
    for k, frac, sp in doubts:  # an update's doubt covers the scans since the one before
        failed[last + 1:k + 1] = np.maximum(failed[last + 1:k + 1], frac)
        spread[last + 1:k + 1] = np.maximum(spread[last + 1:k + 1], sp)
        last = k
    doubtful = (failed >= cfg.failed_fraction) | (spread > cfg.spread_m)
    runs = _runs(unconstrained | doubtful)
    merged: list[list[int]] = []
    for a, b in runs:
        if merged and travelled[a] - travelled[merged[-1][1]] < cfg.merge_gap_m:
            merged[-1][1] = b
        else:
            merged.append([a, b])
    # the weak axis in the map frame: the sensor's direction turned by the sensor's heading
    heading = poses[:, 2] + mount[2]
    out = []
    for a, b in merged:
        sl = slice(a, b + 1)
        length = float(travelled[b] - travelled[a])
        reasons = []
        u = unconstrained[sl]
        if u.any():
            reasons.append("unconstrained")
        if (failed[sl] >= cfg.failed_fraction).any():
            reasons.append("failed_match")
        if (spread[sl] > cfg.spread_m).any():
            reasons.append("particles_disagree")
        if reasons == ["unconstrained"] and length < cfg.min_length_m:
            continue
        direction = least = None
        if u.any():
            ks = np.arange(a, b + 1)[u]
            ang = np.arctan2(weakness[ks, 2], weakness[ks, 1]) + heading[ks]
            direction = float(np.degrees(_mean_axis(ang)) % 180.0)
            least = float(np.nanmin(info[ks]))
        out.append(WeakStretch(int(a), int(b), reasons, round(length, 3), direction, least,
                               float(failed[sl].max()), float(spread[sl].max())))
    return out


def weak_axes_of_edges(scan_of_nodes: list[int], poses: np.ndarray, mount: np.ndarray, weakness: np.ndarray,
                       weak_information: float) -> list[np.ndarray | None]:
    """For the edge between each pair of consecutive nodes (their scans `scan_of_nodes`): the
    axis (a unit vector in the first node's frame) along which most of its scans were
    unconstrained (under `weak_information`), or None. The edge then says little along that axis (keyframes.odometry_edges),
    so a landmark, a control point or a loop can move its nodes along a corridor without
    fighting odometry that was never measured there."""
    out: list[np.ndarray | None] = []
    info = weakness[:, 0]
    for a, b in zip(scan_of_nodes[:-1], scan_of_nodes[1:]):
        ks = np.arange(a + 1, b + 1)
        weak = ks[np.isfinite(info[ks]) & (info[ks] < weak_information)]
        if len(ks) == 0 or len(weak) < 0.5 * len(ks):
            out.append(None)
            continue
        ang = np.arctan2(weakness[weak, 2], weakness[weak, 1]) + poses[weak, 2] + mount[2] - poses[a, 2]
        t = _mean_axis(ang)
        out.append(np.array([math.cos(t), math.sin(t)]))
    return out
