"""The map a running slam stage has made so far, drawn for the dashboard every few seconds
(StageContext.preview): the filter's best particle, its map and its path up to now; before the
filter starts, LiDAR odometry's local map and its path."""

from __future__ import annotations

import os
import time
from typing import Callable

import cv2
import numpy as np

from ..config import MapConfig
from ..export.occupancy import occupancy_image
from .context import StageContext

# often enough to see a map fold as it happens; each costs a few tens of milliseconds
PREVIEW_EVERY_S = float(os.environ.get("SLAMDESK_PREVIEW_S", 3.0))
MAX_PX = 800
PATH_BGR = (40, 40, 220)


def render_preview(maps, particle: int, path: np.ndarray, occupied_threshold: float,
                   max_px: int = MAX_PX) -> bytes | None:
    """PNG of one map of tile maps `maps` (a particle's, or LiDAR odometry's local map) with
    `path` (base poses [K, 3]) drawn in red over it; None before there is a map."""
    grid = maps.count_grid(particle)
    bounds = grid.bounds()
    if bounds is None:
        return None
    if len(path):  # the path may run beyond a local map: draw what covers both
        lo = grid.spec.cell_of(path[:, :2].min(axis=0)[None])[0] - 2
        hi = grid.spec.cell_of(path[:, :2].max(axis=0)[None])[0] + 2
        bounds = (min(bounds[0], int(lo[0])), min(bounds[1], int(lo[1])),
                  max(bounds[2], int(hi[0])), max(bounds[3], int(hi[1])))
    img, origin = occupancy_image(grid, occupied_threshold, bounds)
    res = grid.spec.resolution
    scale = min(1.0, max_px / max(img.shape))
    bgr = cv2.cvtColor(img, cv2.COLOR_GRAY2BGR)
    if scale < 1.0:
        bgr = cv2.resize(bgr, None, fx=scale, fy=scale, interpolation=cv2.INTER_AREA)
    if len(path):
        # map (x, y) to pixels: column from the left edge, row from the top (y up in the image)
        px = (path[:, 0] - origin[0]) / res * scale
        py = img.shape[0] * scale - (path[:, 1] - origin[1]) / res * scale
        pts = np.round(np.stack([px, py], axis=1)).astype(np.int32)
        cv2.polylines(bgr, [pts], False, PATH_BGR, 2, cv2.LINE_AA)
        cv2.circle(bgr, (int(pts[-1, 0]), int(pts[-1, 1])), 5, PATH_BGR, -1, cv2.LINE_AA)
    ok, png = cv2.imencode(".png", bgr)
    return png.tobytes() if ok else None


class MapPreview:
    """run_slam's `live` callback for a stage: at most one preview every PREVIEW_EVERY_S."""

    def __init__(self, ctx: StageContext, map_cfg: MapConfig, every_s: float | None = None):
        self.ctx, self.map_cfg = ctx, map_cfg
        self.every_s = PREVIEW_EVERY_S if every_s is None else every_s
        self._last = time.monotonic()

    def __call__(self, maps, particle: int, path: Callable[[], np.ndarray], scan: int, total: int,
                 phase: str = "") -> None:
        """run_slam's live look: the filter's best particle, or LiDAR odometry's local map."""
        if time.monotonic() - self._last < self.every_s:
            return
        png = render_preview(maps, particle, path(), self.map_cfg.occupied_threshold)
        if png is not None:
            self.ctx.preview(png, scan, total, phase)
        self._last = time.monotonic()
