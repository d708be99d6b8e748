"""Why Gauss-Newton finishes a scan match worse than the hill climb: LiDAR odometry over a
recording (the defaults, unchanged), and at each scan's fine climb, from the same start on the
same local map, the other ways to finish it; then how rough the score is around the climb's peak.

    .venv/bin/python bench/gauss_newton_vs_climb.py RECORDING [--scans 600]

Prints, per way of finishing, the mean score and the RMS offset from the default climb (five
halvings); and along x within 2 mm of a finer climb's peak (0.02 mm steps) how far the score
is off a quadratic, its largest jump, and the quadratic's own rise over those 2 mm."""

from __future__ import annotations

import argparse
import math

import numpy as np

from slamdesk import se2
from slamdesk.config import PipelineConfig
from slamdesk.recording import read_recording
from slamdesk.slam import kernels
from slamdesk.slam.lidar_odometry import LidarOdometry


def free_gauss_newton(tm, x, y, th, beams, lik, reach, iterations):
    """Gauss-Newton steps taken whether or not the score rises (the kernel keeps only those that do)."""
    n = beams.ranges.shape[0]
    for _ in range(iterations):
        q = np.zeros(10)
        kernels.normal_equations(tm, x, y, th, beams, lik, 0, n, q)
        sx, sy, st = kernels._gauss_newton_step(q, reach, reach)
        x, y, th = x + sx, y + sy, th + st
    return x, y, th, kernels.score_pose(tm, x, y, th, beams, lik)[0]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("recording")
    ap.add_argument("--scans", type=int, default=600)
    args = ap.parse_args()
    rec = read_recording(args.recording)
    h = rec.horizontal
    cfg = PipelineConfig()
    m = cfg.slam.matching
    lo = LidarOdometry(h.angles(), se2.from_matrix(h.T_base_sensor), h.range_max, cfg.slam.lidar_odometry, m, cfg.map,
                       h.match_beams(m.max_beams), cfg.slam.filter.tile_size)
    names = ["climb, 5 halvings (the default)", "climb, 1 halving + 4 Gauss-Newton (kept if higher)",
             "climb, 1 halving + 4 Gauss-Newton taken", "climb, 1 halving + 8 Gauss-Newton taken",
             "climb, 7 halvings"]
    rows, rough = [], []
    climb = lo._climb

    def both(beams, prev, reach, turn, start, lstep=None, astep=None, coarse=False):
        out = climb(beams, prev, reach, turn, start, lstep, astep, coarse)
        if coarse or lstep is not None:
            return out
        tm, lik = lo._tiles(), lo.lik
        one = kernels.hill_climb(tm, *start, beams, lik, m.linear_step, m.angular_step, 1, 0)
        ways = [kernels.hill_climb(tm, *start, beams, lik, m.linear_step, m.angular_step, 5, 0),
                kernels.hill_climb(tm, *start, beams, lik, m.linear_step, m.angular_step, 1, 4),
                free_gauss_newton(tm, *one[:3], beams, lik, 0.025, 4),
                free_gauss_newton(tm, *one[:3], beams, lik, 0.025, 8),
                kernels.hill_climb(tm, *start, beams, lik, m.linear_step, m.angular_step, 7, 0)]
        rows.append([(w[0] - ways[0][0], w[1] - ways[0][1], se2.wrap(w[2] - ways[0][2]), w[3]) for w in ways])
        if len(rough) < 60 and lo.scans_in[lo.active] > 20:
            x, y, th, _ = kernels.hill_climb(tm, *start, beams, lik, m.linear_step, m.angular_step, 9, 0)
            d = np.linspace(-2e-3, 2e-3, 201)
            s = np.array([kernels.score_pose(tm, x + e, y, th, beams, lik)[0] for e in d])
            c = np.polyfit(d, s, 2)
            rough.append(((s - np.polyval(c, d)).std(), np.abs(np.diff(s)).max(), -c[0] * 2e-3 ** 2))
        return out

    lo._climb = both  # type: ignore[method-assign]
    n = min(args.scans, len(h.timestamps))
    lo.run(h.timestamps[:n], h.ranges[:n])
    a = np.array(rows)
    print(f"{rec.name}: {len(a)} scans, {len(lo.idx)} evenly spaced beams matched a scan")
    for i, name in enumerate(names):
        d = a[:, i]
        print(f"  {name:52s} mean score {d[:, 3].mean():8.3f}; from the default: "
              f"{1000 * math.sqrt((d[:, 0] ** 2 + d[:, 1] ** 2).mean()):.2f} mm, "
              f"{math.degrees(math.sqrt((d[:, 2] ** 2).mean())):.4f} deg")
    r = np.array(rough)
    print(f"  the score along x, 2 mm either side of the peak ({len(r)} scans, medians): off a quadratic by "
          f"{np.median(r[:, 0]):.4f} (sd), largest jump {np.median(r[:, 1]):.4f}, the quadratic's fall over 2 mm "
          f"{np.median(r[:, 2]):.4f}")


if __name__ == "__main__":
    main()
