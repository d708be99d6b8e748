"""Colouring the cloud from the camera images.

For every image: the points scanned near its time are projected into it through the camera's
mounting; a depth buffer of the points around it (a wider time window) decides what it sees,
so a wall behind a pillar is not painted with the pillar; a point takes its colour from the
image that sees it from nearest (finest detail, least parallax from the LiDAR). Points no image
sees stay uncoloured (flagged, not painted black).
"""

from __future__ import annotations

import math
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass
from typing import Callable

import cv2
import numpy as np

from ..recording.model import Camera, interpolate_poses
from . import kernels
from .. import se2
from .assembly import Cloud


@dataclass
class ColourOptions:
    window_s: float = 0.5  # an image colours points scanned this close in time
    occlusion_window_s: float = 1.5  # ... and its depth buffer holds the points this close
    depth_cell_deg: float = 1.5  # the depth buffer's cell, in degrees of view
    tolerance_m: float = 0.10  # a point this much behind the nearest in its cell still counts as seen
    tolerance_rel: float = 0.05  # ... or this fraction of the depth, whichever is larger
    min_range: float = 0.3
    max_range: float = 15.0


def camera_poses(camera: Camera, traj_t: np.ndarray, traj_poses: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """T_map_camera [K, 4, 4] of every image inside the trajectory's time span, and which images."""
    t = np.asarray(camera.timestamps, np.float64)
    inside = np.flatnonzero((t >= traj_t.min()) & (t <= traj_t.max()))
    base = interpolate_poses(traj_t, traj_poses, t[inside])
    T = np.stack([se2.to_matrix(p) @ camera.T_base_camera for p in base]) if len(inside) else np.zeros((0, 4, 4))
    return T, inside


def _intrinsics(camera: Camera) -> tuple[int, np.ndarray, int]:
    m = camera.model
    d = list(m.distortion) + [0.0] * (5 - len(m.distortion))
    intr = np.array([m.fx, m.fy, m.cx, m.cy, *d[:5]], np.float64)
    return (kernels.EQUIRECTANGULAR if m.kind == "equirectangular" else kernels.PINHOLE), intr, m.width


def read_rgb(path) -> np.ndarray:
    img = cv2.imread(str(path), cv2.IMREAD_COLOR)
    if img is None:
        raise FileNotFoundError(f"{path}: cannot be read as an image")
    return cv2.cvtColor(img, cv2.COLOR_BGR2RGB)


def colour_cloud(cloud: Cloud, scan_times: np.ndarray, camera: Camera, traj_t: np.ndarray, traj_poses: np.ndarray,
                 options: ColourOptions | None = None, load_image: Callable[[int], np.ndarray] | None = None,
                 progress: Callable[[float, str], None] | None = None,
                 image_times: tuple[float, float] | None = None, seen: set[int] | None = None) -> dict:
    """Colour `cloud` in place from `camera`'s images. The cloud's points must be in scan order
    (as `assemble` gives them); `scan_times` are the vertical scans' timestamps. Returns counts.
    `image_times` (a, b): only the images taken from a to b; `seen`: gets the images that had
    points to colour (for a cloud coloured a piece at a time)."""
    opt = options or ColourOptions()
    report = progress or (lambda f, m: None)
    load = load_image or (lambda k: read_rgb(camera.image_paths[k]))
    kind, intr, width = _intrinsics(camera)
    cell_px = (width / 360.0 if kind == kernels.EQUIRECTANGULAR else intr[0] * math.pi / 180.0) * opt.depth_cell_deg
    cell = max(1, int(round(cell_px)))
    T_mc, which = camera_poses(camera, traj_t, traj_poses)
    if image_times is not None:
        tw = np.asarray(camera.timestamps, np.float64)[which]
        inside = (tw >= image_times[0]) & (tw <= image_times[1])
        T_mc, which = T_mc[inside], which[inside]
    point_t = np.asarray(scan_times, np.float64)[cloud.scan_index]
    order = None
    if len(point_t) > 1 and np.any(np.diff(point_t) < 0):  # a log out of time order: work in time order
        order = np.argsort(point_t, kind="stable")
        point_t = point_t[order]
    xyz = np.ascontiguousarray(cloud.xyz if order is None else cloud.xyz[order])
    rgb = cloud.rgb if order is None else np.ascontiguousarray(cloud.rgb[order])
    src = cloud.image_index if order is None else np.ascontiguousarray(cloud.image_index[order])
    best = np.full(len(cloud), np.inf)
    # windows by time: bisect the distinct scan times, not every point's
    first = np.concatenate([[0], np.flatnonzero(np.diff(point_t)) + 1, [len(point_t)]])
    times = point_t[first[:-1]]

    def span(a: float, b: float) -> tuple[int, int]:
        i, j = np.searchsorted(times, a, side="left"), np.searchsorted(times, b, side="right")
        return int(first[i]), int(first[j])

    used = 0
    with ThreadPoolExecutor(2) as pool:  # the next images decode while this one colours
        ahead = {i: pool.submit(load, int(which[i])) for i in range(min(2, len(which)))}
        for j, k in enumerate(which):
            img = np.ascontiguousarray(ahead.pop(j).result())
            if j + 2 < len(which):
                ahead[j + 2] = pool.submit(load, int(which[j + 2]))
            tk = camera.timestamps[k]
            lo, hi = span(tk - opt.window_s, tk + opt.window_s)
            if hi <= lo:
                continue
            zlo, zhi = span(tk - opt.occlusion_window_s, tk + opt.occlusion_window_s)
            T_cm = np.linalg.inv(T_mc[j])
            R, t = np.ascontiguousarray(T_cm[:3, :3]), np.ascontiguousarray(T_cm[:3, 3])
            H, W = img.shape[:2]
            # the depth buffer: every point of the colouring window, every other one around it (its
            # cells span several beams: half of them find the same nearest surface)
            U, V, D, C = kernels.project_window(xyz, lo, hi, R, t, kind, intr, W, H, cell)
            Z = np.full(((H + cell - 1) // cell) * ((W + cell - 1) // cell), np.inf)
            kernels.depth_into(Z, D, C)
            for a, b in ((zlo, lo), (hi, zhi)):
                kernels.depth_into(Z, *kernels.project_window(xyz, a, b, R, t, kind, intr, W, H, cell, 2)[2:])
            kernels.colour_from_image(U, V, D, C, lo, hi, kind, img, Z, opt.tolerance_m, opt.tolerance_rel,
                                      opt.min_range, opt.max_range, int(k), best, rgb, src)
            used += 1
            if seen is not None:
                seen.add(int(k))
            if j % 20 == 0:
                report(j / max(len(which), 1), f"colouring from image {j + 1}/{len(which)}")
    if order is not None:
        cloud.rgb[order], cloud.image_index[order], best[order] = rgb, src, best.copy()
    cloud.coloured[:] = np.isfinite(best)
    report(1.0, "coloured")
    return {"images": used, "coloured": int(cloud.coloured.sum()), "uncoloured": int((~cloud.coloured).sum()),
            "depth_cell_px": cell}
