"""The reviewer's picture of a loop candidate: both scans overlaid in the first node's frame,
before (at the graph's current estimate) and after (at the candidate's relative pose). Where the
match is right the walls of the second scan fall on those of the first."""

from __future__ import annotations

import cv2
import numpy as np

from .. import se2


def scan_in_base(stream, index: int) -> np.ndarray:
    """Scan `index` of a ScanStream as [K, 2] points in the base frame (through its planar mounting)."""
    T = np.asarray(stream.T_base_sensor)
    p = stream.points(index)
    return p @ T[:2, :2].T + T[:2, 3]


def overlay_image(points_a: np.ndarray, points_b: np.ndarray, before: np.ndarray, after: np.ndarray,
                  size: int = 420, extent: float | None = None) -> np.ndarray:
    """Two panels (BGR): scan a (red) and scan b (blue) placed by the relative pose `before`, then
    by `after` (both: node b in node a's frame, x, y, theta). `extent`: metres across a panel."""
    def place(delta):
        c, s = np.cos(delta[2]), np.sin(delta[2])
        return points_b @ np.array([[c, s], [-s, c]]) + delta[:2]

    placed = [place(np.asarray(before, float)), place(np.asarray(after, float))]
    allp = np.vstack([points_a, *placed]) if len(points_a) else np.vstack(placed)
    centre = np.median(allp, axis=0) if len(allp) else np.zeros(2)
    if extent is None:
        spread = np.percentile(np.abs(allp - centre), 95, axis=0).max() if len(allp) else 5.0
        extent = float(np.clip(2.2 * spread, 4.0, 40.0))
    scale = size / extent
    panels = []
    for title, pb in (("before: current graph", placed[0]), ("after: the match", placed[1])):
        img = np.full((size, size, 3), 255, np.uint8)
        for pts, colour in ((points_a, (40, 40, 220)), (pb, (220, 90, 20))):
            q = np.round((pts - centre) * scale + size / 2).astype(int)
            q[:, 1] = size - 1 - q[:, 1]
            ok = (q[:, 0] >= 0) & (q[:, 0] < size) & (q[:, 1] >= 0) & (q[:, 1] < size)
            for x, y in q[ok]:
                cv2.circle(img, (int(x), int(y)), 1, colour, -1)
        cv2.putText(img, title, (8, 20), cv2.FONT_HERSHEY_SIMPLEX, 0.5, (0, 0, 0), 1, cv2.LINE_AA)
        bar = 1.0 if extent < 15 else 5.0
        cv2.line(img, (10, size - 12), (10 + int(bar * scale), size - 12), (0, 0, 0), 2)
        cv2.putText(img, f"{bar:g} m", (14 + int(bar * scale), size - 8), cv2.FONT_HERSHEY_SIMPLEX, 0.4, (0, 0, 0), 1)
        panels.append(img)
    gap = np.full((size, 6, 3), 200, np.uint8)
    return np.hstack([panels[0], gap, panels[1]])


def relative(pose_a, pose_b) -> np.ndarray:
    return se2.between(np.asarray(pose_a, float), np.asarray(pose_b, float))


def end_image(camera, evidence: dict, side: str, node_time: float) -> int:
    """The camera image of one end (side "a" or "b") of a candidate: the matched image of a
    visual candidate, else the one nearest in time to the node."""
    k = evidence.get(f"image_{side}")
    return int(k) if k is not None else int(np.argmin(np.abs(camera.timestamps - node_time)))
