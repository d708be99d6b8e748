"""The 2D map in the ROS map_server format: a PGM image and its YAML description."""

from __future__ import annotations

from collections import defaultdict
from collections.abc import Iterator
from pathlib import Path

import numpy as np

from ..slam.grid import CountGrid, GridSpec, occupancy

FREE, OCCUPIED, UNKNOWN = 254, 0, 205


def occupancy_image(grid: CountGrid, occupied_threshold: float = 0.25,
                    bounds: tuple[int, int, int, int] | None = None) -> tuple[np.ndarray, tuple[float, float]]:
    """Trinary image (occupied 0, free 254, never observed 205; row 0 at the top = largest y)
    and the world (x, y) of its lower-left corner. A cell is occupied when
    p = hits / (hits + misses) reaches the threshold (GMapping's 0.25: a wall cell is also
    crossed by grazing beams and by the small pose errors of other passes). `bounds`: the
    inclusive cells (i_min, j_min, i_max, j_max) to draw, by default those with any count."""
    H, M, (i0, j0, _, _) = grid.dense(bounds)
    p = occupancy(H, M)
    img = np.full(p.shape, UNKNOWN, np.uint8)
    seen = np.isfinite(p)
    img[seen] = FREE
    img[seen & (p >= occupied_threshold)] = OCCUPIED
    img = np.flipud(img.T)  # axis 0 along x -> image columns; y up
    origin = grid.spec.cell_centre(np.array([i0, j0])) - grid.spec.resolution / 2
    return img, (float(origin[0]), float(origin[1]))


def write_pgm_yaml(pgm_path: Path, grid: CountGrid, occupied_threshold: float = 0.25) -> None:
    """map.pgm + map.yaml. The image is trinary, so map_server's own thresholds (0.65 / 0.196)
    read it back exactly: 0 occupied, 254 free, 205 unknown."""
    pgm_path = Path(pgm_path)
    img, origin = occupancy_image(grid, occupied_threshold)
    h, w = img.shape
    with open(pgm_path, "wb") as f:
        f.write(f"P5\n{w} {h}\n255\n".encode())
        f.write(img.tobytes())
    _write_yaml(pgm_path, grid.spec.resolution, origin)


def occupancy_bands(grids: list[CountGrid], spec: GridSpec, occupied_threshold: float = 0.25
                    ) -> tuple[tuple[int, int], tuple[float, float], Iterator[np.ndarray]]:
    """occupancy_image of the grids' sum (submaps.fuse) in the index space of `spec`, made a row of
    tiles at a time from the top: ((width, height), the lower-left corner, the image's bands).
    The whole map is never dense as counts (an hour's district at 5 cm is 36 million cells: by
    their size ~1.3 GiB as counts and probabilities), and a packed grid's tiles are unpacked
    only for the band they lie in."""
    boxes = [b for b in (g.bounds() for g in grids) if b is not None]
    if not boxes:
        img, origin = occupancy_image(CountGrid(spec), occupied_threshold)
        return (img.shape[1], img.shape[0]), origin, iter([img])
    i0, j0 = min(b[0] for b in boxes), min(b[1] for b in boxes)
    i1, j1 = max(b[2] for b in boxes), max(b[3] for b in boxes)
    n = spec.tile_size
    rows: dict[int, list] = defaultdict(list)  # tile row -> (grid, tile key) of every grid's tiles
    for g in grids:
        for key in g.tiles:
            rows[key[1]].append((g, key))

    def bands() -> Iterator[np.ndarray]:
        for tj in range(j1 // n, j0 // n - 1, -1):  # the image's top is the largest y
            b0, b1 = max(tj * n, j0), min(tj * n + n - 1, j1)
            band = CountGrid(spec)
            for g, key in rows.get(tj, ()):
                band.merge(CountGrid(spec, {key: g.tiles[key]}))
            yield occupancy_image(band, occupied_threshold, (i0, b0, i1, b1))[0]

    corner = spec.cell_centre(np.array([i0, j0])) - spec.resolution / 2
    return (i1 - i0 + 1, j1 - j0 + 1), (float(corner[0]), float(corner[1])), bands()


def occupancy_image_of(grids: list[CountGrid], spec: GridSpec, occupied_threshold: float = 0.25
                       ) -> tuple[np.ndarray, tuple[float, float]]:
    """occupancy_image(fuse(grids, spec)), the same pixels, with only the image whole (a byte a cell)."""
    _, origin, bands = occupancy_bands(grids, spec, occupied_threshold)
    return np.concatenate(list(bands), axis=0), origin


def write_pgm_yaml_of(pgm_path: Path, grids: list[CountGrid], spec: GridSpec, occupied_threshold: float = 0.25) -> None:
    """write_pgm_yaml of the grids' sum, the same bytes, written a band at a time (occupancy_bands)."""
    pgm_path = Path(pgm_path)
    (w, h), origin, bands = occupancy_bands(grids, spec, occupied_threshold)
    with open(pgm_path, "wb") as f:
        f.write(f"P5\n{w} {h}\n255\n".encode())
        for band in bands:
            f.write(band.tobytes())
    _write_yaml(pgm_path, spec.resolution, origin)


def _write_yaml(pgm_path: Path, resolution: float, origin: tuple[float, float]) -> None:
    yaml_path = pgm_path.with_suffix(".yaml")
    yaml_path.write_text(
        f"image: {pgm_path.name}\n"
        f"resolution: {float(resolution)!r}\n"
        f"origin: [{origin[0]!r}, {origin[1]!r}, 0.0]\n"
        f"negate: 0\n"
        f"occupied_thresh: 0.65\n"
        f"free_thresh: 0.196\n"
        f"mode: trinary\n"
    )
