"""What LiDAR odometry's hill climbs spend their scores on: the scores per climb at each step size
(counted by a Python copy of `kernels.hill_climb` that calls the same scoring kernel), and how
often the coarse-to-fine climb beats the fine one, and by how much.

    .venv/bin/python bench/climb_scores.py RECORDING [--scans N]

With --scans (default 600) only the first N scans: the copy of the climb is slow."""

from __future__ import annotations

import argparse
import collections
import math

import numpy as np

from slamdesk.config import PipelineConfig
from slamdesk.recording import read_recording
from slamdesk import se2
from slamdesk.slam import kernels
from slamdesk.slam import lidar_odometry as lo_module

COUNT: collections.Counter = collections.Counter()


class Kernels:
    """The kernels module as LiDAR odometry sees it, with its climb counted."""

    def __getattr__(self, name):
        return counting_climb if name == "hill_climb_parallel" else getattr(kernels, name)


def counting_climb(tm, x0, y0, th0, beams, lik, lstep, astep, iterations, polish):
    """kernels.hill_climb, step for step, counting the scores at each step size; the coarse
    window's climbs (the first half of the coarse-to-fine one) are run, not counted."""
    if lik.kernel != 1:
        return kernels.hill_climb_parallel(tm, x0, y0, th0, beams, lik, lstep, astep, iterations, polish)
    bx, by, bth = x0, y0, th0
    best = kernels.score_pose(tm, bx, by, bth, beams, lik)[0]
    ld, ad, level, evals, back = lstep, astep, 0, 1, -1
    COUNT["climbs"] += 1
    while level <= iterations and evals < 400:
        cbest, taken = best, -1
        for mv in range(6):
            evals += 1
            if mv == back:
                continue
            t = kernels._move.py_func(bx, by, bth, mv, ld, ad)
            sc = kernels.score_pose(tm, *t, beams, lik)[0]
            COUNT[("scores", level)] += 1
            if sc > cbest:
                cbest, taken = sc, mv
        if taken >= 0:
            best = cbest
            bx, by, bth = kernels._move.py_func(bx, by, bth, taken, ld, ad)
            back = taken ^ 1
            COUNT[("moves", level)] += 1
        else:
            ld, ad, level, back = ld * 0.5, ad * 0.5, level + 1, -1
    if polish > 0:  # the Gauss-Newton steps that finish the climb (slam.matching.gauss_newton): not counted
        bx, by, bth, best = kernels.gauss_newton_polish(tm, bx, by, bth, best, beams, lik, 2 * ld, 2 * ad, polish)
    return bx, by, bth, best


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("recording")
    ap.add_argument("--scans", type=int, default=600)
    args = ap.parse_args()
    rec = read_recording(args.recording)
    cfg = PipelineConfig()
    h = rec.horizontal
    wins: list[tuple[bool, float]] = []  # per scan: the fine match was good, the coarse one's gain in m

    class Counted(lo_module.LidarOdometry):
        def _best_climb(self, beams, prev, reach, turn, start):
            fine = self._climb(beams, prev, reach, turn, start)
            coarse = self._climb(beams, prev, reach, turn, start, coarse=True)
            ok = [c for c in (fine, coarse) if c[3]]
            best = max(ok, key=lambda c: c[0]) if ok else fine
            if best is coarse:
                valid = int(np.isfinite(beams.ranges).sum())
                d = se2.between(fine[2], coarse[2])
                wins.append((bool(fine[3] and fine[1] >= self.cfg.lidar_odometry.good_match_fraction * valid),
                             math.hypot(d[0], d[1])))
            COUNT["scans"] += 1
            return best

    lo_module.kernels = Kernels()
    try:
        odo = Counted(h.angles(), se2.from_matrix(h.T_base_sensor), h.range_max, cfg.slam, cfg.map,
                      h.match_beams(cfg.slam.matching.max_beams))
        n = min(args.scans, h.num_scans)
        odo.run(h.timestamps[:n], h.ranges[:n])
    finally:
        lo_module.kernels = kernels
    climbs = COUNT["climbs"]
    total = sum(v for k, v in COUNT.items() if isinstance(k, tuple) and k[0] == "scores")
    print(f"{rec.name}, first {n} scans: {climbs} climbs with the fine window, {total / climbs:.1f} scores a climb")
    step, turn = cfg.slam.matching.linear_step, math.degrees(cfg.slam.matching.angular_step)
    for level in range(cfg.slam.matching.iterations + 1):
        f = 0.5 ** level
        print(f"  step {100 * step * f:.2f} cm / {turn * f:.2f} deg: "
              f"{COUNT[('scores', level)] / climbs:.1f} scores, {COUNT[('moves', level)] / climbs:.2f} moves a climb")
    good = np.array([g for g, _ in wins], bool)
    gain = np.array([d for _, d in wins])
    print(f"  the coarse-to-fine climb won at {len(wins)} of {COUNT['scans']} scans; where the fine match was "
          f"good: {int(good.sum())}, of them {int((gain[good] > 0.05).sum())} by more than 5 cm, median "
          f"{100 * float(np.median(gain[good])) if good.any() else 0.0:.2f} cm")


if __name__ == "__main__":
    main()
