"""Is the filter's scan match biased along the motion on a simulated recording? Each update scan
(every 0.5 m or 15 degrees of the true path, as the filter updates) is matched against a map of the
update scans of the previous BACK metres integrated at their *true* poses, the climb starting at
the true pose moved START metres along the heading. Prints the mean and spread of where the climbs
end along and across the motion: an unbiased match ends near 0 whatever the start.

    .venv/bin/python bench/match_bias.py --recording DIR [--back 15] [--start 0.03] [--every 3]
                                         [--gauss-newton 4] [--smooth-ranges]

DIR is a `slamdesk simulate` output folder (tuning seeds are those below 1000)."""

from __future__ import annotations

import argparse
import math

import numpy as np

from slamdesk import se2
from slamdesk.config import PipelineConfig
from slamdesk.recording import read_recording
from slamdesk.recording.model import interpolate_poses
from slamdesk.slam.rbpf import ParticleFilter, TileMaps


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--recording", required=True)
    ap.add_argument("--back", type=float, default=15.0, help="m of earlier update scans in the map")
    ap.add_argument("--start", type=float, default=0.0, help="m along the heading the climb starts from")
    ap.add_argument("--every", type=int, default=3, help="try every this many updates")
    ap.add_argument("--gauss-newton", type=int, help="slam.matching.gauss_newton (default: the default's)")
    ap.add_argument("--smooth-ranges", action="store_true", help="slam.matching.smooth_ranges on")
    a = ap.parse_args()
    rec = read_recording(a.recording)
    if rec.ground_truth is None:
        raise SystemExit(f"{a.recording}: has no ground truth")
    h, cfg = rec.horizontal, PipelineConfig()
    gt = interpolate_poses(rec.ground_truth.timestamps, rec.ground_truth.poses, h.timestamps)
    mount = se2.from_matrix(h.T_base_sensor)
    updates = [0]
    for k in range(1, len(gt)):
        u = se2.between(gt[updates[-1]], gt[k])
        if math.hypot(u[0], u[1]) >= cfg.slam.filter.update_min_translation or \
                abs(u[2]) >= math.radians(cfg.slam.filter.update_min_rotation_deg):
            updates.append(k)
    walked = np.r_[0, np.cumsum(np.linalg.norm(np.diff(gt[:, :2], axis=0), axis=1))]
    slam = cfg.slam.updated({"filter.particles": 1})
    if a.gauss_newton is not None:
        slam = slam.updated({"matching.gauss_newton": a.gauss_newton})
    if a.smooth_ranges:
        slam = slam.updated({"matching.smooth_ranges": True})
    ends, heading = [], []
    for n in range(40, len(updates), a.every):
        K = updates[n]
        pf = ParticleFilter(slam.filter, slam.matching, cfg.map, h.angles(), mount, h.range_max, 0,
                            h.match_beams(slam.matching.max_beams))
        pf.maps = TileMaps(1, pf.spec)
        for k in updates[:n]:
            if walked[K] - walked[k] <= a.back:
                pf.X[0] = gt[k]
                pf._integrate(h.ranges[k])
        th = gt[K, 2]
        start = gt[K] + np.array([a.start * math.cos(th), a.start * math.sin(th), 0.0])
        pose, _, _ = pf._match(start[None], pf.match_ranges(h.ranges[K]))
        e = pose[0, :2] - gt[K, :2]
        heading.append(math.degrees(se2.wrap(pose[0, 2] - gt[K, 2])))
        ends.append((e[0] * math.cos(th) + e[1] * math.sin(th), -e[0] * math.sin(th) + e[1] * math.cos(th)))
    e = np.array(ends)
    print(f"{a.recording}: {len(e)} updates, the climb from {100 * a.start:+.0f} cm ends along the motion "
          f"{1000 * e[:, 0].mean():+.1f} +- {1000 * e[:, 0].std():.1f} mm (the mean's standard error "
          f"{1000 * e[:, 0].std() / math.sqrt(len(e)):.1f}), across {1000 * e[:, 1].mean():+.1f} +- "
          f"{1000 * e[:, 1].std():.1f} mm, heading {np.mean(heading):+.3f} +- {np.std(heading):.3f} degrees")


if __name__ == "__main__":
    main()
