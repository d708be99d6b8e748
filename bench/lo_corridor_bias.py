"""Why LiDAR odometry stands still in a corridor longer than the range: the scan-to-map match's
pull back along the corridor, measured with a local map integrated at the *true* poses.

    .venv/bin/python bench/lo_corridor_bias.py [--kernel K] [--symmetric] [--no-extra-beams] [--chords DEG]

A simulated 100 m corridor (2.4 m wide, three 15 cm door recesses in its first 20 m, 3 cm range
noise) walked at 1 m/s. At 11 scans between 13 and 33 m: the local map is the scans of the 3 s
before (every 0.1 m, as LiDAR odometry integrates; --symmetric: 1.5 s before and after), the
scan's beams chosen as LiDAR odometry chooses them (even ones past the grazing test, plus those
`with_weak_direction_held` adds; --no-extra-beams: the even ones only), and the hill climb starts
from the true pose. Prints the mean and spread of where the climb ends along the corridor: an
unbiased match ends near 0, LiDAR odometry's stall is a mean below it."""

from __future__ import annotations

import argparse
import math

import numpy as np

from slamdesk.config import PipelineConfig
from slamdesk.recording.simulator.sim import simulate
from slamdesk.recording.simulator.world import LidarModel, Rig, RigPath, Wall, World
from slamdesk import se2
from slamdesk.slam import kernels
from slamdesk.slam.grid import GridSpec
from slamdesk.slam.lidar_odometry import GRAZING_CHORD_M, GRAZING_MAX_STEP, with_weak_direction_held
from slamdesk.slam.rbpf import TileMaps


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--kernel", type=int, default=1, help="cells each side of the scoring window")
    ap.add_argument("--symmetric", action="store_true", help="the local map from scans before and after")
    ap.add_argument("--ahead", action="store_true", help="the local map from the scans after it only")
    ap.add_argument("--no-extra-beams", action="store_true", help="without the beams that hold a weak direction")
    ap.add_argument("--seen-only", type=float, default=0.0, metavar="M",
                    help="match only the beams that find a surface at the start pose and at it moved by M either "
                         "way in x and y (the same beams at every pose the climb tries)")
    ap.add_argument("--no-turn", action="store_true", help="the climb keeps the true heading")
    ap.add_argument("--noise", type=float, default=0.03, help="m: the laser's range noise")
    ap.add_argument("--every", type=int, default=60, help="scans between the scans tried")
    ap.add_argument("--chords", type=float, default=90.0, metavar="DEG",
                    help="the local map joins neighbouring hits along their chord where it meets the beams at more "
                         "than DEG degrees (matching.chord_min_incidence_deg; default 90: hits alone)")
    a = ap.parse_args()
    L = 100.0
    lower = [(0.0, 0.0)]
    for x in (6.0, 12.0, 18.0):
        lower += [(x, 0.0), (x, -0.15), (x + 1.0, -0.15), (x + 1.0, 0.0)]
    lower += [(L, 0.0)]
    world = World(name="corridor", walls=[Wall(points=lower), Wall(points=[(L, 0), (L, 2.4)]),
                                          Wall(points=[(L, 2.4), (0, 2.4)]), Wall(points=[(0, 2.4), (0, 0)])],
                  path=RigPath(waypoints=[(5, 1.2), (40, 1.2)], speed=1.0), rig=Rig(horizontal=LidarModel(range_noise=a.noise), vertical=None, camera=None))
    rec = simulate(world, seed=0)
    h = rec.horizontal
    cfg = PipelineConfig()
    sc, res = cfg.slam, cfg.map.resolution
    mount = se2.from_matrix(h.T_base_sensor)
    gt = rec.ground_truth.poses
    ca, sa = np.cos(h.angles()), np.sin(h.angles())
    spec = GridSpec(res, cfg.map.grid_size, sc.filter.tile_size)
    even = np.asarray(h.match_beams(sc.matching.max_beams))
    sig2_score = (a.kernel * res) ** 2 if a.kernel > 1 else (sc.matching.score_sigma_cells * res) ** 2
    sig2_lik = 2 * sc.matching.likelihood_sigma ** 2
    lik = kernels.Likelihood(sc.matching.occupied_threshold, a.kernel, sig2_score, sig2_lik, -sc.matching.null_distance ** 2 / sig2_lik)
    ends = []
    for K in range(240, 900, a.every):
        maps = TileMaps(1, spec, slots=1024)
        last = None
        for k in (range(K - 45, K + 45) if a.symmetric else range(K + 1, K + 91) if a.ahead else range(K - 90, K)):
            if k == K or (last is not None and math.hypot(*(gt[k][:2] - gt[last][:2])) < sc.lidar_odometry.integrate_translation):
                continue
            s = se2.compose(gt[k], mount)
            c = spec.cell_of(s[None, :2])[0]
            reach = int(30 / res) + 2
            maps.ensure_covers(c[0] - reach, c[1] - reach, c[0] + reach, c[1] + reach)
            maps.ensure_free(4096)
            maps.FREE, maps.nfree, _ = kernels.integrate_particles(
                maps.TAB, *maps.t0, maps.C, maps.REF, maps.FREE, maps.nfree, 2048, maps.shift, res, maps.half, s[None],
                h.ranges[k], ca, sa, 30.0, 30.0,
                2.0 if a.chords >= 90 else math.sin(math.radians(a.chords)))
            last = k
        r = h.ranges[K]
        sin_inc, direction = kernels.surface_at_hits(r, ca, sa, GRAZING_CHORD_M, GRAZING_MAX_STEP)
        direction[sin_inc < math.sin(math.radians(sc.lidar_odometry.min_incidence_deg))] = np.nan
        use = with_weak_direction_held(even, direction, 0.0 if a.no_extra_beams else sc.lidar_odometry.weak_direction_ratio,
                                       len(even))
        rr = np.where(r[use] <= 30, r[use], np.nan)
        s0 = se2.compose(gt[K], mount)
        if a.seen_only > 0:
            T = kernels.TileMap(maps.TAB[0], *maps.t0, maps.C, maps.shift, res, maps.half)
            m = a.seen_only
            for i in np.flatnonzero(np.isfinite(rr)):
                one = kernels.Beams(rr[i:i + 1], ca[use][i:i + 1], sa[use][i:i + 1])
                if not all(kernels.score_pose(T, s0[0] + dx, s0[1] + dy, s0[2], one, lik)[2]
                           for dx, dy in ((0, 0), (m, 0), (-m, 0), (0, m), (0, -m))):
                    rr[i] = np.nan
        tm = kernels.TileMap(maps.TAB[0], *maps.t0, maps.C, maps.shift, res, maps.half)
        x, _, _, _ = kernels.hill_climb(tm, *s0, kernels.Beams(rr, ca[use], sa[use]), lik, sc.matching.linear_step,
                                        0.0 if a.no_turn else sc.matching.angular_step, *sc.matching.climb(sc.matching.iterations))
        ends.append(x - s0[0])
    ends = np.array(ends)
    print(f"range noise {100 * a.noise:.0f} cm, kernel {a.kernel}, map {'before and after' if a.symmetric else 'after' if a.ahead else 'before'}, "
          f"{'even beams only' if a.no_extra_beams else 'even beams and the weak-direction ones'}: the climb from the "
          f"true pose ends {100 * ends.mean():+.1f} +- {100 * ends.std():.1f} cm along the corridor ({len(ends)} scans; "
          f"the mean's standard error {100 * ends.std() / np.sqrt(len(ends)):.1f} cm)")


if __name__ == "__main__":
    main()
