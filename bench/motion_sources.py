"""Wheel odometry against LiDAR odometry, update by update, on a log that has both: where do they
disagree, by how much, and do the filter's failed matches sit there? For finding why a map
folds with its odometry (issue 16). Prints the distribution of the disagreement per 0.5 m of
travel and the first failures of the filter.

    .venv/bin/python bench/motion_sources.py ../shared/data/radish/fr079.clf.bz2 [--seed 0]
"""

from __future__ import annotations

import argparse
import math
import time

import numpy as np

from slamdesk.config import PipelineConfig
from slamdesk.recording import read_recording
from slamdesk.recording.model import odometry_at_scans
from slamdesk import se2
from slamdesk.slam import rbpf
from slamdesk.slam.lidar_odometry import lidar_odometry


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("log")
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args()
    cfg = PipelineConfig()
    rec = read_recording(args.log)
    h = rec.horizontal
    mount = se2.from_matrix(h.T_base_sensor)
    wheel = odometry_at_scans(rec)
    t0 = time.perf_counter()
    lo = lidar_odometry(h.timestamps, h.ranges, h.angles(), mount, h.range_max, cfg.slam, cfg.map)
    print(f"{rec.name}: {h.num_scans} scans; LiDAR odometry {time.perf_counter() - t0:.1f} s")
    # the two's motions over the same stretches of about 0.5 m of wheel travel
    marks = [0]
    for k in range(1, len(wheel)):
        d = se2.between(wheel[marks[-1]], wheel[k])
        if math.hypot(d[0], d[1]) >= 0.5 or abs(d[2]) >= math.radians(15):
            marks.append(k)
    marks = np.array(marks)
    dw = np.array([se2.between(wheel[a], wheel[b]) for a, b in zip(marks[:-1], marks[1:])])
    dl = np.array([se2.between(lo[a], lo[b]) for a, b in zip(marks[:-1], marks[1:])])
    dxy = np.hypot(*(dw[:, :2] - dl[:, :2]).T)
    dth = np.degrees(np.abs(se2.wrap(dw[:, 2] - dl[:, 2])))
    for name, v, unit in (("translation", dxy * 100, "cm"), ("rotation", dth, "deg")):
        q = np.percentile(v, [50, 90, 99, 100])
        print(f"wheel - LiDAR per step, {name}: median {q[0]:.2f}, p90 {q[1]:.2f}, p99 {q[2]:.2f}, max {q[3]:.2f} {unit}")
    # a clock offset between the laser and the odometry shows as rotation disagreement while turning
    if rec.odometry is not None and len(rec.odometry):
        from slamdesk.recording.model import interpolate_poses

        for off in (-0.3, -0.2, -0.1, 0.0, 0.1, 0.2, 0.3):
            wo = interpolate_poses(rec.odometry.timestamps, rec.odometry.poses, h.timestamps + off)
            d = np.array([se2.between(wo[a], wo[b]) for a, b in zip(marks[:-1], marks[1:])])
            r = np.degrees(np.abs(se2.wrap(d[:, 2] - dl[:, 2])))
            print(f"  odometry stream read at scan time {off:+.1f} s: rotation p90 {np.percentile(r, 90):.2f} deg")
    big = np.flatnonzero((dth > 3.0) | (dxy > 0.10))
    print(f"steps where they differ by > 3 deg or > 10 cm: {len(big)} of {len(dxy)}; first at scans "
          f"{', '.join(str(int(marks[i])) for i in big[:8])}")
    failed_at = []
    update = rbpf.ParticleFilter.update

    def recording_update(self, scan_index, ranges, u):  # which updates had a failed match
        before = self.stats.match_failures
        update(self, scan_index, ranges, u)
        if self.stats.match_failures > before:
            failed_at.append(scan_index)

    rbpf.ParticleFilter.update = recording_update
    t0 = time.perf_counter()
    poses, pf = rbpf.run_filter(h.ranges, h.angles(), mount, h.range_max, wheel, cfg.slam, cfg.map, args.seed)
    print(f"filter on wheel odometry: {pf.stats.updates} updates, {pf.stats.match_failures} failed particle matches, "
          f"{pf.stats.resamples} resamples, {time.perf_counter() - t0:.1f} s; {len(failed_at)} updates with a "
          f"failure, the first at scans {', '.join(map(str, failed_at[:8]))}")
    if failed_at:
        near = [int(np.argmin(np.abs(marks - k))) for k in failed_at[:8]]
        print("wheel - LiDAR at those first failures (cm, deg): "
              + ", ".join(f"{dxy[min(i, len(dxy) - 1)] * 100:.1f}/{dth[min(i, len(dth) - 1)]:.1f}" for i in near))


if __name__ == "__main__":
    main()
