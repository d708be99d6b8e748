"""LiDAR odometry: the motion source of the particle filter when a recording has no wheel
odometry (the paper's rig has none). Each scan is matched against a local map made of the last
scans (two overlapping local maps, the older one matched against, as in Cartographer's local
SLAM), starting from a constant-velocity prediction; a correlative search takes over when the
hill climb does not find a good match."""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass, field
from typing import Callable

import numpy as np

from ..config import FilterConfig, LidarOdometryConfig, MapConfig, MatchConfig, SlamConfig
from .. import se2
from . import kernels
from .grid import GridSpec
from .rbpf import TileMaps, chord_sine, range_smoothing
from .uncertainty import scan_weak_direction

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


def moving_velocity(recent) -> np.ndarray | None:
    """The velocity per scan of the steps `recent` [(step, weight)], each weighed by how well its
    scan fixed the motion (one scan's step scatters by half of itself at 30 Hz); None where the
    rig stood still: a mean within two standard errors of zero. A held standstill would keep
    the odometry standing when the rig walks off into a stretch the scans barely fix, where the
    match, unheld, still follows it (walking-street's alley after a pause)."""
    steps = np.array([r[0] for r in recent])
    w = np.array([r[1] for r in recent])
    v = w @ steps / w.sum()
    se = math.sqrt(float((w ** 2) @ ((steps[:, :2] - v[:2]) ** 2).sum(1))) / w.sum()
    return v if math.hypot(v[0], v[1]) > 2 * se else None


def lidar_odometry(timestamps: np.ndarray, ranges: np.ndarray, angles: np.ndarray, mount: np.ndarray,
                   range_max: float, cfg: SlamConfig, map_cfg: MapConfig,
                   progress: Callable[[float, str], None] | None = None, beams: np.ndarray | None = None,
                   restarts: list[int] | None = None) -> np.ndarray:
    """A base pose for every scan [N, 3], in the frame of the first. `beams`: those to match
    (ScanStream.match_beams; None: every beam, evenly subsampled). `restarts`, if given, gets the
    scans where the local maps started again (lidar_odometry.restart_after)."""
    lo = LidarOdometry(angles, mount, range_max, cfg.lidar_odometry, cfg.matching, map_cfg, beams, cfg.filter.tile_size)
    poses = lo.run(timestamps, ranges, progress)
    if restarts is not None:
        restarts.extend(lo.restarts)
    return poses


class LidarOdometry:
    """Scan-to-local-map odometry over one scan stream.

    Guards against the failure of scan-to-local-map odometry, a runaway: a match that slides
    feeds the velocity that predicts the next one, and the local map, built at the wrong
    poses, agrees with it. So the motion per scan is capped by the rig's top speed
    (`lidar_odometry.max_speed`), a match past the cap is searched again around the standstill pose, and
    only well-matched scans are added to the local map."""

    def __init__(self, angles: np.ndarray, mount: np.ndarray, range_max: float, cfg: LidarOdometryConfig,
                 matching: MatchConfig, map_cfg: MapConfig, beams: np.ndarray | None = None,
                 tile_size: int | None = None):
        """`tile_size`: that of the tiles its two local maps are kept in (the filter's; None: its
        default)."""
        self.cfg, self.matching, self.mount = cfg, matching, mount
        self.res = res = map_cfg.resolution
        self.spec = GridSpec(res, map_cfg.grid_size, FilterConfig().tile_size if tile_size is None else tile_size)
        self.maps = TileMaps(2, self.spec, slots=1024)
        self.max_free = min(map_cfg.max_free_range, range_max)
        # Its local maps keep the hits beyond the free range too (lidar_odometry.max_hit_range): a
        # corridor's end wall 32 m ahead is what fixes how far along the rig walks, and a walk
        # that starts there, without it, stands still in the local map until the corridor ends.
        self.max_hit = max(self.max_free, range_max if cfg.max_hit_range is None else min(cfg.max_hit_range, range_max))
        self.chord_sin = chord_sine(matching)
        self.cos_all, self.sin_all = np.cos(angles), np.sin(angles)
        self.idx = np.arange(0, len(angles), max(1, int(math.ceil(len(angles) / matching.max_beams)))) \
            if beams is None else np.asarray(beams, np.int64)
        self.smooth_half, self.smooth_cot = range_smoothing(self.idx, matching)
        sig2_lik = 2 * matching.likelihood_sigma ** 2
        null_lik = -matching.null_distance ** 2 / sig2_lik
        self.lik = kernels.Likelihood(matching.occupied_threshold, 1, (matching.score_sigma_cells * res) ** 2, sig2_lik,
                                      null_lik)
        self.lik_coarse = kernels.Likelihood(matching.occupied_threshold, cfg.coarse_kernel,
                                             (cfg.coarse_kernel * res) ** 2, sig2_lik, null_lik)
        self.min_rot = math.radians(cfg.integrate_rotation_deg)
        self.min_sin_inc = math.sin(math.radians(cfg.min_incidence_deg))
        self.restarts: list[int] = []
        self.held = 0  # scans whose match kept the prediction along a direction the scan leaves unfixed
        self._reset_local_maps()

    def _reset_local_maps(self) -> None:
        self.scans_in = [0, 0]  # scans integrated into each local map
        self.started = [True, False]
        self.active = 0  # the map matched against: the one with more scans

    def _integrate(self, ranges: np.ndarray, pose: np.ndarray) -> None:
        maps, res = self.maps, self.res
        sensor = se2.compose(pose, self.mount)
        c = self.spec.cell_of(sensor[None, :2])[0]
        reach = int(self.max_hit / res) + 2
        maps.ensure_covers(c[0] - reach, c[1] - reach, c[0] + reach, c[1] + reach)
        maps.ensure_free(2 * 2048)
        live = 2 if self.started[1] else 1  # integrate into map 0, and into map 1 once it has started
        sensors = np.repeat(sensor[None], live, axis=0)
        maps.FREE, maps.nfree, _ = kernels.integrate_particles(
            maps.TAB, *maps.t0, maps.C, maps.REF, maps.FREE, maps.nfree, 2048, maps.shift,
            res, maps.half, sensors, ranges, self.cos_all, self.sin_all, self.max_free, self.max_hit, self.chord_sin)
        for m in range(live):
            self.scans_in[m] += 1
        if not self.started[1] and self.scans_in[0] >= self.cfg.local_map_scans // 2:
            self.started[1] = True  # the two maps are staggered by half a map
        # the older map has seen enough: restart it; the other one becomes the one matched against
        if self.scans_in[self.active] >= self.cfg.local_map_scans:
            maps.nfree = kernels.clear_table(maps.TAB, self.active, maps.REF, maps.FREE, maps.nfree)
            self.scans_in[self.active] = 0
            self.active = 1 - self.active

    def _tiles(self) -> kernels.TileMap:
        """The local map matched against."""
        maps = self.maps
        return kernels.TileMap(maps.TAB[self.active], *maps.t0, maps.C, maps.shift, self.res, maps.half)

    def _matchable(self, ranges: np.ndarray, reach: float) -> kernels.Beams:
        """The beams to match and their ranges, up to `reach`. Beams grazing their surface are
        left out: a wall seen at a grazing angle is hit at points far apart, and matched against a
        map of earlier scans' hits such beams score best where they repeat an earlier scan's beams,
        i.e. at the earlier pose: along a long wall that pulls the match back and stalls the odometry."""
        sin_inc, direction = kernels.surface_at_hits(ranges, self.cos_all, self.sin_all, GRAZING_CHORD_M,
                                                     GRAZING_MAX_STEP)
        direction[sin_inc < self.min_sin_inc] = np.nan
        use = with_weak_direction_held(self.idx, direction, self.cfg.weak_direction_ratio, len(self.idx))
        r = ranges[use] if self.smooth_half == 0 else kernels.smooth_ranges(
            kernels.as_ranges(ranges), self.cos_all, self.sin_all, use, self.smooth_half, self.smooth_cot)
        r = np.where(r <= reach, r, np.nan).astype(r.dtype)
        return kernels.Beams(r, self.cos_all[use], self.sin_all[use])

    def _climb(self, beams, prev, reach, turn, start, lstep=None, astep=None, coarse=False):
        """Hill climb from sensor pose `start`: (score, matched beams, base pose, plausible)."""
        matching = self.matching
        lstep = matching.linear_step if lstep is None else lstep
        astep = matching.angular_step if astep is None else astep
        tm = self._tiles()
        x, y, th = start
        halvings, polish = matching.climb(matching.iterations)
        if coarse:  # a wide window first: its basin reaches past a fast scan-to-scan motion
            x, y, th, _ = kernels.hill_climb_parallel(tm, x, y, th, beams, self.lik_coarse, 2 * lstep, astep,
                                                      max(halvings - 1, 0), 0)
        x, y, th, sc = kernels.hill_climb_parallel(tm, x, y, th, beams, self.lik, lstep, astep, halvings, polish)
        _, _, mt = kernels.score_pose(tm, x, y, th, beams, self.lik)
        b = se2.compose(np.array([x, y, th]), se2.inverse(self.mount))
        d = se2.between(prev, b)
        return sc, mt, b, math.hypot(d[0], d[1]) <= reach and abs(d[2]) <= turn

    def _best_climb(self, beams, prev, reach, turn, start):
        """The fine climb, and the coarse-to-fine one: the better of the plausible two."""
        cands = [self._climb(beams, prev, reach, turn, start)]
        if self.cfg.coarse_kernel > 1:
            cands.append(self._climb(beams, prev, reach, turn, start, coarse=True))
        ok = [c for c in cands if c[3]]
        return max(ok, key=lambda c: c[0]) if ok else cands[0]

    def _match(self, beams, prev, pred, reach, turn):
        """The scan's base pose and its matched beams, from the prediction `pred`."""
        cfg = self.cfg
        sensor = se2.compose(pred, self.mount)
        score, matched, base, plausible = self._best_climb(beams, prev, reach, turn, sensor)
        if not plausible:  # a runaway: start again from standing still
            score, matched, base, plausible = self._best_climb(beams, prev, reach, turn, se2.compose(prev, self.mount))
            if not plausible:  # no match to trust: keep moving as before
                score, matched, base = 0.0, 0, pred.copy()
        valid = int(np.isfinite(beams.ranges).sum())
        if matched < cfg.good_match_fraction * valid:
            # a poor match: search a window around the prediction, no wider than the rig can
            # have moved; take its answer only if it is clearly better
            x, y, th, _ = kernels.correlative_search(self._tiles(), sensor[0], sensor[1], sensor[2], beams, self.lik,
                                                     min(cfg.search_window, reach), 2 * self.res,
                                                     min(math.radians(cfg.search_window_deg), turn),
                                                     math.radians(1.0))
            sc2, mt2, b2, ok2 = self._climb(beams, prev, reach, turn, np.array([x, y, th]), self.res, 0.02)
            if ok2 and sc2 > cfg.search_gain * score:
                matched, base = mt2, b2
        return base, matched

    def _on_map(self, scan: np.ndarray, base: np.ndarray) -> np.ndarray:
        """The beams (of `idx`) that end on a surface of the local map at `base`: what the scan
        fixes is what it matched. A far wall that has just come into range is in the scan but not
        yet in the local map; counted, it made the scan look fixed along a corridor while the
        match there still followed the prediction, and a step that slid back fed the velocity."""
        idx = self.idx
        r = np.where(scan[idx] <= self.max_hit, scan[idx], np.nan).astype(scan.dtype)
        sensor = se2.compose(base, self.mount)
        on = kernels.beams_on_surfaces(self._tiles(), sensor[0], sensor[1], sensor[2],
                                       kernels.Beams(r, self.cos_all[idx], self.sin_all[idx]), self.lik)
        return idx[on]

    def _hold_weak_axis(self, base: np.ndarray, pred: np.ndarray, direction: np.ndarray) -> np.ndarray:
        """`base` with its translation along `direction` (sensor frame; the one the scan does not
        fix) taken from `pred`: there the match has nothing to go by but the local map's own
        scans, and slides back towards where they were taken (the odometry stalls in a plain
        corridor longer than the range)."""
        a = pred[2] + self.mount[2] + math.atan2(direction[1], direction[0])
        d = np.array([math.cos(a), math.sin(a)])
        out = base.copy()
        out[:2] -= float((base[:2] - pred[:2]) @ d) * d
        self.held += 1
        return out

    def _restart(self, k: int, ranges: np.ndarray, base: np.ndarray) -> None:
        """The local map no longer describes what the laser sees (a door opened onto a hall, a
        scan full of reflections): matched against it, every scan fails, none is added, and the
        odometry drifts off for good. Start the local maps again at `base`."""
        for m in range(2):
            self.maps.nfree = kernels.clear_table(self.maps.TAB, m, self.maps.REF, self.maps.FREE, self.maps.nfree)
        self._reset_local_maps()
        self._integrate(ranges, base)
        self.restarts.append(k)

    def run(self, timestamps: np.ndarray, ranges: np.ndarray,
            progress: Callable[[float, str], None] | None = None, live: Callable | None = None) -> np.ndarray:
        """A base pose for every scan. `live(tile maps, local map, path, scan, N, phase)` (path: a function
        giving the base poses so far), with each progress report: a look at the local map and the
        path so far."""
        ranges = kernels.as_ranges(ranges)
        N = ranges.shape[0]
        poses = np.zeros((N, 3))
        first = next((i for i in range(N) if np.isfinite(ranges[i]).sum() >= 3), 0)
        self._integrate(ranges[first], poses[first])
        period = float(np.median(np.abs(np.diff(timestamps)))) if N > 1 else 0.1
        track = _Track(deque(maxlen=max(1, round(self.cfg.velocity_window_s / period))))
        step = max(1, N // 100)
        for k in range(first + 1, N):
            # logger clocks jitter (CARMEN's step back): no gap counts as shorter than the usual one
            dt = min(max(abs(float(timestamps[k] - timestamps[k - 1])), period), 1.0)
            poses[k] = self._track_scan(k, ranges[k], poses[k - 1], dt, track)
            if k % step == 0:
                if progress:
                    progress(k / N, f"LiDAR odometry: scan {k}/{N}")
                if live:
                    live(self.maps, self.active, lambda: poses[: k + 1], k, N, "LiDAR odometry")
        return poses

    def _track_scan(self, k: int, scan: np.ndarray, prev: np.ndarray, dt: float, track: "_Track") -> np.ndarray:
        """The base pose of scan k, taken `dt` seconds after the pose `prev`: matched from the
        constant-velocity prediction, along a direction the scan leaves unfixed held to the
        recent steps' velocity."""
        cfg, matching = self.cfg, self.matching
        reach = cfg.max_speed * dt + 2 * self.res
        turn = math.radians(cfg.max_turn_rate_deg) * dt + math.radians(1.0)
        if math.hypot(track.velocity[0], track.velocity[1]) > reach or abs(track.velocity[2]) > turn:
            track.velocity = np.zeros(3)
        pred = se2.compose(prev, track.velocity)
        beams = self._matchable(scan, self.max_hit)
        valid = int(np.isfinite(beams.ranges).sum())
        if valid < 3:
            return pred
        base, matched = self._match(beams, prev, pred, reach, turn)
        w = scan_weak_direction(scan, self.cos_all, self.sin_all, self._on_map(scan, base), self.max_hit,
                                sparse=True) if cfg.weak_axis_from_prediction else None
        weak = w is not None and w.information < matching.weak_information
        if w is not None and weak and len(track.recent) >= cfg.hold_min_scans:
            v = moving_velocity(track.recent)
            if v is not None:
                base = self._hold_weak_axis(base, se2.compose(prev, v), w.direction)
        good = matched >= matching.min_matched_fraction * valid
        return self._step_taken(k, scan, prev, base, good, None if w is None or weak else w.information, track)

    def _step_taken(self, k: int, scan: np.ndarray, prev: np.ndarray, base: np.ndarray, good: bool,
                    information: float | None, track: "_Track") -> np.ndarray:
        """The step from `prev` to `base` carried over to the next scan (the velocity; the scan
        into the local map once it has moved far enough from the last one added), or, after too
        many poor matches in a row, the local maps started again. `information`: along the
        scan's weakest direction, None where it left one unfixed (or was not measured).
        Returns the scan's pose."""
        cfg = self.cfg
        track.lost = 0 if good else track.lost + 1
        if track.lost > cfg.restart_after:
            # from the pose the last good velocity predicts, and from standing still: a
            # velocity carried over a restart, matched against one scan, can feed itself
            base = se2.compose(prev, track.good_velocity)
            self._restart(k, scan, base)
            track.velocity, track.good_velocity, track.last_integrated, track.lost = np.zeros(3), np.zeros(3), base, 0
            track.recent.clear()
            return base
        track.velocity = se2.between(prev, base)
        if information is not None:
            track.recent.append((track.velocity, information))
        if good:
            track.good_velocity = track.velocity
            d = se2.between(track.last_integrated, base)
            if math.hypot(d[0], d[1]) >= cfg.integrate_translation or abs(d[2]) >= self.min_rot:
                self._integrate(scan, base)
                track.last_integrated = base
        return base


@dataclass
class _Track:
    """What LiDAR odometry carries from one scan to the next."""

    recent: deque  # the steps of the last scans that fixed every direction, with their information along the weakest
    velocity: np.ndarray = field(default_factory=lambda: np.zeros(3))  # per scan, in the previous pose's frame
    good_velocity: np.ndarray = field(default_factory=lambda: np.zeros(3))  # ... at the last well-matched scan
    lost: int = 0  # well-matched scans missed in a row
    last_integrated: np.ndarray = field(default_factory=lambda: np.zeros(3))  # the last scan put in the local map
