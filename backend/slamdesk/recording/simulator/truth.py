"""Ground truth for judging what the pipeline made of a simulated recording: how far points lie
from the world's surfaces, and the colour a camera truly sees at a point."""

from __future__ import annotations

import numpy as np

from . import raycast
from .sim import CompiledWorld, cast, shade


def surface_distance(cw: CompiledWorld, points: np.ndarray) -> np.ndarray:
    """[P] metres from each world-frame point to the nearest surface."""
    return raycast.surface_distance(np.ascontiguousarray(points, np.float64), cw.segs, cw.cyls, cw.tops, cw.ceiling)


def seen_colour(cw: CompiledWorld, eyes: np.ndarray, points: np.ndarray, brightness: np.ndarray | float = 1.0,
                tolerance: float = 0.03) -> tuple[np.ndarray, np.ndarray]:
    """The noiseless colour [P, 3] of world point P as seen from eye P (shaded the way the renderer
    shades, at the image's lighting), and whether the eye truly sees it (the first surface along
    the ray is within `tolerance` of the point)."""
    d = np.asarray(points, np.float64) - np.asarray(eyes, np.float64)
    dist = np.linalg.norm(d, axis=1)
    dirs = d / np.maximum(dist, 1e-12)[:, None]
    hit = cast(cw, eyes, dirs, 1e4)
    b = np.broadcast_to(np.asarray(brightness, np.float64), (len(points),))
    rgb = np.empty((len(points), 3), np.uint8)
    for value in np.unique(b):  # the renderer takes one lighting per image
        sel = np.flatnonzero(b == value)
        rgb[sel] = shade(cw, dirs[sel], tuple(a[sel] for a in hit), float(value))
    return rgb, np.abs(hit[0] - dist) < tolerance
