"""Rao-Blackwellized particle filter with the improved proposal (Grisetti, Stachniss, Burgard,
IEEE T-RO 2007), on copy-on-write tile maps (kernels.py).

One filter update, when the rig has moved or turned past the thresholds:
  1. predict every particle with the motion (odometry, or LiDAR odometry when there is none);
  2. scan-match every particle against its own map, starting at the prediction;
  3. around the match, fit a Gaussian to p(z | m, x) p(x | x', u) and sample the new pose from
     it; the weight grows by the normaliser eta (where matching fails, sample the motion model
     and weigh by the likelihood);
  4. resample (low variance) when N_eff falls below the threshold; children share the parent's
     tiles until they write to them;
  5. ray-cast the scan into every particle's map.
Scans between updates get poses from the odometry, with the correction interpolated between the
updates around them.
"""

from __future__ import annotations

import math
import mmap
import sys
import tempfile
from collections import deque
from dataclasses import dataclass
from typing import Callable

import numpy as np

from ..config import FilterConfig, MapConfig, MatchConfig, SlamConfig, UncertaintyConfig
from .. import se2
from . import kernels
from .grid import GridSpec, occupancy
from .uncertainty import scan_weak_direction


@dataclass
class FilterStats:
    updates: int = 0
    resamples: int = 0
    match_failures: int = 0
    rescued: int = 0
    checked_motion_chosen: int = 0
    check_too_fast: int = 0  # updates whose LiDAR-odometry check moved faster than the rig (filter.check_max_speed_ratio)
    weak_axis_held: int = 0  # updates that kept the motion source along the axis their scan left unfixed
    pool_slots: int = 0
    peak_slots_used: int = 0
    blocks_exhausted: int = 0
    tiles_to_disk: int = 0  # tiles moved out of memory (TileMaps.spill), counted each time
    tiles_from_disk: int = 0  # ... and read back where the rig came back to them
    peak_tiles_on_disk: int = 0


def _spread(xy: np.ndarray, w: np.ndarray) -> float:
    """The larger standard deviation (m) of points xy [P, 2] under weights w."""
    d = xy - w @ xy
    return float(math.sqrt(max(np.linalg.eigvalsh((w[:, None] * d).T @ d)[-1], 0.0)))


def _reserve_pool(slots: int, n: int) -> np.ndarray | None:
    """Address space for `slots` tiles (n x n cells, 4 float32 channels), mapped without
    reserving memory: a page counts only once a tile on it is written, so the pool grows by taking
    a longer view of it, not by copying it into a new array (which held both at once: the slam
    stage's peak memory). None where the system refuses (strict overcommit): the pool is then
    copied when it grows."""
    if sys.platform != "linux":
        return None
    noreserve = getattr(mmap, "MAP_NORESERVE", 0x4000)  # Linux's value; Python 3.11 does not name it
    try:
        mm = mmap.mmap(-1, slots * n * n * 16, flags=mmap.MAP_PRIVATE | mmap.MAP_ANONYMOUS | noreserve)
    except (OSError, ValueError, OverflowError, AttributeError):
        return None
    return np.frombuffer(mm, np.float32).reshape(slots, n, n, 4)


class TileStore:
    """Tiles moved out of memory: fixed-size records in an unlinked temporary file (the system
    removes it when the process ends), and the record numbers free for reuse."""

    def __init__(self, shape: tuple[int, ...]):
        self.shape = shape
        self.nbytes = int(np.prod(shape)) * 4
        self._file = tempfile.TemporaryFile(prefix="slamdesk-tiles-")
        self._free: list[int] = []
        self._end = 0
        self.held: set[int] = set()

    def put(self, tile: np.ndarray) -> int:
        rec = self._free.pop() if self._free else self._end
        if rec == self._end:
            self._end += 1
        self._file.seek(rec * self.nbytes)
        self._file.write(np.ascontiguousarray(tile, np.float32).tobytes())
        self.held.add(rec)
        return rec

    def get(self, rec: int) -> np.ndarray:
        self._file.seek(rec * self.nbytes)
        buf = self._file.read(self.nbytes)
        if len(buf) != self.nbytes:
            raise OSError(f"the filter's tile file {self._file.name} lost record {rec}")
        return np.frombuffer(buf, np.float32).reshape(self.shape)

    def drop(self, rec: int) -> None:
        self.held.remove(rec)
        self._free.append(rec)

    def keep_only(self, live: set[int]) -> None:
        """Forget every record but these."""
        for rec in self.held - live:
            self.drop(rec)


class TileMaps:
    """The particles' maps: a pool of tiles and one table per particle (see kernels.py).

    With `memory_slots`, the pool keeps at most about that many tiles in memory: beyond it, the
    tiles outside a box the caller keeps (every particle's reach) go to a TileStore, their table
    entries become -2 - record, and they come back (restore) before anything reads or writes
    there. Nothing is lost or approximated: only where a tile is kept changes. Without it (None),
    everything stays in memory, as the maps that are read anywhere (the loop matcher's) need."""

    # tiles the address space is reserved for (16 GiB for 32 x 32 tiles; virtual, see _reserve_pool)
    RESERVE_SLOTS = 1 << 20

    def __init__(self, particles: int, spec: GridSpec, table_tiles: int = 64, slots: int = 4096,
                 memory_slots: int | None = None):
        self.spec = spec
        n = spec.tile_size
        if n & (n - 1):
            raise ValueError(f"filter tile size must be a power of two, got {n}")
        self.n = n
        self.shift = n.bit_length() - 1
        self.half = spec.grid_size // 2
        # hits, misses, sum x, sum y (kernels.py); a slot is cleared when it is taken from FREE, so
        # the pool is never zeroed (on some machines first touching fresh memory is slow)
        self._reserved = _reserve_pool(self.RESERVE_SLOTS, n) if slots <= self.RESERVE_SLOTS else None
        self.C = self._reserved[:slots] if self._reserved is not None else np.empty((slots, n, n, 4), np.float32)
        self.REF = np.zeros(slots, np.int32)
        self.FREE = np.arange(slots - 1, -1, -1, dtype=np.int64)
        self.nfree = slots
        self.TAB = np.full((particles, table_tiles, table_tiles), -1, np.int32)
        t0 = self.half // n - table_tiles // 2
        self.t0 = (t0, t0)
        self.memory_slots = memory_slots
        self.store: TileStore | None = None
        # table positions where some particle's entry may be in the store (a superset: resampling
        # only copies entries between particles at the same position)
        self._stored = np.zeros((table_tiles, table_tiles), bool)

    @property
    def slots(self) -> int:
        return self.C.shape[0]

    @property
    def used(self) -> int:
        return self.slots - self.nfree

    def _table_box(self, box: tuple[int, int, int, int]) -> tuple[int, int, int, int]:
        """Tile box (ti_min, tj_min, ti_max, tj_max), inclusive, as table rows and columns
        [u0, u1) x [v0, v1], clipped to the tables."""
        U, V = self.TAB.shape[1:]
        u0, v0 = max(box[0] - self.t0[0], 0), max(box[1] - self.t0[1], 0)
        u1, v1 = min(box[2] - self.t0[0] + 1, U), min(box[3] - self.t0[1] + 1, V)
        return u0, v0, max(u1, u0), max(v1, v0)

    def restore(self, box: tuple[int, int, int, int]) -> int:
        """Read back every stored tile in the tile box (global tile indices, inclusive) into the
        pool. Returns how many."""
        if self.store is None:
            return 0
        u0, v0, u1, v1 = self._table_box(box)
        us, vs = np.nonzero(self._stored[u0:u1, v0:v1])
        back = 0
        for u, v in zip(us + u0, vs + v0):
            column = self.TAB[:, u, v]
            recs = np.unique(column[column <= -2])
            self.ensure_free(len(recs))
            for m in recs:
                self.nfree -= 1
                s = int(self.FREE[self.nfree])
                self.C[s] = self.store.get(-2 - int(m))
                self.store.drop(-2 - int(m))
                hit = column == m
                column[hit] = s  # a view of the tables
                self.REF[s] = int(hit.sum())
            self._stored[u, v] = False
            back += len(recs)
        return back

    def spill(self, keep: tuple[int, int, int, int]) -> int:
        """Move every tile in memory outside the tile box `keep` (global tile indices, inclusive)
        to the store, and forget the stored tiles that no table points at any more (their
        particles died in resampling). Returns how many were moved."""
        if self.store is None:
            self.store = TileStore(self.C.shape[1:])
        store, TAB = self.store, self.TAB
        u0, v0, u1, v1 = self._table_box(keep)
        T = TAB.shape[1]
        moved = 0
        live: set[int] = set()
        for a in range(0, T, 32):  # in bands of rows: the tables of a long survey are large
            rows = TAB[:, a: a + 32, :]
            outside = np.ones(rows.shape[1:], bool)
            if max(a, u0) < min(a + 32, u1):
                outside[max(a, u0) - a: min(a + 32, u1) - a, v0:v1] = False
            band = rows[:, outside]
            mem = band >= 0
            if mem.any():
                slots, where = np.unique(band[mem], return_inverse=True)
                markers = np.array([-2 - store.put(self.C[sl]) for sl in slots], np.int32)
                band[mem] = markers[where]
                rows[:, outside] = band
                self._stored[a: a + 32][outside] |= mem.any(axis=0)
                moved += len(slots)
            live.update((-2 - np.unique(rows[rows <= -2])).tolist())
        store.keep_only(live)
        self.FREE, self.nfree = kernels.recount(TAB, self.REF, self.slots)
        return moved

    def ensure_free(self, need: int) -> None:
        if self.nfree >= need:
            return
        old = self.slots
        new = max(2 * old, old + need - self.nfree)
        if self._reserved is not None and new <= self._reserved.shape[0]:
            self.C = self._reserved[:new]  # the same memory, a longer view: nothing copied
        else:
            self._reserved = None
            C = np.empty((new,) + self.C.shape[1:], self.C.dtype)
            C[:old] = self.C
            self.C = C
        ref = np.zeros(new, np.int32)
        ref[:old] = self.REF
        self.REF = ref
        free = np.empty(new, np.int64)
        free[: self.nfree] = self.FREE[: self.nfree]
        added = np.arange(new - 1, old - 1, -1, dtype=np.int64)
        free[self.nfree: self.nfree + added.size] = added
        self.FREE = free
        self.nfree += added.size

    def ensure_covers(self, i_min: int, j_min: int, i_max: int, j_max: int) -> None:
        """Grow the tables (keeping their tiles) until they cover the cell box: each axis on its
        own, doubled towards the side where it falls short (a survey down a long street: 30
        tables of 2,048 x 2,048 tiles, square, were 480 MiB for 1.2 km of it)."""
        n = self.n
        t0, size = list(self.t0), list(self.TAB.shape[1:])
        for a, (lo, hi) in enumerate(((i_min // n, i_max // n), (j_min // n, j_max // n))):
            while lo < t0[a] or hi >= t0[a] + size[a]:
                if lo < t0[a]:
                    t0[a] -= size[a]
                size[a] *= 2
        if tuple(t0) == self.t0 and tuple(size) == self.TAB.shape[1:]:
            return
        U, V = self.TAB.shape[1:]
        a, b = self.t0[0] - t0[0], self.t0[1] - t0[1]
        TAB = np.full((self.TAB.shape[0], size[0], size[1]), -1, np.int32)
        TAB[:, a: a + U, b: b + V] = self.TAB
        stored = np.zeros((size[0], size[1]), bool)
        stored[a: a + U, b: b + V] = self._stored
        self.TAB, self._stored, self.t0 = TAB, stored, (t0[0], t0[1])

    def replicate(self, src: int) -> None:
        """Every particle takes particle src's map (start of the filter)."""
        parents = np.full(self.TAB.shape[0], src, np.int64)
        self.TAB, self.nfree = kernels.adopt_tables(self.TAB, parents, self.REF, self.FREE, self.nfree)

    def coarse_map(self, p: int, max_px: int, occupied_threshold: float,
                   ) -> tuple[np.ndarray, tuple[int, int], int] | None:
        """Particle p's map, f cells to a pixel (f the least power of two that fits its larger
        side into max_px): per pixel 2 if a cell in it is occupied, else 1 if one was seen, else 0;
        axis 0 along x. Returns (image, the cell (i, j) of pixel (0, 0), f); None without tiles.
        Read a tile at a time (the stored ones from the file), never the whole map at full
        resolution: a look at an hour's map while it grows."""
        T = self.TAB[p]
        us, vs = np.nonzero((T >= 0) | (T <= -2))
        if not us.size:
            return None
        n = self.n
        span = (max(us.max() - us.min(), vs.max() - vs.min()) + 1) * n
        f = 1
        while span > f * max_px:
            f *= 2
        per = max(n // f, 1)  # pixels across a tile
        group = max(f // n, 1)  # tiles across a pixel
        u0, v0 = int(us.min()), int(vs.min())
        img = np.zeros((((us.max() - u0) // group + 1) * per, ((vs.max() - v0) // group + 1) * per), np.uint8)
        for u, v in zip(us, vs):
            sl = int(T[u, v])
            tile = self.C[sl] if sl >= 0 else self.store.get(-2 - sl)  # type: ignore[union-attr]
            p_occ = occupancy(tile[:, :, 0], tile[:, :, 1])  # the map export's rule
            code = np.where(np.isnan(p_occ), 0, np.where(p_occ >= occupied_threshold, 2, 1)).astype(np.uint8)
            code = code.reshape(per, n // per, per, n // per).max(axis=(1, 3))
            a, b = (u - u0) // group * per, (v - v0) // group * per
            np.maximum(img[a: a + per, b: b + per], code, out=img[a: a + per, b: b + per])
        return img, ((self.t0[0] + u0) * n, (self.t0[1] + v0) * n), f

    def count_grid(self, p: int):
        """Particle p's map as a CountGrid (hits, misses) in the global index space."""
        from .grid import CountGrid

        g = CountGrid(self.spec)
        T = self.TAB[p]
        for u, v in zip(*np.nonzero((T >= 0) | (T <= -2))):
            s = int(T[u, v])
            tile = self.C[s] if s >= 0 else self.store.get(-2 - s)  # type: ignore[union-attr]
            g.tiles[(self.t0[0] + int(u), self.t0[1] + int(v))] = (tile[:, :, 0].astype(np.uint32),
                                                                   tile[:, :, 1].astype(np.uint32))
        return g


def motion_sigmas(d: np.ndarray, cfg: FilterConfig) -> tuple[float, float, float]:
    """GMapping's odometry noise in the frame of the previous pose (srr, srt, str, stt), plus a floor."""
    dx, dy, dth = abs(d[0]), abs(d[1]), abs(d[2])
    sxy = 0.3 * cfg.srr
    sx = cfg.srr * dx + cfg.str_ * dth + sxy * dy + cfg.motion_floor_xy
    sy = cfg.srr * dy + cfg.str_ * dth + sxy * dx + cfg.motion_floor_xy
    sth = cfg.stt * dth + cfg.srt * math.hypot(dx, dy) + math.radians(cfg.motion_floor_theta_deg)
    return sx, sy, sth


class ParticleFilter:
    def __init__(self, cfg: FilterConfig, matching: MatchConfig, map_cfg: MapConfig, angles: np.ndarray,
                 mount: np.ndarray, range_max: float, seed: int = 0, beams: np.ndarray | None = None,
                 wheels: bool = False, all_in_memory: bool = False, spread_window_m: float | None = None):
        """`beams`: the beams to match (ScanStream.match_beams); None: every beam, evenly
        subsampled to matching.max_beams. `wheels`: the motion is wheel odometry.
        `all_in_memory`: keep every tile in memory (maps read anywhere: ScanMatcher's), not only
        cfg.memory_mib. `spread_window_m`: the particles' spread is that of their motion over
        this much of the walk (slam.uncertainty's; None: its default)."""
        self.cfg, self.matching = cfg, matching
        self.spread_window_m = UncertaintyConfig().spread_window_m if spread_window_m is None else spread_window_m
        self.res = map_cfg.resolution
        self.max_free = min(map_cfg.max_free_range, range_max)
        self.spec = GridSpec(map_cfg.resolution, map_cfg.grid_size, cfg.tile_size)
        self.P = cfg.particles
        tile_bytes = cfg.tile_size ** 2 * 16
        budget = None if all_in_memory else max(int(cfg.memory_mib * 2 ** 20 / tile_bytes), 1)
        self.maps = TileMaps(self.P, self.spec, memory_slots=budget)
        self._spill_at = 0  # the pool's size that the next spill waits for (past the budget)
        self.rng = np.random.default_rng(seed)
        self.mount = np.asarray(mount, np.float64)
        self.angles = angles
        self.cos_all, self.sin_all = np.cos(angles), np.sin(angles)
        if beams is None:
            beams = np.arange(0, len(angles), max(1, int(math.ceil(len(angles) / matching.max_beams))))
        self.match_idx = np.asarray(beams, np.int64)
        self.cos_m, self.sin_m = self.cos_all[self.match_idx], self.sin_all[self.match_idx]
        self.smooth_half, self.smooth_cot = range_smoothing(self.match_idx, matching)
        self.X = np.zeros((self.P, 3))
        self.logw = np.zeros(self.P)
        # each update's (scan, particles, their parents, whose match was checked)
        self.history: list[tuple[int, np.ndarray, np.ndarray, np.ndarray]] = []
        # each update's scan, the fraction of particles whose match failed, and the particles'
        # spread (m, the larger standard deviation of their weighted motion over the last
        # uncertainty.spread_window_m): where the map is unsure
        self.doubts: list[tuple[int, float, float]] = []
        # the particles at the recent updates, in the order of the current ones (remapped at
        # every resampling), with the trajectory walked then: a spread that arose in a corridor
        # and that nothing can resolve later does not make every scan after it doubtful
        self._walked = 0.0
        self._recent: deque[tuple[float, np.ndarray]] = deque()
        self.stats = FilterStats()
        self.wheels = wheels
        self.kernel = 1
        r = self.res
        self.sig2_score = (matching.score_sigma_cells * r) ** 2
        self.sig2_lik = matching.likelihood_sigma ** 2 * 2.0
        self.null_lik = -matching.null_distance ** 2 / self.sig2_lik
        self.gain = 1.0 / (cfg.observation_gain * self.P)

    def match_ranges(self, ranges: np.ndarray) -> np.ndarray:
        """A scan's ranges [beams] at the matched beams, smoothed along their surfaces
        (matching.smooth_ranges) and matchable."""
        ranges = kernels.as_ranges(ranges)
        r = ranges[self.match_idx] if self.smooth_half == 0 else kernels.smooth_ranges(
            ranges, self.cos_all, self.sin_all, self.match_idx, self.smooth_half, self.smooth_cot)
        return self.matchable(r)

    def matchable(self, r: np.ndarray) -> np.ndarray:
        """The ranges to match: those beyond the range the maps hold hits to are no return (they
        cannot find a wall, and a hall of 50 m returns would count as failed matches)."""
        return np.where(r <= self.max_free, r, np.nan).astype(r.dtype)

    # -- map writing --------------------------------------------------------------------------
    def _reach(self, *poses: np.ndarray, margin_tiles: int = 0) -> tuple[int, int, int, int]:
        """The tile box that matches and rays from these base poses [P, 3] may read or write:
        max_free around every sensor, the rescue window, and two tiles for a climb's steps and the
        proposal's draw (plus margin_tiles)."""
        xy = np.concatenate([se2.compose(X, self.mount)[:, :2] for X in poses])
        m = self.max_free + self.cfg.rescue_window_m + (2 + margin_tiles) * self.maps.n * self.res
        lo = (np.floor((xy.min(axis=0) - m) / self.res).astype(np.int64) + self.maps.half) >> self.maps.shift
        hi = (np.floor((xy.max(axis=0) + m) / self.res).astype(np.int64) + self.maps.half) >> self.maps.shift
        return int(lo[0]), int(lo[1]), int(hi[0]), int(hi[1])

    def _bring_back(self, *poses: np.ndarray) -> None:
        """Every tile that these poses may touch in memory (TileMaps.restore)."""
        if self.maps.store is not None:
            self.stats.tiles_from_disk += self.maps.restore(self._reach(*poses))

    def _keep_within_memory(self) -> None:
        """Past the memory budget, the tiles out of every particle's reach (with two tiles more,
        so that a step back does not fetch them at once) go to disk. Where the particles' reach
        alone is over the budget, the next try waits until the pool has grown by half again."""
        maps = self.maps
        if maps.memory_slots is None or maps.used <= maps.memory_slots or maps.used <= self._spill_at:
            return
        self.stats.tiles_to_disk += maps.spill(self._reach(self.X, margin_tiles=2))
        self._spill_at = int(1.5 * maps.used)
        assert maps.store is not None
        self.stats.peak_tiles_on_disk = max(self.stats.peak_tiles_on_disk, len(maps.store.held))

    def _integrate(self, ranges: np.ndarray) -> None:
        maps = self.maps
        self._bring_back(self.X)
        sensor = se2.compose(self.X, self.mount)
        # The tiles this scan touches (at particle 0's pose), to reserve slots for the parallel
        # writers: the rays sampled every half tile, not every half cell (that costs more than the
        # ray casting itself); a tile clipped between two samples is covered by the factor 2.
        i_min, j_min, i_max, j_max, tiles = kernels.scan_tile_box(
            sensor[0, 0], sensor[0, 1], sensor[0, 2], ranges, self.angles, self.max_free, maps.n * self.res / 2,
            self.res, maps.half, maps.n)
        spread = int(np.ceil(np.abs(sensor[:, :2] - sensor[0, :2]).max() / self.res)) + 2
        maps.ensure_covers(i_min - spread, j_min - spread, i_max + spread, j_max + spread)
        block = 2 * tiles + 16  # every touched tile may be copied, and poses differ a little
        maps.ensure_free(self.P * block)
        maps.FREE, maps.nfree, exhausted = kernels.integrate_particles(
            maps.TAB, *maps.t0, maps.C, maps.REF, maps.FREE, maps.nfree, block, maps.shift,
            self.res, maps.half, sensor, ranges, self.cos_all, self.sin_all, self.max_free, self.max_free,
            2.0 if self.wheels and not self.cfg.chords_with_wheels else chord_sine(self.matching))
        if exhausted:
            self.stats.blocks_exhausted += 1
        self.stats.peak_slots_used = max(self.stats.peak_slots_used, maps.used)
        self.stats.pool_slots = maps.slots
        self._keep_within_memory()

    # -- the filter -------------------------------------------------------------------------
    def start(self, scan_index: int, ranges: np.ndarray) -> None:
        ranges = kernels.as_ranges(ranges)
        self.X[:] = 0.0
        self.maps.ensure_free(1)
        # integrate once into particle 0, then share its tiles with every particle
        P = self.P
        self.P = 1
        X = self.X
        self.X = X[:1]
        self._integrate(ranges)
        self.P, self.X = P, X
        self.maps.replicate(0)
        self.history.append((scan_index, self.X.copy(), np.arange(self.P), np.zeros(self.P, bool)))
        self._walked = 0.0
        self._recent = deque([(0.0, self.X.copy())])

    def _match(self, pred: np.ndarray, r_m: np.ndarray, which: np.ndarray | None = None):
        """Hill-climb the particles `which` (all: None) from their predictions pred."""
        matching, maps = self.matching, self.maps
        tables = maps.TAB if which is None else maps.TAB[which]
        return kernels.match_particles(self.tile_map(tables), pred, self.beam_set(r_m), self.mount, self.likelihood(),
                                       matching.linear_step, matching.angular_step, *matching.climb(matching.iterations))

    def tile_map(self, tables: np.ndarray) -> kernels.TileMap:
        maps = self.maps
        return kernels.TileMap(tables, *maps.t0, maps.C, maps.shift, self.res, maps.half)

    def beam_set(self, r_m: np.ndarray) -> kernels.Beams:
        return kernels.Beams(kernels.as_ranges(r_m), self.cos_m, self.sin_m)

    def likelihood(self, kernel: int | None = None) -> kernels.Likelihood:
        """The matching likelihood; with `kernel`, a coarser window of that many cells."""
        if kernel is None:
            return kernels.Likelihood(self.matching.occupied_threshold, self.kernel, self.sig2_score, self.sig2_lik,
                                      self.null_lik)
        return kernels.Likelihood(self.matching.occupied_threshold, kernel, (kernel * self.res) ** 2, self.sig2_lik,
                                  self.null_lik)

    def _differ(self, u: np.ndarray, v: np.ndarray) -> bool:
        """Would a climb from u and one from v start in different basins?"""
        d = se2.between(u, v)
        return bool(math.hypot(d[0], d[1]) > self.matching.linear_step or abs(d[2]) > self.matching.angular_step)

    def update(self, scan_index: int, ranges: np.ndarray, u: np.ndarray, u_check: np.ndarray | None = None,
               weak: np.ndarray | None = None) -> None:
        """One filter step with the motion u since the last update; u_check, a second source's
        motion over the same scans (LiDAR odometry beside wheel odometry): where the two differ,
        every particle is matched from both predictions and its own map picks the better score.
        Wheel odometry that loses its sign when reversing, slips or lags the laser is overruled
        by the scans, and LiDAR odometry that slid where the scans say little is overruled by
        the wheels.

        `weak`: the direction (sensor frame) that this scan leaves unfixed. Along it the scan
        cannot say where the rig is, and a match there slides towards where the map's scans
        were taken (docs/slam.md): u_check and every particle's match keep the prediction's
        component along it (the wheels, or LiDAR odometry, which holds the walk's velocity
        there), the scan corrects the rest."""
        cfg, matching = self.cfg, self.matching
        maps = self.maps
        ranges = kernels.as_ranges(ranges)
        if weak is not None:
            self.stats.weak_axis_held += 1
            if u_check is not None:
                a = u[2] + self.mount[2] + math.atan2(weak[1], weak[0])  # into u's frame
                u_check = hold_weak_axis(u_check, u, np.array([math.cos(a), math.sin(a)]))
        U = np.repeat(np.asarray(u, np.float64)[None], self.P, axis=0)  # each particle's motion
        pred = se2.compose(self.X, U)
        self._bring_back(self.X, pred, *(() if u_check is None else (se2.compose(self.X, u_check),)))
        r_m = self.match_ranges(ranges)
        valid = int(np.isfinite(r_m).sum())
        matched_pose, score, matched = self._match(pred, r_m)
        checked = np.zeros(self.P, bool)
        if u_check is not None and self._differ(u, u_check):
            pred2 = se2.compose(self.X, u_check)
            pose2, score2, matched2 = self._match(pred2, r_m)
            checked = (score2 > score) & (matched2 >= matching.min_matched_fraction * valid)
            U[checked], pred[checked] = u_check, pred2[checked]
            matched_pose[checked], matched[checked] = pose2[checked], matched2[checked]
            self.stats.checked_motion_chosen += int(checked.sum())
        sig = np.array([motion_sigmas(U[p], cfg) for p in range(self.P)]) if checked.any() else \
            np.repeat(np.array(motion_sigmas(u, cfg))[None], self.P, axis=0)
        sx, sy, sth = sig[:, 0], sig[:, 1], sig[:, 2]
        failed = matched < matching.min_matched_fraction * max(valid, 1)
        if valid > 0 and failed.any() and cfg.rescue_window_m > 0:
            pred, matched_pose, matched = self._rescue(pred, matched_pose, matched, failed, r_m, valid)
        if weak is not None:
            a = matched_pose[:, 2] + self.mount[2] + math.atan2(weak[1], weak[0])  # each match's map frame
            d = np.stack([np.cos(a), np.sin(a)], axis=1)
            along = np.einsum("pi,pi->p", matched_pose[:, :2] - pred[:, :2], d)
            matched_pose = matched_pose.copy()
            matched_pose[:, :2] -= along[:, None] * d
        # motion prior in the world frame: the local sigmas rotated by each particle's heading
        c, s_ = np.cos(self.X[:, 2]), np.sin(self.X[:, 2])
        var_x = (c * sx) ** 2 + (s_ * sy) ** 2
        var_y = (s_ * sx) ** 2 + (c * sy) ** 2
        prior_ivar = np.stack([1 / var_x, 1 / var_y, np.full(self.P, 1 / (sth * sth))], axis=1)
        mu, cov, log_eta = kernels.propose_particles(
            self.tile_map(maps.TAB), matched_pose, pred, prior_ivar, self.beam_set(r_m), self.likelihood(),
            cfg.proposal_step_xy, math.radians(cfg.proposal_step_theta_deg), self.mount)
        newX = np.empty_like(self.X)
        noise_sd = np.stack([sx, sy, sth], axis=1)
        draw = cfg.proposal_spread_wheels if self.wheels else 1.0
        n_failed = 0
        for p in range(self.P):
            if valid > 0 and matched[p] >= matching.min_matched_fraction * valid:
                L = np.linalg.cholesky(cov[p] + np.diag([1e-8, 1e-8, 1e-10]))
                newX[p] = mu[p] + draw * (L @ self.rng.standard_normal(3))
                self.logw[p] += self.gain * log_eta[p]
            else:  # the match failed: sample the motion model, weigh by the likelihood there
                self.stats.match_failures += 1
                n_failed += 1
                noise = self.rng.standard_normal(3) * noise_sd[p]
                newX[p] = se2.compose(self.X[p], U[p] + noise)
                sensor = se2.compose(newX[p], self.mount)
                _, ll, _ = kernels.score_pose(self.tile_map(maps.TAB[p]), sensor[0], sensor[1], sensor[2],
                                              self.beam_set(r_m), self.likelihood())
                self.logw[p] += self.gain * ll
        newX[:, 2] = se2.wrap(newX[:, 2])
        self.X = newX
        parents = np.arange(self.P)
        w = self._normalised()
        self._walked += float(math.hypot(u[0], u[1]))
        recent = self._recent
        while len(recent) > 1 and self._walked - recent[1][0] >= self.spread_window_m:
            recent.popleft()
        moved = se2.between(recent[0][1], self.X)  # each particle's motion since then
        self.doubts.append((scan_index, n_failed / self.P, _spread(moved[:, :2], w)))
        if 1.0 / np.sum(w * w) < cfg.resample_threshold * self.P:
            parents = self._low_variance(w)
            maps.TAB, maps.nfree = kernels.adopt_tables(maps.TAB, parents, maps.REF, maps.FREE, maps.nfree)
            self.X = self.X[parents]
            self.logw[:] = 0.0
            self.stats.resamples += 1
            self._recent = recent = deque((t, X[parents]) for t, X in recent)
        recent.append((self._walked, self.X.copy()))
        self._integrate(ranges)
        self.history.append((scan_index, self.X.copy(), parents, checked[parents]))
        self.stats.updates += 1

    def _rescue(self, pred, matched_pose, matched, failed, r_m, valid):
        """Where the motion put the scan outside the hill climb's reach (wheel odometry that slipped
        or lags the laser), search a wide window, coarse to fine, around the prediction of the best
        failed particle, and start every failed particle's climb again from its prediction moved by
        the correction found. A particle whose new match holds takes the corrected prediction as its
        motion prior: the odometry was wrong there, not the scan."""
        cfg, matching, maps = self.cfg, self.matching, self.maps
        bad = np.flatnonzero(failed)
        p0 = bad[np.argmax(self.logw[bad])]
        sensor = se2.compose(pred[p0], self.mount)
        tm, beams, k = self.tile_map(maps.TAB[p0]), self.beam_set(r_m), cfg.rescue_kernel
        x, y, th, _ = kernels.correlative_search(tm, sensor[0], sensor[1], sensor[2], beams, self.likelihood(k),
                                                 cfg.rescue_window_m, k * self.res,
                                                 math.radians(cfg.rescue_window_deg), math.radians(1.0))
        x, y, th, _ = kernels.hill_climb(tm, x, y, th, beams, self.likelihood(), matching.linear_step,
                                         matching.angular_step, *matching.climb(matching.iterations))
        found = se2.compose(np.array([x, y, th]), se2.inverse(self.mount))
        delta = se2.between(pred[p0], found)
        moved = se2.compose(pred[bad], delta)
        m_pose, _, m_count = self._match(moved, r_m, bad)
        held = m_count >= matching.min_matched_fraction * valid
        pred, matched_pose, matched = pred.copy(), matched_pose.copy(), matched.copy()
        pred[bad[held]] = moved[held]
        matched_pose[bad[held]] = m_pose[held]
        matched[bad[held]] = m_count[held]
        self.stats.rescued += int(held.sum())
        return pred, matched_pose, matched

    def _normalised(self) -> np.ndarray:
        lw = self.logw - self.logw.max()
        w = np.exp(lw)
        return w / w.sum()

    def _low_variance(self, w: np.ndarray) -> np.ndarray:
        P = self.P
        positions = (self.rng.random() + np.arange(P)) / P
        return np.minimum(np.searchsorted(np.cumsum(w), positions), P - 1)

    def best(self) -> int:
        return int(np.argmax(self.logw))

    def trajectory(self, p: int | None = None) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(scan indices [U], base poses [U, 3], whether the motion into each came from the
        checking source [U]) of particle p's ancestry at every update."""
        p = self.best() if p is None else p
        idx, poses, checked = [], [], []
        for k, X, parents, chk in reversed(self.history):
            idx.append(k)
            poses.append(X[p])
            checked.append(chk[p])
            p = int(parents[p])
        return np.array(idx[::-1]), np.array(poses[::-1]), np.array(checked[::-1])


def poses_for_all_scans(update_idx: np.ndarray, update_poses: np.ndarray, odo: np.ndarray) -> np.ndarray:
    """A pose for every scan: odometry between updates, with the correction (pose ⊕ odo^-1)
    interpolated between the updates on either side."""
    N = odo.shape[0]
    corr = se2.compose(update_poses, se2.inverse(odo[update_idx]))
    k = np.arange(N)
    th = np.unwrap(corr[:, 2])
    c = np.empty((N, 3))
    c[:, 0] = np.interp(k, update_idx, corr[:, 0])
    c[:, 1] = np.interp(k, update_idx, corr[:, 1])
    c[:, 2] = np.interp(k, update_idx, th)
    out = se2.compose(c, odo)
    out[update_idx] = update_poses
    return out


def fused_motion(odo: np.ndarray, check: np.ndarray, update_idx: np.ndarray, from_check: np.ndarray) -> np.ndarray:
    """One motion stream [N, 3]: between two updates, the increments of the source the filter
    took into the later one (update_idx [U], from_check [U]); before the first and after the
    last update, odo's."""
    inc = se2.between(odo[:-1], odo[1:])
    inc_check = se2.between(check[:-1], check[1:])
    take = np.zeros(len(odo) - 1, bool)
    for a, b, c in zip(update_idx[:-1], update_idx[1:], from_check[1:]):
        take[a:b] = c
    inc[take] = inc_check[take]
    out = np.empty_like(odo)
    out[0] = odo[0]
    for k in range(1, len(odo)):
        out[k] = se2.compose(out[k - 1], inc[k - 1])
    return out


def range_smoothing(idx: np.ndarray, matching: MatchConfig) -> tuple[int, float]:
    """kernels.smooth_ranges' `half` and `cot_min` for the matched beams `idx`: half the beams
    the subsampling skips between two of them (0: not smoothed, as where every beam is
    matched), and the cotangent of the maps' chord angle (matching.chord_min_incidence_deg)."""
    half = int(np.median(np.diff(idx))) // 2 if matching.smooth_ranges and len(idx) > 1 else 0
    return half, 1.0 / math.tan(math.radians(min(max(matching.chord_min_incidence_deg, 0.5), 90.0)))


def chord_sine(matching: MatchConfig) -> float:
    """The kernels' `chord_sin` for the maps matched against (matching.chord_min_incidence_deg;
    2: no chords)."""
    deg = matching.chord_min_incidence_deg
    return 2.0 if deg >= 90 else math.sin(math.radians(deg))


def wheels_top_step(wheels: np.ndarray, window: int = 10) -> float:
    """The wheels' top speed, in metres a scan: their largest translation over `window`
    consecutive scans [N, 3], divided by it (a scan's own step would be noisy)."""
    if len(wheels) <= window:
        return 0.0
    return float(np.max(np.hypot(*(wheels[window:, :2] - wheels[:-window, :2]).T))) / window


def check_too_fast(u: np.ndarray, u_check: np.ndarray, top_step: float, scans: int, ratio: float) -> bool:
    """Did the check `u_check` move more than `ratio` times the wheels' motion `u` or their top
    speed over the same `scans` (wheels_top_step), whichever is more? Wheels that lose their
    sign, slip or lag move no faster than the rig does, so their check stays within it; a
    LiDAR odometry that slid along a wall does not (tuning world 2: 53 cm in two scans, where
    the wheels' top is 8 cm a scan)."""
    if ratio <= 0 or top_step <= 0:
        return False
    return math.hypot(u_check[0], u_check[1]) > ratio * max(top_step * scans, math.hypot(u[0], u[1]))


def hold_weak_axis(u_check: np.ndarray, u: np.ndarray, direction: np.ndarray) -> np.ndarray:
    """u_check with its translation along `direction` (a unit vector in the motions' frame)
    taken from u: where the scan does not fix the position along a direction, neither does
    LiDAR odometry, whose match there slides towards where its local map's scans were taken
    (docs/slam.md); the wheels measured that component."""
    out = np.array(u_check, np.float64)
    along = float((out[:2] - u[:2]) @ direction)
    out[:2] -= along * direction
    return out


def run_filter(ranges: np.ndarray, angles: np.ndarray, mount: np.ndarray, range_max: float, odo: np.ndarray,
               cfg: SlamConfig, map_cfg: MapConfig, seed: int = 0,
               progress: Callable[[float, str], None] | None = None,
               check: np.ndarray | None = None, beams: np.ndarray | None = None,
               wheels: bool = False,
               live: Callable | None = None) -> tuple[np.ndarray, ParticleFilter]:
    """Run the filter over a recording. `odo` [N, 3] is the motion source (odometry or LiDAR
    odometry) at every scan; `check` [N, 3], optional, a second one (LiDAR odometry beside wheel
    odometry) tried wherever the two differ (ParticleFilter.update). `wheels`: odo is wheel
    odometry. Along the directions a scan leaves unfixed odo holds (filter.weak_axis_from_odometry).
    `live(tile maps, particle, path, scan, N, phase)` (path: a function giving the base poses so
    far), with each progress report: a look at the best particle's map and path so far.
    Returns (pose for every scan [N, 3], the filter)."""
    pf = ParticleFilter(cfg.filter, cfg.matching, map_cfg, angles, mount, range_max, seed, beams, wheels,
                        spread_window_m=cfg.uncertainty.spread_window_m)
    N = ranges.shape[0]
    first = next((i for i in range(N) if np.isfinite(ranges[i]).sum() >= 3), 0)
    pf.start(first, ranges[first])
    last = first
    min_rot = math.radians(cfg.filter.update_min_rotation_deg)
    step = max(1, N // 200)
    top_step = wheels_top_step(odo) if check is not None and wheels and cfg.filter.check_max_speed_ratio > 0 else 0.0
    for k in range(first + 1, N):
        u = se2.between(odo[last], odo[k])
        if math.hypot(u[0], u[1]) >= cfg.filter.update_min_translation or abs(u[2]) >= min_rot:
            if np.isfinite(ranges[k]).sum() >= 3:
                weak = None
                if cfg.filter.weak_axis_from_odometry:
                    w = scan_weak_direction(ranges[k], pf.cos_all, pf.sin_all, pf.match_idx, pf.max_free)
                    if w is not None and w.information < cfg.matching.weak_information:
                        weak = w.direction
                u_check = None if check is None else se2.between(check[last], check[k])
                if u_check is not None and check_too_fast(u, u_check, top_step, k - last,
                                                          cfg.filter.check_max_speed_ratio):
                    pf.stats.check_too_fast += 1
                    u_check = None
                pf.update(k, ranges[k], u, u_check, weak)
                last = k
        if k % step == 0:
            if progress:
                progress(k / N, f"scan {k}/{N}, {pf.stats.updates} updates, {pf.stats.resamples} resamples")
            if live:
                live(pf.maps, pf.best(), lambda: pf.trajectory()[1], k, N, "particle filter")
    idx, poses, from_check = pf.trajectory()
    if check is not None:
        odo = fused_motion(odo, check, idx, from_check)
    if idx[-1] != N - 1 or idx[0] != 0:
        # extend: the last update's correction holds to the end, the first's back to the start
        ext_idx = np.concatenate([[0] if idx[0] != 0 else [], idx, [N - 1] if idx[-1] != N - 1 else []]).astype(int)
        corr_first = se2.compose(poses[0], se2.inverse(odo[idx[0]]))
        corr_last = se2.compose(poses[-1], se2.inverse(odo[idx[-1]]))
        ext = [poses]
        if idx[0] != 0:
            ext.insert(0, se2.compose(corr_first, odo[0])[None])
        if idx[-1] != N - 1:
            ext.append(se2.compose(corr_last, odo[N - 1])[None])
        idx, poses = ext_idx, np.concatenate(ext)
    return poses_for_all_scans(idx, poses, odo), pf
