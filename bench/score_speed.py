"""What one scan score and one hill climb cost, alone on one core: the scoring kernel every match
is made of (the filter's climbs and proposal, LiDAR odometry, the refinement), timed against a real
local map.

    .venv/bin/python bench/score_speed.py [RECORDING] [--scans N]

RECORDING (default Intel): LiDAR odometry over its first N scans (default 700) makes the local
map; each of the last 50 scans is scored at 4,000 poses around its own (3 cm, 1 degree) and
climbed from 100 of them, the best of 5 rounds each, as this machine's clock wanders (about a minute in
all). Run it with nothing else on the machine: a second process slows the kernels unevenly."""

from __future__ import annotations

import argparse
import math
import os
import time
from pathlib import Path

os.environ.setdefault("NUMBA_NUM_THREADS", "1")

import numpy as np  # noqa: E402
from numba import njit  # noqa: E402

from slamdesk.config import PipelineConfig  # noqa: E402
from slamdesk.recording import read_recording  # noqa: E402
from slamdesk.slam import kernels  # noqa: E402
from slamdesk.slam.lidar_odometry import LidarOdometry  # noqa: E402

INTEL = Path(__file__).resolve().parent.parent.parent / "shared" / "data" / "radish" / "intel.clf.bz2"


@njit(cache=True)
def _score_all(tm, poses, beams, lik):
    out = np.empty(poses.shape[0])
    for i in range(poses.shape[0]):
        out[i] = kernels.score_pose(tm, poses[i, 0], poses[i, 1], poses[i, 2], beams, lik)[0]
    return out


@njit(cache=True)
def _climb_all(tm, poses, beams, lik):
    out = np.empty((poses.shape[0], 4))
    for i in range(poses.shape[0]):
        out[i] = kernels.hill_climb(tm, poses[i, 0], poses[i, 1], poses[i, 2], beams, lik, 0.05, 0.05, 5, 0)
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("recording", nargs="?", default=str(INTEL))
    ap.add_argument("--scans", type=int, default=700)
    args = ap.parse_args()
    h = read_recording(args.recording).horizontal
    cfg = PipelineConfig()
    angles = h.angle_min + h.angle_increment * np.arange(h.ranges.shape[1])
    lo = LidarOdometry(angles, np.zeros(3), h.range_max, cfg.slam.lidar_odometry, cfg.slam.matching, cfg.map)
    n = min(args.scans, h.num_scans)
    poses = lo.run(h.timestamps[:n], h.ranges[:n])
    tm, rng = lo._tiles(), np.random.default_rng(0)
    score_t, climb_t, beams_n = [], [], []
    for k in range(n - 50, n):
        beams = lo._matchable(kernels.as_ranges(h.ranges[k]), lo.max_hit)
        starts = poses[k] + rng.normal(0, 1, (4000, 3)) * np.array([0.03, 0.03, math.radians(1)])
        _score_all(tm, starts[:2], beams, lo.lik), _climb_all(tm, starts[:2], beams, lo.lik)
        best_s = best_c = math.inf
        for _ in range(5):
            t0 = time.perf_counter()
            _score_all(tm, starts, beams, lo.lik)
            t1 = time.perf_counter()
            _climb_all(tm, starts[:100], beams, lo.lik)
            t2 = time.perf_counter()
            best_s, best_c = min(best_s, (t1 - t0) / len(starts)), min(best_c, (t2 - t1) / 100)
        score_t.append(best_s)
        climb_t.append(best_c)
        beams_n.append(int(np.isfinite(beams.ranges).sum()))
    print(f"{Path(args.recording).name}: local map of scans 0-{n - 1}, scans {n - 50}-{n - 1} ({np.mean(beams_n):.0f} "
          f"beams on average): a score {np.median(score_t) * 1e6:.2f} us, a climb {np.median(climb_t) * 1e3:.3f} ms "
          f"(medians over the scans, one core)")


if __name__ == "__main__":
    main()
