"""Why Gauss-Newton finishes a scan match worse than the hill climb: LiDAR odometry over a
recording (the defaults, unchanged), and at each scan's fine climb, from the same start on the
same local map, the other ways to finish it
then how rough the score is around the climb's peak.

    .venv/bin/python bench/gauss_newton_vs_climb.py RECORDING [--scans 600]

Prints, per way of finishing, the mean score and the RMS offset from the default climb (five
halvings)
and along x within 2 mm of a finer climb's peak (0.02 mm steps) how far the score
is off a quadratic, its largest jump, and the quadratic's own rise over those 2 mm."""

from __future__ import annotations

import argparse
import math

import numpy as np
from numba import njit

from slamdesk import se2
from slamdesk.config import PipelineConfig
from slamdesk.recording import read_recording
from slamdesk.slam import kernels
from slamdesk.slam.kernels import SURFACE_SIGMA_CELLS, _surface_near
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


@njit(cache=False)
def gauss_newton_fixed_surfaces(tm, x, y, th, beams, lik, outer, inner):
    """Gauss-Newton with each beam's surface found once and held while `inner` steps solve
    against it (point-to-line / point-to-point ICP), found again `outer` times."""
    T, ti0, tj0, C, shift, res, half = tm
    ranges, cosa, sina = beams
    occ_thr, kernel, sigma2_score, _, _ = lik
    mask = (1 << shift) - 1
    inv_res = 1.0 / res
    inv_w2 = 1.0 / (2.0 * (SURFACE_SIGMA_CELLS * res) ** 2)
    n = ranges.shape[0]
    cx = np.empty(n)
    cy = np.empty(n)
    nx = np.empty(n)
    ny = np.empty(n)
    kd = np.zeros(n, np.int64)
    w = np.empty(n)
    for _ in range(outer):
        c = math.cos(th)
        s = math.sin(th)
        lti = -1
        ltj = -1
        lsl = -1
        for k in range(n):
            r = ranges[k]
            kd[k] = 0
            if not (r == r):
                continue
            hx = x + r * (c * cosa[k] - s * sina[k])
            hy = y + r * (s * cosa[k] + c * sina[k])
            best, ex, ey, ux, uy, kind, lti, ltj, lsl = _surface_near(
                T, ti0, tj0, C, shift, mask, res, inv_res, half, inv_w2, hx, hy, occ_thr, kernel, lti, ltj, lsl)
            if best > 1e29:
                continue
            kd[k] = kind
            cx[k] = hx - ex
            cy[k] = hy - ey
            w[k] = math.exp(-best / sigma2_score)
            if kind == 2:
                nn = 1.0 / math.sqrt(ux * ux + uy * uy)
                nx[k] = uy * nn
                ny[k] = -ux * nn
        for _ in range(inner):
            c = math.cos(th)
            s = math.sin(th)
            q = np.zeros(10)
            for k in range(n):
                if kd[k] == 0:
                    continue
                r = ranges[k]
                dx = r * (c * cosa[k] - s * sina[k])
                dy = r * (s * cosa[k] + c * sina[k])
                ex = x + dx - cx[k]
                ey = y + dy - cy[k]
                wk = w[k]
                if kd[k] == 2:
                    rr = ex * nx[k] + ey * ny[k]
                    j0 = nx[k]
                    j1 = ny[k]
                    j2 = -dy * nx[k] + dx * ny[k]
                    q[0] += wk * j0 * j0
                    q[1] += wk * j0 * j1
                    q[2] += wk * j0 * j2
                    q[3] += wk * j1 * j1
                    q[4] += wk * j1 * j2
                    q[5] += wk * j2 * j2
                    q[6] += wk * j0 * rr
                    q[7] += wk * j1 * rr
                    q[8] += wk * j2 * rr
                else:
                    q[0] += wk
                    q[2] += wk * -dy
                    q[3] += wk
                    q[4] += wk * dx
                    q[5] += wk * (dx * dx + dy * dy)
                    q[6] += wk * ex
                    q[7] += wk * ey
                    q[8] += wk * (-dy * ex + dx * ey)
            st = kernels._gauss_newton_step(q, 1.0, 1.0)
            x += st[0]
            y += st[1]
            th += st[2]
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
             "climb, 7 halvings", "climb, 1 halving + surfaces found 2 times, held for 2 steps",
             "climb, 1 halving + surfaces found 5 times"]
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
                kernels.hill_climb(tm, *start, beams, lik, m.linear_step, m.angular_step, 7, 0),
                gauss_newton_fixed_surfaces(tm, *one[:3], beams, lik, 2, 2),
                gauss_newton_fixed_surfaces(tm, *one[:3], beams, lik, 5, 1)]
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
        print(f"  {name:60s} mean score {d[:, 3].mean():8.3f}; from the default: "
              f"{1000 * math.sqrt((d[:, 0] ** 2 + d[:, 1] ** 2).mean()):.2f} mm, "
              f"{math.degrees(math.sqrt((d[:, 2] ** 2).mean())):.4f} deg")
    r = np.array(rough)
    print(f"  the score along x, 2 mm either side of the peak ({len(r)} scans, medians): off a quadratic by "
          f"{np.median(r[:, 0]):.4f} (sd), largest jump {np.median(r[:, 1]):.4f}, the quadratic's fall over 2 mm "
          f"{np.median(r[:, 2]):.4f}")


if __name__ == "__main__":
    main()
