"""LiDAR odometry: the motion source of the particle filter when a recording has no wheel
odometry (the paper's rig has none). Each scan is matched against a local map made of the last
scans (two overlapping local maps, the older one matched against, as in Cartographer's local
SLAM), starting from a constant-velocity prediction; a correlative search takes over when the
hill climb does not find a good match."""

from __future__ import annotations

import math
from typing import Callable

import numpy as np

from ..config import MapConfig, SlamConfig
from .. import se2
from . import kernels
from .grid import GridSpec
from .rbpf import TileMaps

# a surface's direction at a hit: the chord to a neighbouring hit this far away (3 cm range
# noise tilts it by ~10 degrees), at most this many beams off
GRAZING_CHORD_M = 0.2
GRAZING_MAX_STEP = 12


def with_weak_direction_held(even: np.ndarray, direction: np.ndarray, min_ratio: float, extra: int) -> np.ndarray:
    """The evenly spaced beams `even` [ascending], and, where the surfaces they hit leave one
    direction of motion weak (the smaller eigenvalue of the sum of their normals' n n^T under
    `min_ratio` of the larger: a wall with a few posts, a corridor), up to `extra` more beams
    that hold it: those whose surface normal lies within 45 degrees of that direction
    (`min_ratio` 0: never). Beams with no usable `direction` are left out.

    Along a wall evenly spaced beams are nearly all on the wall, the few posts, the only hold
    along it, are lost to the subsampling, and the match slides (LiDAR odometry ran 1% long
    along a 60 m alley). Only the weak scans change, so a room's match stays as it was.
    `direction`: the surface's direction at each hit (radians, NaN: unusable)."""
    sel = even[np.isfinite(direction[even])]
    if min_ratio <= 0 or len(sel) < 3:
        return sel
    n = np.stack([-np.sin(direction[sel]), np.cos(direction[sel])], axis=1)
    w, v = np.linalg.eigh(n.T @ n)
    if w[0] >= min_ratio * w[1]:
        return sel
    rest = np.flatnonzero(np.isfinite(direction))
    rest = rest[~np.isin(rest, sel)]
    along = np.abs(-np.sin(direction[rest]) * v[0, 0] + np.cos(direction[rest]) * v[1, 0])
    hold = rest[along >= math.cos(math.pi / 4)]
    if len(hold) > extra:
        hold = hold[np.linspace(0, len(hold) - 1, extra).round().astype(np.int64)]
    return np.sort(np.concatenate([sel, hold]))


def lidar_odometry(timestamps: np.ndarray, ranges: np.ndarray, angles: np.ndarray, mount: np.ndarray,
                   range_max: float, cfg: SlamConfig, map_cfg: MapConfig,
                   progress: Callable[[float, str], None] | None = None, beams: np.ndarray | None = None,
                   restarts: list[int] | None = None) -> np.ndarray:
    """A base pose for every scan [N, 3], in the frame of the first. `beams`: those to match
    (ScanStream.match_beams; None: every beam, evenly subsampled). `restarts`, if given, gets the
    scans where the local maps started again (lo_restart_after).

    Guards against the failure of scan-to-local-map odometry, a runaway: a match that slides
    feeds the velocity that predicts the next one, and the local map, built at the wrong
    poses, agrees with it. So the motion per scan is capped by the rig's top speed
    (`lo_max_speed`), a match past the cap is searched again around the standstill pose, and
    only well-matched scans are added to the local map."""
    restarts = [] if restarts is None else restarts
    res = map_cfg.resolution
    spec = GridSpec(res, map_cfg.grid_size, cfg.filter_tile_size)
    maps = TileMaps(2, spec, slots=1024)
    max_free = min(map_cfg.max_free_range, range_max)
    cos_all, sin_all = np.cos(angles), np.sin(angles)
    idx = np.arange(0, len(angles), max(1, int(math.ceil(len(angles) / cfg.match_max_beams)))) \
        if beams is None else np.asarray(beams, np.int64)
    sig2_score = (cfg.score_sigma_cells * res) ** 2
    sig2_lik = 2 * cfg.likelihood_sigma ** 2
    null_lik = -cfg.null_distance ** 2 / sig2_lik
    N = ranges.shape[0]
    poses = np.zeros((N, 3))
    scans_in = [0, 0]  # scans integrated into each local map
    started = [True, False]
    active = 0  # the map matched against: the one with more scans
    last_integrated = np.zeros(3)
    velocity = np.zeros(3)  # per scan, in the previous pose's frame
    good_velocity = np.zeros(3)  # ... at the last well-matched scan
    lost = 0  # well-matched scans missed in a row
    min_rot = math.radians(cfg.lo_integrate_rotation_deg)
    min_sin_inc = math.sin(math.radians(cfg.match_min_incidence_deg))

    def integrate(k: int, pose: np.ndarray) -> None:
        nonlocal active
        sensor = se2.compose(pose, mount)
        c = spec.cell_of(sensor[None, :2])[0]
        reach = int(max_free / res) + 2
        maps.ensure_covers(c[0] - reach, c[1] - reach, c[0] + reach, c[1] + reach)
        maps.ensure_free(2 * 2048)
        live = 2 if started[1] else 1  # integrate into map 0, and into map 1 once it has started
        sensors = np.repeat(sensor[None], live, axis=0)
        maps.FREE, maps.nfree, _ = kernels.integrate_particles(
            maps.TAB, maps.t0, maps.C, maps.REF, maps.FREE, maps.nfree, 2048, maps.shift,
            res, maps.half, sensors, ranges[k], cos_all, sin_all, max_free)
        for m in range(live):
            scans_in[m] += 1
        if not started[1] and scans_in[0] >= cfg.lo_local_map_scans // 2:
            started[1] = True  # the two maps are staggered by half a map
        # the older map has seen enough: restart it; the other one becomes the one matched against
        if scans_in[active] >= cfg.lo_local_map_scans:
            maps.nfree = kernels.clear_table(maps.TAB, active, maps.REF, maps.FREE, maps.nfree)
            scans_in[active] = 0
            active = 1 - active

    first = next((i for i in range(N) if np.isfinite(ranges[i]).sum() >= 3), 0)
    integrate(first, poses[first])
    period = float(np.median(np.abs(np.diff(timestamps)))) if N > 1 else 0.1
    step = max(1, N // 100)
    for k in range(first + 1, N):
        prev = poses[k - 1]
        # logger clocks jitter (CARMEN's step back): no gap counts as shorter than the usual one
        dt = min(max(abs(float(timestamps[k] - timestamps[k - 1])), period), 1.0)
        reach = cfg.lo_max_speed * dt + 2 * res
        turn = math.radians(cfg.lo_max_turn_rate_deg) * dt + math.radians(1.0)
        if math.hypot(velocity[0], velocity[1]) > reach or abs(velocity[2]) > turn:
            velocity = np.zeros(3)
        pred = se2.compose(prev, velocity)
        # beams grazing their surface are left out: a wall seen at a grazing angle is hit at
        # points far apart, and matched against a map of earlier scans' hits such beams score
        # best where they repeat an earlier scan's beams, i.e. at the earlier pose: along a long
        # wall that pulls the match back and stalls the odometry
        sin_inc, direction = kernels.surface_at_hits(ranges[k], cos_all, sin_all, GRAZING_CHORD_M, GRAZING_MAX_STEP)
        direction[sin_inc < min_sin_inc] = np.nan
        use = with_weak_direction_held(idx, direction, cfg.lo_weak_direction_ratio, len(idx))
        r, cos_m, sin_m = ranges[k][use], cos_all[use], sin_all[use]
        r = np.where(r <= max_free, r, np.nan).astype(r.dtype)  # beyond the local map's hits: unmatchable
        valid = int(np.isfinite(r).sum())
        if valid < 3:
            poses[k] = pred
            continue
        sensor = se2.compose(pred, mount)
        T = maps.TAB[active]
        args = (T, maps.t0, maps.C, maps.shift, res, maps.half)
        lik = (cfg.occupied_threshold, 1, sig2_score, sig2_lik, null_lik)
        lik_coarse = (cfg.occupied_threshold, cfg.lo_coarse_kernel, (cfg.lo_coarse_kernel * res) ** 2, sig2_lik,
                      null_lik)

        def climb(start, lstep=cfg.match_linear_step, astep=cfg.match_angular_step, coarse=False):
            x, y, th = start
            if coarse:  # a wide window first: its basin reaches past a fast scan-to-scan motion
                x, y, th, _ = kernels.hill_climb(*args, x, y, th, r, cos_m, sin_m, *lik_coarse, 2 * lstep, astep,
                                                 cfg.match_iterations - 1)
            x, y, th, sc = kernels.hill_climb(*args, x, y, th, r, cos_m, sin_m, *lik,
                                              lstep, astep, cfg.match_iterations)
            _, _, mt = kernels.score_pose(*args, x, y, th, r, cos_m, sin_m, *lik)
            b = se2.compose(np.array([x, y, th]), se2.inverse(mount))
            d = se2.between(prev, b)
            plausible = math.hypot(d[0], d[1]) <= reach and abs(d[2]) <= turn
            return sc, mt, b, plausible

        def best_climb(start):
            """The fine climb, and the coarse-to-fine one: the better of the plausible two."""
            cands = [climb(start)]
            if cfg.lo_coarse_kernel > 1:
                cands.append(climb(start, coarse=True))
            ok = [c for c in cands if c[3]]
            return max(ok, key=lambda c: c[0]) if ok else cands[0]

        score, matched, base, plausible = best_climb(sensor)
        if not plausible:  # a runaway: start again from standing still
            score, matched, base, plausible = best_climb(se2.compose(prev, mount))
            if not plausible:  # no match to trust: keep moving as before
                score, matched, base = 0.0, 0, pred.copy()
        if matched < cfg.lo_good_match_fraction * valid:
            # a poor match: search a window around the prediction, no wider than the rig can
            # have moved; take its answer only if it is clearly better
            x, y, th, _ = kernels.correlative_search(*args, sensor[0], sensor[1], sensor[2], r, cos_m, sin_m, *lik,
                                                     min(cfg.lo_search_window, reach), 2 * res,
                                                     min(math.radians(cfg.lo_search_window_deg), turn),
                                                     math.radians(1.0))
            sc2, mt2, b2, ok2 = climb(np.array([x, y, th]), res, 0.02)
            if ok2 and sc2 > cfg.lo_search_gain * score:
                matched, base = mt2, b2
        good = matched >= cfg.min_matched_fraction * valid
        lost = 0 if good else lost + 1
        if lost > cfg.lo_restart_after:
            # the local map no longer describes what the laser sees (a door opened onto a hall,
            # a scan full of reflections): matched against it, every scan fails, none is added,
            # and the odometry drifts off for good. Start the local maps again here, at the
            # pose the last good velocity predicts, and from standing still: a velocity carried
            # over a restart, matched against one scan, can feed itself (a spin).
            base = se2.compose(prev, good_velocity)
            good_velocity = np.zeros(3)
            for m in range(2):
                maps.nfree = kernels.clear_table(maps.TAB, m, maps.REF, maps.FREE, maps.nfree)
            scans_in[:], started[:], active = [0, 0], [True, False], 0
            integrate(k, base)
            last_integrated, lost = base, 0
            restarts.append(k)
        poses[k] = base
        velocity = se2.between(prev, base) if restarts[-1:] != [k] else np.zeros(3)
        if good:
            good_velocity = velocity
        d = se2.between(last_integrated, base)
        if good and (math.hypot(d[0], d[1]) >= cfg.lo_integrate_translation or abs(d[2]) >= min_rot):
            integrate(k, base)
            last_integrated = base
        if progress and k % step == 0:
            progress(k / N, f"LiDAR odometry: scan {k}/{N}")
    return poses
