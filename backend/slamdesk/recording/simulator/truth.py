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


def target_in_map(target_xyz, stream, truth_t: np.ndarray, truth_poses: np.ndarray, est_t: np.ndarray,
                  est_poses: np.ndarray) -> tuple[np.ndarray, int]:
    """Where a map puts a surveyed point: the point taken into the base frame of the scan of
    `stream` that passed nearest to it (by the true trajectory), and out again through that
    scan's estimated pose. What a perfect click on the target in the cloud gives; returns the
    map xyz and the scan's index."""
    from ... import se2
    from ..model import interpolate_poses

    p = np.asarray(target_xyz, np.float64)
    t = np.asarray(stream.timestamps, np.float64)
    inside = (t >= max(truth_t.min(), est_t.min())) & (t <= min(truth_t.max(), est_t.max()))
    idx = np.flatnonzero(inside)
    true_at = interpolate_poses(truth_t, truth_poses, t[idx])
    sensor = np.einsum("nij,j->ni", np.stack([se2.to_matrix(q) for q in true_at]) @ stream.T_base_sensor,
                       np.array([0.0, 0.0, 0.0, 1.0]))[:, :3]
    # the scans whose plane passes through the point (its plane: normal = the sensor's z axis),
    # and of those the one that saw it from nearest (a place passed twice)
    normals = np.stack([se2.to_matrix(q)[:3, :3] @ stream.T_base_sensor[:3, 2] for q in true_at])
    off_plane = np.abs(np.einsum("ni,ni->n", p - sensor, normals))
    rng = np.linalg.norm(p - sensor, axis=1)
    through = off_plane < 0.05
    k = int(np.flatnonzero(through)[np.argmin(rng[through])]) if through.any() else int(np.argmin(off_plane))
    T_true = se2.to_matrix(true_at[k])
    T_est = se2.to_matrix(interpolate_poses(est_t, est_poses, t[idx[k:k + 1]])[0])
    q = T_est @ np.linalg.inv(T_true) @ np.append(p, 1.0)
    return q[:3], int(idx[k])
