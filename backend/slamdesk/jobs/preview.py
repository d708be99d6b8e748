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
from ..export.occupancy import FREE, OCCUPIED, UNKNOWN
from .context import StageContext

# often enough to see a map fold as it happens; each costs a few tens of milliseconds
PREVIEW_EVERY_S = float(os.environ.get("SLAMDESK_PREVIEW_S", 3.0))
MAX_PX = 800
PATH_BGR = (40, 40, 220)


def render_preview(maps, particle: int, path: np.ndarray, occupied_threshold: float,
                   max_px: int = MAX_PX) -> bytes | None:
    """PNG of one map of tile maps `maps` (a particle's, or LiDAR odometry's local map) with
    `path` (base poses [K, 3]) drawn in red over it; None before there is a map. The map is
    drawn from its tiles at the scale that fits (TileMaps.coarse_map: a wall in a pixel makes it
    a wall), so a look at an hour's map costs no more memory than its tiles at that scale."""
    coarse = maps.coarse_map(particle, max_px, occupied_threshold)
    if coarse is None:
        return None
    codes, (i0, j0), f = coarse
    res = maps.spec.resolution * f  # metres a pixel
    lo = np.array([(i0 - maps.half) * maps.spec.resolution, (j0 - maps.half) * maps.spec.resolution])
    if len(path):  # the path may run beyond a local map: draw what covers both
        pad_lo = np.maximum(np.ceil((lo - path[:, :2].min(axis=0)) / res).astype(int) + 2, 0)
        pad_hi = np.maximum(np.ceil((path[:, :2].max(axis=0) - lo) / res).astype(int) + 2 - codes.shape, 0)
        codes = np.pad(codes, ((pad_lo[0], pad_hi[0]), (pad_lo[1], pad_hi[1])))
        lo = lo - pad_lo * res
    grey = np.array([UNKNOWN, FREE, OCCUPIED], np.uint8)[codes]
    img = np.ascontiguousarray(np.flipud(grey.T))  # axis 0 along x -> image columns; y up
    scale = min(1.0, max_px / max(img.shape))
    bgr = cv2.cvtColor(img, cv2.COLOR_GRAY2BGR)
    if scale < 1.0:
        bgr = cv2.resize(bgr, None, fx=scale, fy=scale, interpolation=cv2.INTER_AREA)
    if len(path):
        # map (x, y) to pixels: column from the left edge, row from the top (y up in the image)
        px = (path[:, 0] - lo[0]) / res * scale
        py = img.shape[0] * scale - (path[:, 1] - lo[1]) / res * scale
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
        self._wait = self.every_s

    def __call__(self, maps, particle: int, path: Callable[[], np.ndarray], scan: int, total: int,
                 phase: str = "") -> None:
        """run_slam's live look: the filter's best particle, or LiDAR odometry's local map."""
        if time.monotonic() - self._last < self._wait:
            return
        t0 = time.monotonic()
        png = render_preview(maps, particle, path(), self.map_cfg.occupied_threshold)
        if png is not None:
            self.ctx.preview(png, scan, total, phase)
        self._last = time.monotonic()
        # a large map's look (its stored tiles read back) takes longer: at most a tenth of the stage
        self._wait = max(self.every_s, 10 * (self._last - t0))
