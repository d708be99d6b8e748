"""The slam stage alone on a simulated recording, against its ground truth: the trajectory's error
after a rigid fit (ATE), the weak stretches and what the holds did. To compare a setting with the
default on one recording without loops, graph or cloud in the way.

    .venv/bin/python bench/slam_stage.py --recording DIR [--set slam.lidar_odometry.weak_axis_from_prediction=false ...]

DIR is a `slamdesk simulate` output folder (e.g. `slamdesk simulate builtin:random --seed 5 --out
DIR`, the tuning seeds are those below 1000)."""

from __future__ import annotations

import argparse
import json
import time

import numpy as np

from slamdesk.config import PipelineConfig
from slamdesk.metrics.alignment import rigid_fit_2d
from slamdesk.recording import read_recording
from slamdesk.recording.model import interpolate_poses
from slamdesk.slam.mapper import run_slam


def overrides(pairs: list[str]) -> dict:
    """["slam.matching.x=1", ...] as {"slam": {"matching": {"x": 1}}}; values read as JSON where
    they can be."""
    out: dict = {}
    for pair in pairs:
        key, _, raw = pair.partition("=")
        *sections, name = key.split(".")
        try:
            value = json.loads(raw)
        except json.JSONDecodeError:
            value = raw
        node = out
        for section in sections:
            node = node.setdefault(section, {})
        node[name] = value
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--recording", required=True)
    ap.add_argument("--set", action="append", default=[], metavar="SECTION.KEY=VALUE")
    ap.add_argument("--seed", type=int, default=0, help="the filter's seed")
    args = ap.parse_args()
    rec = read_recording(args.recording)
    if rec.ground_truth is None:
        raise SystemExit(f"{args.recording}: has no ground truth")
    cfg = PipelineConfig.model_validate(overrides(args.set))
    t = time.perf_counter()
    res = run_slam(rec, cfg, seed=args.seed)
    wall = time.perf_counter() - t
    truth = interpolate_poses(rec.ground_truth.timestamps, rec.ground_truth.poses, res.timestamps)
    R, tr = rigid_fit_2d(res.poses[:, :2], truth[:, :2])
    e = np.linalg.norm(res.poses[:, :2] @ R.T + tr - truth[:, :2], axis=1)
    st = res.stats
    out = {"recording": args.recording, "set": args.set, "ate_rmse_m": float(np.sqrt((e ** 2).mean())),
           "ate_max_m": float(e.max()), "weak_stretches": len(res.weak_stretches),
           "weak_length_m": round(sum(w.length_m for w in res.weak_stretches), 2),
           "filter_weak_axis_held": st.get("weak_axis_held"),
           "lidar_odometry_weak_axis_held": st.get("lidar_odometry_weak_axis_held"), "slam_s": round(wall, 1)}
    print(f"{args.recording} {' '.join(args.set) or '(defaults)'}: ATE {100 * out['ate_rmse_m']:.2f} cm, max "
          f"{100 * out['ate_max_m']:.1f} cm; {out['weak_stretches']} weak stretches ({out['weak_length_m']} m); "
          f"{wall:.0f} s")
    print(json.dumps(out))


if __name__ == "__main__":
    main()
