"""How far a re-optimisation moved the trajectory: per scan, the distance and the rotation between
its pose before and after, so that the reviewer sees what a decision or a landmark changed."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .. import se2
from ..recording.model import interpolate_poses


@dataclass
class TrajectoryChange:
    timestamps: np.ndarray  # [N] the scans of the trajectory after
    before: np.ndarray  # [N, 3] the poses before, at those times
    after: np.ndarray  # [N, 3]
    displacement: np.ndarray  # [N] metres
    rotation: np.ndarray  # [N] radians, signed (after - before)

    def summary(self) -> dict:
        if not len(self.displacement):
            return {"scans": 0, "mean_m": 0.0, "p95_m": 0.0, "max_m": 0.0, "max_at": None, "max_rotation_deg": 0.0}
        k = int(np.argmax(self.displacement))
        return {"scans": int(len(self.displacement)),
                "mean_m": float(self.displacement.mean()),
                "p95_m": float(np.percentile(self.displacement, 95)),
                "max_m": float(self.displacement[k]),
                "max_at": [float(self.after[k, 0]), float(self.after[k, 1])],
                "max_before": [float(self.before[k, 0]), float(self.before[k, 1])],
                "max_time": float(self.timestamps[k]),
                "max_rotation_deg": float(np.degrees(np.abs(self.rotation).max()))}


def trajectory_change(t_before: np.ndarray, p_before: np.ndarray, t_after: np.ndarray,
                      p_after: np.ndarray) -> TrajectoryChange:
    """Compare two trajectories of the same recording; the one before is interpolated at the
    times of the one after (normally the same scans, so nothing is interpolated)."""
    t_after = np.asarray(t_after, float)
    p_after = np.asarray(p_after, float)
    if len(t_before) == 0 or len(t_after) == 0:
        z = np.zeros(0)
        return TrajectoryChange(z, np.zeros((0, 3)), np.zeros((0, 3)), z, z)
    before = interpolate_poses(np.asarray(t_before, float), np.asarray(p_before, float), t_after)
    d = np.hypot(*(p_after[:, :2] - before[:, :2]).T)
    rot = se2.wrap(p_after[:, 2] - before[:, 2])
    return TrajectoryChange(t_after, before, p_after, d, rot)


def change_image(map_grey: np.ndarray, origin, resolution: float, change: TrajectoryChange) -> np.ndarray:
    """The map (BGR) with the trajectory before (orange) and after (blue), the moves magnified
    every half metre (red ticks, the gain written in the corner), and a red ring where it moved
    most, with the distance written beside it."""
    import cv2

    img = cv2.cvtColor(map_grey, cv2.COLOR_GRAY2BGR)
    h = img.shape[0]

    def px(xy: np.ndarray) -> np.ndarray:
        return np.c_[(xy[:, 0] - origin[0]) / resolution, h - 1 - (xy[:, 1] - origin[1]) / resolution]

    for poses, colour in ((change.before, (0, 140, 255)), (change.after, (200, 80, 0))):
        if len(poses) > 1:
            pts = np.round(px(poses[:, :2]) * 4).astype(np.int32)  # 2 bits of sub-pixel
            cv2.polylines(img, [pts.reshape(-1, 1, 2)], False, colour, 1, cv2.LINE_AA, shift=2)
    s = change.summary()
    if s["scans"] and s["max_m"] > 0:
        # centimetre moves vanish at a few cm per pixel: draw them magnified, the largest 30 px long
        gain = float(np.clip(30 * resolution / s["max_m"], 1.0, 500.0))
        path = np.r_[0.0, np.cumsum(np.hypot(*np.diff(change.after[:, :2], axis=0).T))]
        every = np.searchsorted(path, np.arange(0.0, path[-1], 0.5))  # one arrow per half metre
        a = px(change.after[every, :2])
        b = px(change.after[every, :2] + gain * (change.after[every, :2] - change.before[every, :2]))
        for p, q in zip(np.round(a).astype(int), np.round(b).astype(int)):
            cv2.line(img, tuple(int(v) for v in p), tuple(int(v) for v in q), (60, 60, 200), 1, cv2.LINE_AA)
        cv2.putText(img, f"moves drawn x{gain:.0f}", (8, 18), cv2.FONT_HERSHEY_SIMPLEX, 0.5, (60, 60, 200), 1,
                    cv2.LINE_AA)
        c = tuple(int(v) for v in np.round(px(np.array([s["max_at"]]))[0]))
        cv2.circle(img, c, 9, (30, 30, 220), 2, cv2.LINE_AA)
        cv2.putText(img, f"{100 * s['max_m']:.1f} cm", (c[0] + 11, c[1] - 8), cv2.FONT_HERSHEY_SIMPLEX, 0.45,
                    (30, 30, 220), 1, cv2.LINE_AA)
    return img
