"""The map a running slam stage has made so far, drawn for the dashboard every few seconds
(StageContext.preview): the filter's best particle, its map and its path up to now."""

from __future__ import annotations

import os
import time

import cv2
import numpy as np

from ..config import MapConfig
from ..export.occupancy import occupancy_image
from .context import StageContext

# often enough to see a map fold as it happens; each costs a few tens of milliseconds
PREVIEW_EVERY_S = float(os.environ.get("SLAMDESK_PREVIEW_S", 3.0))
MAX_PX = 800
PATH_BGR = (40, 40, 220)


def render_preview(pf, occupied_threshold: float, max_px: int = MAX_PX) -> bytes | None:
    """PNG of particle filter `pf`'s best map with its path drawn in red; None before it has a map."""
    grid = pf.maps.count_grid(pf.best())
    img, origin = occupancy_image(grid, occupied_threshold)
    if img.size == 0:
        return None
    _, poses, _ = pf.trajectory()
    res = grid.spec.resolution
    scale = min(1.0, max_px / max(img.shape))
    bgr = cv2.cvtColor(img, cv2.COLOR_GRAY2BGR)
    if scale < 1.0:
        bgr = cv2.resize(bgr, None, fx=scale, fy=scale, interpolation=cv2.INTER_AREA)
    # map (x, y) to pixels: column from the left edge, row from the top (y up in the image)
    px = (poses[:, 0] - origin[0]) / res * scale
    py = img.shape[0] * scale - (poses[:, 1] - origin[1]) / res * scale
    path = np.round(np.stack([px, py], axis=1)).astype(np.int32)
    cv2.polylines(bgr, [path], False, PATH_BGR, 2, cv2.LINE_AA)
    cv2.circle(bgr, (int(path[-1, 0]), int(path[-1, 1])), 5, PATH_BGR, -1, cv2.LINE_AA)
    ok, png = cv2.imencode(".png", bgr)
    return png.tobytes() if ok else None


class MapPreview:
    """run_slam's `live` callback for a stage: at most one preview every PREVIEW_EVERY_S."""

    def __init__(self, ctx: StageContext, map_cfg: MapConfig, every_s: float | None = None):
        self.ctx, self.map_cfg = ctx, map_cfg
        self.every_s = PREVIEW_EVERY_S if every_s is None else every_s
        self._last = time.monotonic()

    def __call__(self, pf, scan: int, total: int) -> None:
        if time.monotonic() - self._last < self.every_s:
            return
        png = render_preview(pf, self.map_cfg.occupied_threshold)
        if png is not None:
            self.ctx.preview(png, scan, total)
        self._last = time.monotonic()
