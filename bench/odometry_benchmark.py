"""LiDAR odometry and the particle filter against a simulated recording's ground truth, before any
loop closure: how far each drifts (after a rigid fit to the truth, what spans between targets
see) and how good each is locally (the error of the relative pose over every 10 m of travel).

    .venv/bin/python bench/odometry_benchmark.py --recording DIR [--config FILE] [--seed N] [--segments]
                                                [--lidar-only]

DIR is a `slamdesk simulate` output folder (e.g. `slamdesk simulate builtin:walking-street --seed 1
--out DIR`). --segments prints every 10 m stretch, to find where one of them slides."""

from __future__ import annotations

import argparse
import time

import numpy as np

from slamdesk.config import load_config
from slamdesk.metrics.alignment import rigid_fit_2d
from slamdesk.recording import read_recording
from slamdesk.recording.model import interpolate_poses
from slamdesk import se2
from slamdesk.slam.lidar_odometry import lidar_odometry
from slamdesk.slam.rbpf import run_filter


def errors(poses: np.ndarray, truth: np.ndarray, step_m: float = 10.0) -> dict:
    """Rigid-fit position error, and the relative pose error over every `step_m` of travel."""
    R, t = rigid_fit_2d(poses[:, :2], truth[:, :2])
    e = np.hypot(*(poses[:, :2] @ R.T + t - truth[:, :2]).T)
    s = np.r_[0.0, np.cumsum(np.hypot(*np.diff(truth[:, :2], axis=0).T))]
    segments, k = [], 0
    while True:
        j = int(np.searchsorted(s, s[k] + step_m))
        if j >= len(s):
            break
        d = se2.between(se2.between(truth[k], truth[j]), se2.between(poses[k], poses[j]))
        segments.append((s[k], float(np.hypot(d[0], d[1])), float(d[0])))
        k = j
    seg = np.array(segments) if segments else np.zeros((0, 3))
    return {"rigid_mean": float(e.mean()), "rigid_p95": float(np.percentile(e, 95)), "rigid_max": float(e.max()),
            "seg_median": float(np.median(seg[:, 1])) if len(seg) else 0.0,
            "seg_worst": float(seg[:, 1].max()) if len(seg) else 0.0,
            "seg_worst_at": float(seg[seg[:, 1].argmax(), 0]) if len(seg) else 0.0,
            "seg_along_mean": float(seg[:, 2].mean()) if len(seg) else 0.0, "segments": seg}


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--recording", required=True)
    ap.add_argument("--config")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--segments", action="store_true")
    ap.add_argument("--lidar-only", action="store_true", help="LiDAR odometry alone, not the filter")
    args = ap.parse_args()
    cfg = load_config(args.config)
    rec = read_recording(args.recording)
    if rec.ground_truth is None:
        raise SystemExit(f"{args.recording}: no ground truth (a simulated recording has one)")
    h, gt = rec.horizontal, rec.ground_truth
    truth = interpolate_poses(gt.timestamps, gt.poses, h.timestamps)
    truth = se2.compose(se2.inverse(truth[0]), truth)  # in the frame of the first pose, as the map
    mount, angles = se2.from_matrix(h.T_base_sensor), h.angles()
    t0 = time.perf_counter()
    lo = lidar_odometry(h.timestamps, h.ranges, angles, mount, h.range_max, cfg.slam, cfg.map)
    t1 = time.perf_counter()
    runs = [("LiDAR odometry", lo, t1 - t0)]
    if not args.lidar_only:
        filt, _ = run_filter(h.ranges, angles, mount, h.range_max, lo, cfg.slam, cfg.map, args.seed)
        runs.append(("particle filter", filt, time.perf_counter() - t1))
    duration = float(h.timestamps[-1] - h.timestamps[0])
    print(f"{rec.name}: {len(h.timestamps)} scans of {h.num_beams} beams, {duration:.0f} s of recording")
    for name, poses, secs in runs:
        r = errors(poses, truth)
        print(f"{name:16s} {secs:6.1f} s: after a rigid fit mean {r['rigid_mean'] * 100:.2f} cm, p95 "
              f"{r['rigid_p95'] * 100:.2f}, max {r['rigid_max'] * 100:.2f}; per 10 m median {r['seg_median'] * 100:.1f} cm, "
              f"worst {r['seg_worst'] * 100:.1f} cm at {r['seg_worst_at']:.0f} m, along the way "
              f"{r['seg_along_mean'] * 100:+.2f} cm on average")
        if args.segments:
            print("   " + " ".join(f"{s:.0f}:{e * 100:.1f}" for s, e, _ in r["segments"]))


if __name__ == "__main__":
    main()
