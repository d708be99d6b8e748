"""LiDAR-camera extrinsic calibration from checkerboard captures (the paper's Fig. 3).

Each capture gives the board's plane twice: in the camera frame from its corners
(`cv2.findChessboardCorners` in a virtual pinhole view cut from the panorama, sub-pixel corners,
PnP) and in the LiDAR frame as the line of scan points that cross it. The extrinsic is the rigid
transform that puts every board's LiDAR points on its camera plane (point-to-plane least squares,
Gauss-Newton on SE(3), as in Zhang & Pless 2004); a 2D LiDAR constrains two degrees of freedom
per board, so it needs at least three boards at different tilts, and more to average the noise.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import cv2
import numpy as np

from ..recording.model import CameraModel
from ..recording.captures import Board, Captures


class CalibrationError(ValueError):
    pass


@dataclass
class BoardView:
    capture: int
    normal: np.ndarray  # the board's plane in the camera frame: n . x = d
    d: float
    T_camera_board: np.ndarray
    corners_px: np.ndarray  # [K, 2] in the panorama
    reprojection_px: float  # RMS in the virtual view


@dataclass
class CalibrationResult:
    T_camera_lidar: np.ndarray  # LiDAR points -> camera frame
    T_base_camera: np.ndarray  # the camera's mounting it implies (with the LiDAR's)
    boards_used: list[int]
    rms_m: float  # point-to-plane residual
    per_board_rms_m: dict[int, float]
    reprojection_px: float
    iterations: int
    sigma_rotation_deg: float  # 1-sigma of T_camera_lidar, the largest axis
    sigma_translation_m: float

    def to_dict(self) -> dict:
        return {"T_camera_lidar": self.T_camera_lidar.tolist(), "T_base_camera": self.T_base_camera.tolist(),
                "boards_used": self.boards_used, "rms_m": self.rms_m,
                "per_board_rms_m": {str(k): v for k, v in self.per_board_rms_m.items()},
                "reprojection_px": self.reprojection_px, "iterations": self.iterations,
                "sigma_rotation_deg": self.sigma_rotation_deg, "sigma_translation_m": self.sigma_translation_m}


def view_rotation(yaw: float, pitch: float = 0.0) -> np.ndarray:
    """R_camera_view of a virtual pinhole view (OpenCV optical axes) looking at longitude `yaw`,
    latitude `pitch` from the panorama's centre (x forward, y left, z up)."""
    f = np.array([math.cos(pitch) * math.cos(yaw), math.cos(pitch) * math.sin(yaw), math.sin(pitch)])
    right = np.array([math.sin(yaw), -math.cos(yaw), 0.0])
    down = np.cross(f, right)
    return np.stack([right, down, f], 1)


def pinhole_view(pano: np.ndarray, R_cv: np.ndarray, size: int, focal: float) -> np.ndarray:
    """The panorama re-projected into a size x size pinhole view with rotation R_camera_view."""
    H, W = pano.shape[:2]
    u, v = np.meshgrid(np.arange(size, dtype=np.float64), np.arange(size, dtype=np.float64))
    rays = np.stack([(u - (size - 1) / 2) / focal, (v - (size - 1) / 2) / focal, np.ones_like(u)], -1) @ R_cv.T
    lon = np.arctan2(rays[..., 1], rays[..., 0])
    lat = np.arctan2(rays[..., 2], np.hypot(rays[..., 0], rays[..., 1]))
    mx = ((np.pi - lon) * W / (2 * np.pi) - 0.5).astype(np.float32)
    my = ((np.pi / 2 - lat) * H / np.pi - 0.5).astype(np.float32)
    return cv2.remap(pano, mx, my, cv2.INTER_CUBIC, borderMode=cv2.BORDER_WRAP)


def _panorama_px(rays_cam: np.ndarray, W: int, H: int) -> np.ndarray:
    lon = np.arctan2(rays_cam[:, 1], rays_cam[:, 0])
    lat = np.arctan2(rays_cam[:, 2], np.hypot(rays_cam[:, 0], rays_cam[:, 1]))
    return np.stack([(np.pi - lon) * W / (2 * np.pi) - 0.5, (np.pi / 2 - lat) * H / np.pi - 0.5], 1)


def find_board(pano: np.ndarray, camera: CameraModel, board: Board, capture: int = 0) -> BoardView | None:
    """The board's pose in the camera frame, or None where no view finds it."""
    if camera.kind != "equirectangular":
        raise CalibrationError("find_board works on panoramas; a pinhole camera needs its own intrinsics path")
    H, W = pano.shape[:2]
    focal = 2.0 * W / (2 * np.pi)  # twice the panorama's own pixels per radian: corners sub-pixel sharp
    size = int(2 * focal * math.tan(math.radians(45)))  # a 90 degree view
    gray_pano = cv2.cvtColor(pano, cv2.COLOR_RGB2GRAY)
    pattern = (board.cols, board.rows)
    flags = cv2.CALIB_CB_ADAPTIVE_THRESH | cv2.CALIB_CB_NORMALIZE_IMAGE
    # first where the panorama has the most fine contrast (a board), then every direction
    lap = cv2.GaussianBlur(np.abs(cv2.Laplacian(gray_pano, cv2.CV_32F)), (0, 0), W / 200)
    rr, cc = np.nonzero(lap > 0.3 * lap.max())
    lon = np.pi - 2 * np.pi * (cc + 0.5) / W
    lat = np.pi / 2 - np.pi * (rr + 0.5) / H
    mean = np.array([np.cos(lat) * np.cos(lon), np.cos(lat) * np.sin(lon), np.sin(lat)]).mean(axis=1)
    directions = [(math.atan2(mean[1], mean[0]), math.atan2(mean[2], math.hypot(mean[0], mean[1])))]
    directions += [(yaw, 0.0) for yaw in np.radians(np.arange(0, 360, 45))]
    found = None
    for yaw, pitch in directions:
        R = view_rotation(yaw, pitch)
        ok, corners = cv2.findChessboardCorners(pinhole_view(gray_pano, R, size, focal), pattern, flags=flags)
        if ok:
            found = (R, corners)
            break
    if found is None:
        return None
    # look again straight at the board, where the view distorts it least
    R, corners = found
    c = corners.reshape(-1, 2).mean(0)
    ray = R @ np.array([(c[0] - (size - 1) / 2) / focal, (c[1] - (size - 1) / 2) / focal, 1.0])
    R = view_rotation(math.atan2(ray[1], ray[0]), math.atan2(ray[2], math.hypot(ray[0], ray[1])))
    view = pinhole_view(gray_pano, R, size, focal)
    ok, corners = cv2.findChessboardCorners(view, pattern, flags=flags)
    if not ok:
        return None
    corners = cv2.cornerSubPix(view, corners, (5, 5), (-1, -1),
                               (cv2.TERM_CRITERIA_EPS + cv2.TERM_CRITERIA_MAX_ITER, 50, 1e-3))
    K = np.array([[focal, 0, (size - 1) / 2], [0, focal, (size - 1) / 2], [0, 0, 1]])
    obj = board.corners()
    ok, rvec, tvec = cv2.solvePnP(obj, corners, K, None, flags=cv2.SOLVEPNP_IPPE)
    if not ok:
        return None
    rvec, tvec = cv2.solvePnPRefineLM(obj, corners, K, None, rvec, tvec)
    proj, _ = cv2.projectPoints(obj, rvec, tvec, K, None)
    rms = float(np.sqrt(np.mean(np.sum((proj.reshape(-1, 2) - corners.reshape(-1, 2)) ** 2, 1))))
    R_vb = cv2.Rodrigues(rvec)[0]
    T_cb = np.eye(4)
    T_cb[:3, :3] = R @ R_vb
    T_cb[:3, 3] = R @ tvec.ravel()
    n = T_cb[:3, 2]
    d = float(n @ T_cb[:3, 3])
    if d < 0:
        n, d = -n, -d
    rays = (corners.reshape(-1, 2) - (size - 1) / 2) / focal
    px = _panorama_px(np.c_[rays, np.ones(len(rays))] @ R.T, W, H)
    return BoardView(capture, n, d, T_cb, px, rms)


def lidar_points(ranges: np.ndarray, angles: np.ndarray) -> np.ndarray:
    ok = np.isfinite(ranges)
    return np.stack([ranges[ok] * np.cos(angles[ok]), ranges[ok] * np.sin(angles[ok]), np.zeros(ok.sum())], 1)


def board_points(points: np.ndarray, view: BoardView, T_cl: np.ndarray, board: Board, gate: float) -> np.ndarray:
    """The scan points on the board: near its plane (by the current extrinsic) and inside its outline."""
    pc = points @ T_cl[:3, :3].T + T_cl[:3, 3]
    dist = pc @ view.normal - view.d
    local = (pc - view.T_camera_board[:3, 3]) @ view.T_camera_board[:3, :3]
    w, h = board.size
    inside = (np.abs(local[:, 0]) < w / 2 - 0.01) & (np.abs(local[:, 1]) < h / 2 - 0.01)
    return points[(np.abs(dist) < gate) & inside]


def _skew(v):
    return np.array([[0, -v[2], v[1]], [v[2], 0, -v[0]], [-v[1], v[0], 0]])


def solve_extrinsic(planes: list[tuple[np.ndarray, float, np.ndarray]], T0: np.ndarray,
                    iterations: int = 20) -> tuple[np.ndarray, int, np.ndarray]:
    """T_camera_lidar minimising sum over boards of the mean squared point-to-plane distance
    (each board weighs the same, however many points cross it); the iterations; the 6 x 6
    covariance of (rotation vector, translation) from the residuals."""
    T = T0.copy()
    it = 0
    for it in range(1, iterations + 1):
        rows: list[np.ndarray] = []
        rhs: list[np.ndarray] = []
        for n, d, P in planes:
            q = P @ T[:3, :3].T + T[:3, 3]
            r = q @ n - d
            J = np.c_[np.cross(q, n), np.broadcast_to(n, q.shape)]
            w = 1.0 / math.sqrt(len(P))
            rows.append(J * w)
            rhs.append(-r * w)
        A, b = np.vstack(rows), np.concatenate(rhs)
        dx = np.linalg.lstsq(A, b, rcond=None)[0]
        dR = cv2.Rodrigues(dx[:3])[0]
        T[:3, :3] = dR @ T[:3, :3]
        T[:3, 3] = dR @ T[:3, 3] + dx[3:]
        if np.linalg.norm(dx) < 1e-9:
            break
    dof = max(len(b) - 6, 1)
    s2 = float(b @ b) / dof  # the weighted residual variance (of the last linearisation)
    cov = s2 * np.linalg.pinv(A.T @ A)
    return T, it, cov


def calibrate(c: Captures, min_boards: int = 3, max_reprojection_px: float = 1.0,
              outlier_ratio: float = 3.0) -> tuple[CalibrationResult, list[BoardView]]:
    """The camera-LiDAR extrinsic from the captures, starting from the nominal mountings. A board
    whose corners fit its PnP pose worse than `max_reprojection_px` is left out (a bad detection
    tilts its plane by a degree), as is one whose scan points sit `outlier_ratio` times further
    off its plane than the median board's."""
    views = []
    for k, img in enumerate(c.images):
        v = find_board(img, c.camera, c.board, k)
        if v is not None and v.reprojection_px <= max_reprojection_px:
            views.append(v)
    if len(views) < min_boards:
        raise CalibrationError(f"the board was found in {len(views)} of {len(c.images)} captures; "
                               f"at least {min_boards} at different tilts are needed")
    T_cl = np.linalg.inv(c.T_base_camera) @ c.T_base_lidar  # nominal
    it = 0
    for gate in (0.15, 0.05, 0.03):
        planes = []
        for v in views:
            P = board_points(lidar_points(c.ranges[v.capture], c.angles), v, T_cl, c.board, gate)
            if len(P) >= 5:
                planes.append((v.normal, v.d, P, v.capture))
        if len(planes) < min_boards:
            raise CalibrationError(f"the scan crosses the board in {len(planes)} captures; at least "
                                   f"{min_boards} are needed (is the nominal mounting far off?)")
        T_cl, it, cov = solve_extrinsic([p[:3] for p in planes], T_cl)
    rms_of = [float(np.sqrt(np.mean(((P @ T_cl[:3, :3].T + T_cl[:3, 3]) @ n - d) ** 2))) for n, d, P, _ in planes]
    keep = [p for p, r in zip(planes, rms_of) if r <= outlier_ratio * np.median(rms_of)]
    if len(keep) < len(planes) and len(keep) >= min_boards:
        planes = keep
        T_cl, it, cov = solve_extrinsic([p[:3] for p in planes], T_cl)
    per_board = {}
    all_r = []
    for n, d, P, k in planes:
        r = (P @ T_cl[:3, :3].T + T_cl[:3, 3]) @ n - d
        per_board[k] = float(np.sqrt(np.mean(r ** 2)))
        all_r.append(r)
    rms = float(np.sqrt(np.mean(np.concatenate(all_r) ** 2)))
    T_bc = c.T_base_lidar @ np.linalg.inv(T_cl)
    # 1-sigma of T_camera_lidar (its largest axis each), from the residuals
    sig_rot = math.degrees(math.sqrt(float(np.linalg.eigvalsh(cov[:3, :3]).max())))
    sig_t = math.sqrt(float(np.linalg.eigvalsh(cov[3:, 3:]).max()))
    return CalibrationResult(T_cl, T_bc, [p[3] for p in planes], rms, per_board,
                             float(np.mean([v.reprojection_px for v in views])), it, sig_rot, sig_t), views


def transform_error(T_est: np.ndarray, T_true: np.ndarray) -> tuple[float, float]:
    """(translation error in m, rotation error in degrees) between two 4x4 transforms."""
    D = np.linalg.inv(T_true) @ T_est
    angle = math.degrees(math.acos(np.clip((np.trace(D[:3, :3]) - 1) / 2, -1, 1)))
    return float(np.linalg.norm(T_est[:3, 3] - T_true[:3, 3])), angle


def check_image(c: Captures, T_camera_lidar: np.ndarray, views: list[BoardView] | None = None,
                capture: int | None = None) -> np.ndarray:
    """The back-projection check (the paper's Fig. 3): the LiDAR points of a capture drawn on its
    panorama through the extrinsic, coloured by range (near red, far blue), and the board's
    detected corners in green. Where the extrinsic is right the points run across the board."""
    k = capture if capture is not None else (views[0].capture if views else 0)
    img = cv2.cvtColor(c.images[k], cv2.COLOR_RGB2BGR).copy()
    H, W = img.shape[:2]
    P = lidar_points(c.ranges[k], c.angles)
    q = P @ T_camera_lidar[:3, :3].T + T_camera_lidar[:3, 3]
    px = _panorama_px(q, W, H)
    rng = np.linalg.norm(q, axis=1)
    hue = np.clip((rng - rng.min()) / max(np.ptp(rng), 1e-9), 0, 1)
    for (x, y), h in zip(px, hue):
        cv2.circle(img, (int(round(x)), int(round(y))), 1, (int(255 * h), 0, int(255 * (1 - h))), -1)
    for v in views or []:
        if v.capture == k:
            for x, y in v.corners_px:
                cv2.drawMarker(img, (int(round(x)), int(round(y))), (0, 200, 0), cv2.MARKER_CROSS, 6, 1)
    return img
