"""Occupancy counts in a global cell index space, stored as lazily allocated tiles.

The index space is N x N cells of `resolution` metres centred on the start pose (the map
origin): cell (i, j) covers x in [(i - N/2) r, (i - N/2 + 1) r) and likewise j for y. Cells are
grouped into n x n tiles; a tile exists only where a scan point or ray fell. Each cell counts
the scans whose beam ended in it (hits) and those whose beam passed through it (misses);
p(occupied) = hits / (hits + misses).
"""

from __future__ import annotations

from collections.abc import Iterator, Mapping
from dataclasses import dataclass, field

import numpy as np

from ..npz import pack_array, unpack_array


@dataclass
class GridSpec:
    resolution: float = 0.05
    grid_size: int = 65536  # N: 3.3 km across at 5 cm
    tile_size: int = 64  # n

    def cell_of(self, xy: np.ndarray) -> np.ndarray:
        """[K, 2] metres -> [K, 2] int64 global cell indices."""
        return np.floor(xy / self.resolution).astype(np.int64) + self.grid_size // 2

    def cell_centre(self, ij: np.ndarray) -> np.ndarray:
        return (np.asarray(ij, dtype=np.float64) - self.grid_size // 2 + 0.5) * self.resolution


@dataclass
class CountGrid:
    """Hit and miss counts, tile by tile: {(ti, tj): (hits[n, n], misses[n, n])}, uint32."""

    spec: GridSpec
    tiles: dict[tuple[int, int], tuple[np.ndarray, np.ndarray]] = field(default_factory=dict)

    def add_counts(self, linear: np.ndarray, counts: np.ndarray, which: int) -> None:
        """Add counts to cells given as linear indices i * N + j. which: 0 hits, 1 misses."""
        if linear.size == 0:
            return
        N, n = self.spec.grid_size, self.spec.tile_size
        i, j = np.divmod(linear, N)
        ti, tj = i // n, j // n
        tile_key = ti * (N // n + 1) + tj
        order = np.argsort(tile_key, kind="stable")
        tile_key, i, j, counts = tile_key[order], i[order], j[order], counts[order]
        starts = np.flatnonzero(np.r_[True, tile_key[1:] != tile_key[:-1]])
        ends = np.r_[starts[1:], tile_key.size]
        for s, e in zip(starts, ends):
            key = (int(i[s] // n), int(j[s] // n))
            tile = self.tiles.get(key)
            if tile is None:
                tile = (np.zeros((n, n), np.uint32), np.zeros((n, n), np.uint32))
                self.tiles[key] = tile
            np.add.at(tile[which], (i[s:e] % n, j[s:e] % n), counts[s:e].astype(np.uint32))

    def bounds(self) -> tuple[int, int, int, int] | None:
        """Inclusive cell bounds (i_min, j_min, i_max, j_max) of the cells with any count."""
        if not self.tiles:
            return None
        n = self.spec.tile_size
        lo_i = lo_j = np.iinfo(np.int64).max
        hi_i = hi_j = np.iinfo(np.int64).min
        for (ti, tj), (h, m) in self.tiles.items():
            ii, jj = np.nonzero((h + m) > 0)
            if ii.size:
                lo_i, hi_i = min(lo_i, ti * n + ii.min()), max(hi_i, ti * n + ii.max())
                lo_j, hi_j = min(lo_j, tj * n + jj.min()), max(hi_j, tj * n + jj.max())
        return int(lo_i), int(lo_j), int(hi_i), int(hi_j)

    def merge(self, other: "CountGrid") -> None:
        for key, (h, m) in other.tiles.items():
            mine = self.tiles.get(key)
            if mine is None:
                self.tiles[key] = (h.copy(), m.copy())
            else:
                mine[0][...] += h
                mine[1][...] += m

    def dense(self, bounds: tuple[int, int, int, int] | None = None) -> tuple[np.ndarray, np.ndarray, tuple]:
        """Dense hits, misses [I, J] (axis 0 along x) over `bounds` (default: all counts)."""
        b = bounds or self.bounds()
        if b is None:
            return np.zeros((0, 0), np.uint32), np.zeros((0, 0), np.uint32), (0, 0, -1, -1)
        i0, j0, i1, j1 = b
        n = self.spec.tile_size
        H = np.zeros((i1 - i0 + 1, j1 - j0 + 1), np.uint32)
        M = np.zeros_like(H)
        for (ti, tj), (h, m) in self.tiles.items():
            a0, b0 = ti * n, tj * n
            si0, sj0 = max(a0, i0), max(b0, j0)
            si1, sj1 = min(a0 + n - 1, i1), min(b0 + n - 1, j1)
            if si0 > si1 or sj0 > sj1:
                continue
            H[si0 - i0: si1 - i0 + 1, sj0 - j0: sj1 - j0 + 1] += h[si0 - a0: si1 - a0 + 1, sj0 - b0: sj1 - b0 + 1]
            M[si0 - i0: si1 - i0 + 1, sj0 - j0: sj1 - j0 + 1] += m[si0 - a0: si1 - a0 + 1, sj0 - b0: sj1 - b0 + 1]
        return H, M, b


class PackedTiles(Mapping):
    """A grid's tiles as the database keeps them (npz.pack_array of hits and of misses), each
    unpacked, read-only, when it is read."""

    def __init__(self, blobs: dict[tuple[int, int], tuple[bytes, bytes]]):
        self.blobs = blobs

    def __getitem__(self, key: tuple[int, int]) -> tuple[np.ndarray, np.ndarray]:
        h, m = (unpack_array(b) for b in self.blobs[key])
        h.flags.writeable = m.flags.writeable = False  # a change to a copy would be lost
        return h, m

    def __iter__(self) -> Iterator[tuple[int, int]]:
        return iter(self.blobs)

    def __len__(self) -> int:
        return len(self.blobs)


@dataclass
class PackedGrid(CountGrid):
    """A finished grid (a sub-map) kept compressed: an hour's district has 202 sub-maps, 641 MiB
    as counts and 33 MiB packed (by their sizes), so a survey's sub-maps are never all dense at once. Read-only
    (merge it into a CountGrid to add to it); its bounds are found once, when it is packed."""

    tiles: PackedTiles  # type: ignore[assignment]
    cell_bounds: tuple[int, int, int, int] | None = None

    @classmethod
    def of(cls, grid: CountGrid) -> "PackedGrid":
        blobs = {k: (pack_array(h), pack_array(m)) for k, (h, m) in sorted(grid.tiles.items())}
        return cls(grid.spec, PackedTiles(blobs), grid.bounds())

    def bounds(self) -> tuple[int, int, int, int] | None:
        return self.cell_bounds

    def add_counts(self, linear: np.ndarray, counts: np.ndarray, which: int) -> None:
        raise TypeError("a packed grid is read-only: merge it into a CountGrid to add counts")

    def merge(self, other: CountGrid) -> None:
        raise TypeError("a packed grid is read-only: merge it into a CountGrid to add counts")


def occupancy(hits: np.ndarray, misses: np.ndarray) -> np.ndarray:
    """p(occupied) per cell; NaN where the cell was never observed."""
    total = hits.astype(np.float64) + misses
    with np.errstate(invalid="ignore", divide="ignore"):
        p = hits / total
    p[total == 0] = np.nan
    return p


def scan_cells(spec: GridSpec, pose: np.ndarray, ranges: np.ndarray, angles: np.ndarray,
               max_free_range: float) -> tuple[np.ndarray, np.ndarray]:
    """Linear indices of the cells one scan hits and those its rays cross (each once per scan).

    pose: sensor pose (x, y, theta) in the map frame. Beams with no return (NaN) mark nothing:
    an absent return says nothing reliable about how far the space is free.
    """
    N = spec.grid_size
    ok = np.isfinite(ranges)
    r = ranges[ok].astype(np.float64)
    a = angles[ok] + pose[2]
    c, s = np.cos(a), np.sin(a)
    ends = np.stack([pose[0] + r * c, pose[1] + r * s], axis=1)
    hit = spec.cell_of(ends)
    hit_lin = np.unique(hit[:, 0] * N + hit[:, 1])
    # Sample each ray every half cell, up to the endpoint (exclusive) or max_free_range.
    step = spec.resolution * 0.5
    free_len = np.minimum(r, max_free_range)
    n_samples = np.maximum((free_len / step).astype(np.int64), 0)
    total = int(n_samples.sum())
    if total == 0:
        return hit_lin, np.zeros(0, np.int64)
    beam = np.repeat(np.arange(r.size), n_samples)
    offs = np.arange(total) - np.repeat(np.cumsum(n_samples) - n_samples, n_samples)
    d = offs * step
    pts = np.stack([pose[0] + d * c[beam], pose[1] + d * s[beam]], axis=1)
    free = spec.cell_of(pts)
    free_lin = np.unique(free[:, 0] * N + free[:, 1])
    free_lin = np.setdiff1d(free_lin, hit_lin, assume_unique=True)
    return hit_lin, free_lin


def integrate_scans(spec: GridSpec, poses: np.ndarray, ranges: np.ndarray, angles: np.ndarray,
                    max_free_range: float = 30.0, grid: CountGrid | None = None) -> CountGrid:
    """Add the scans (sensor poses [S, 3], ranges [S, B]) to a count grid (the counts of
    scan_cells, from a compiled kernel over a dense window around the scans)."""
    from . import kernels

    grid = grid or CountGrid(spec)
    poses = np.ascontiguousarray(np.asarray(poses, np.float64).reshape(-1, 3))  # one compiled layout
    if poses.shape[0] == 0:
        return grid
    ranges = np.asarray(ranges, np.float64).reshape(poses.shape[0], -1)
    ok = np.isfinite(ranges)
    reach = float(np.max(np.where(ok, ranges, 0.0), initial=0.0)) + 2 * spec.resolution
    lo = spec.cell_of(poses[:, :2].min(0)[None] - reach)[0]
    hi = spec.cell_of(poses[:, :2].max(0)[None] + reach)[0]
    n = spec.tile_size
    lo, hi = (lo // n) * n, (hi // n + 1) * n - 1  # whole tiles
    shape = (int(hi[0] - lo[0] + 1), int(hi[1] - lo[1] + 1))
    H = np.zeros(shape, np.uint32)
    M = np.zeros(shape, np.uint32)
    stamp_h = np.zeros(shape, np.int32)
    stamp_m = np.zeros(shape, np.int32)
    kernels.count_scans_dense(H, M, stamp_h, stamp_m, int(lo[0]), int(lo[1]), spec.grid_size // 2, spec.resolution,
                              poses, ranges, np.cos(angles), np.sin(angles), float(max_free_range), 1)
    T = (H + M).reshape(shape[0] // n, n, shape[1] // n, n).any(axis=(1, 3))
    new = CountGrid(spec, {(int(lo[0] // n + a), int(lo[1] // n + b)):
                           (H[a * n:(a + 1) * n, b * n:(b + 1) * n], M[a * n:(a + 1) * n, b * n:(b + 1) * n])
                           for a, b in zip(*np.nonzero(T))})
    grid.merge(new)
    return grid


def integrate_scans_reference(spec: GridSpec, poses: np.ndarray, ranges: np.ndarray, angles: np.ndarray,
                              max_free_range: float = 30.0, grid: CountGrid | None = None) -> CountGrid:
    """integrate_scans in plain numpy through scan_cells: the reference the kernel is tested against."""
    grid = grid or CountGrid(spec)
    hits, frees = [], []
    for p, r in zip(poses, ranges):
        h, f = scan_cells(spec, p, r, angles, max_free_range)
        hits.append(h)
        frees.append(f)
    for which, parts in ((0, hits), (1, frees)):
        if parts:
            cells, counts = np.unique(np.concatenate(parts), return_counts=True)
            grid.add_counts(cells, counts, which)
    return grid
