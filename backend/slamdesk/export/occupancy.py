"""The 2D map in the ROS map_server format: a PGM image and its YAML description."""

from __future__ import annotations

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
    yaml_path = pgm_path.with_suffix(".yaml")
    yaml_path.write_text(
        f"image: {pgm_path.name}\n"
        f"resolution: {float(grid.spec.resolution)!r}\n"
        f"origin: [{origin[0]!r}, {origin[1]!r}, 0.0]\n"
        f"negate: 0\n"
        f"occupied_thresh: 0.65\n"
        f"free_thresh: 0.196\n"
        f"mode: trinary\n"
    )
