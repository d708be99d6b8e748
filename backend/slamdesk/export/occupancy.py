"""The 2D map in the ROS map_server format: a PGM image and its YAML description."""

from __future__ import annotations

from collections import defaultdict
from pathlib import Path

import numpy as np

from ..slam.grid import CountGrid, occupancy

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


def write_pgm_yaml_of(pgm_path: Path, grids: list[CountGrid], spec, occupied_threshold: float = 0.25) -> None:
    """write_pgm_yaml of the grids' sum (submaps.fuse) in the index space of `spec`, the same
    bytes, made a row of tiles at a time: the whole map is never dense in memory (an hour's
    district at 5 cm is 36 million cells: by their size ~1.3 GiB as counts and probabilities)."""
    pgm_path = Path(pgm_path)
    boxes = [b for b in (g.bounds() for g in grids) if b is not None]
    if not boxes:
        write_pgm_yaml(pgm_path, CountGrid(spec), occupied_threshold)
        return
    i0, j0 = min(b[0] for b in boxes), min(b[1] for b in boxes)
    i1, j1 = max(b[2] for b in boxes), max(b[3] for b in boxes)
    n = spec.tile_size
    rows: dict[int, list] = defaultdict(list)  # tile row -> (ti, hits, misses) of every grid
    for g in grids:
        for (ti, tj), (hits, misses) in g.tiles.items():
            rows[tj].append((ti, hits, misses))
    with open(pgm_path, "wb") as f:
        f.write(f"P5\n{i1 - i0 + 1} {j1 - j0 + 1}\n255\n".encode())
        for tj in range(j1 // n, j0 // n - 1, -1):  # the image's top is the largest y
            b0, b1 = max(tj * n, j0), min(tj * n + n - 1, j1)
            band = CountGrid(spec)
            for ti, hits, misses in rows.get(tj, ()):
                band.merge(CountGrid(spec, {(ti, tj): (hits, misses)}))
            img, _ = occupancy_image(band, occupied_threshold, (i0, b0, i1, b1))
            f.write(img.tobytes())
    origin = spec.cell_centre(np.array([i0, j0])) - spec.resolution / 2
    _write_yaml(pgm_path, spec.resolution, (float(origin[0]), float(origin[1])))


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
