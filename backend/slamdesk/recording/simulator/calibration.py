"""Simulated checkerboard captures for the LiDAR-camera calibration, with a known extrinsic
(the paper's Fig. 3 set-up): the rig stands in a plain room while a board is held at different
places and tilts beside it, crossing the vertical LiDAR's scan plane; each capture is one
panorama and one vertical scan. The capture folder format is recording/captures.py's."""

from __future__ import annotations

import math

import numpy as np

from ..captures import Board, Captures
from ..model import CameraModel
from .sim import R_BASE_VERTICAL, mount


def _rotation(roll: float, pitch: float, yaw: float) -> np.ndarray:
    cr, sr, cp, sp, cy, sy = math.cos(roll), math.sin(roll), math.cos(pitch), math.sin(pitch), math.cos(yaw), \
        math.sin(yaw)
    Rz = np.array([[cy, -sy, 0], [sy, cy, 0], [0, 0, 1]])
    Ry = np.array([[cp, 0, sp], [0, 1, 0], [-sp, 0, cp]])
    Rx = np.array([[1, 0, 0], [0, cr, -sr], [0, sr, cr]])
    return Rz @ Ry @ Rx


def _board_hit(origins: np.ndarray, dirs: np.ndarray, T_bb: np.ndarray, board: Board):
    """Ray parameter t [R] to the board (inf: misses) and the board-frame (x, y) of the hit."""
    n = T_bb[:3, 2]
    c = T_bb[:3, 3]
    den = dirs @ n
    with np.errstate(divide="ignore", invalid="ignore"):
        t = ((c - origins) @ n) / den
    p = origins + dirs * t[:, None] - c
    x, y = p @ T_bb[:3, 0], p @ T_bb[:3, 1]
    w, h = board.size
    inside = (t > 0) & (np.abs(x) <= w / 2) & (np.abs(y) <= h / 2)
    return np.where(inside, t, np.inf), x, y


ROOM = 4.0  # the room: a cube of +-4 m around the rig, floor at 0


def _room_hit(origins: np.ndarray, dirs: np.ndarray) -> np.ndarray:
    lo = np.array([-ROOM, -ROOM, 0.0])
    hi = np.array([ROOM, ROOM, 3.0])
    with np.errstate(divide="ignore", invalid="ignore"):
        t1 = (lo - origins) / dirs
        t2 = (hi - origins) / dirs
    return np.nanmin(np.where(np.maximum(t1, t2) > 0, np.maximum(t1, t2), np.inf), axis=1)


def render_capture(T_base_camera: np.ndarray, T_base_board: np.ndarray, board: Board, width: int, height: int,
                   rng: np.random.Generator, noise: float = 2.0, supersample: int = 3) -> np.ndarray:
    """The panorama RGB [H, W, 3] of the board in the plain room; the board's pixels are
    anti-aliased by supersampling (rendered only in the board's box of the image)."""
    R_cb = T_base_camera[:3, :3].T  # base -> camera
    # the room: mid grey, a little lighter upwards (smooth: nothing a corner detector takes)
    lat = np.pi / 2 - np.pi * (np.arange(height) + 0.5) / height
    img = np.repeat((110 + 40 * np.sin(lat))[:, None], width, axis=1)[..., None].repeat(3, axis=2)
    # the board's box in the image: its outline's pixels, padded
    w, h = board.size
    edge = np.linspace(-0.5, 0.5, 50)
    outline = np.concatenate([np.stack([edge * w, np.full_like(edge, s * h / 2)], 1) for s in (-1, 1)]
                             + [np.stack([np.full_like(edge, s * w / 2), edge * h], 1) for s in (-1, 1)])
    pts = outline @ T_base_board[:3, :2].T + T_base_board[:3, 3]
    pc = (pts - T_base_camera[:3, 3]) @ R_cb.T
    lon = np.arctan2(pc[:, 1], pc[:, 0])
    la = np.arctan2(pc[:, 2], np.hypot(pc[:, 0], pc[:, 1]))
    cols = (np.pi - lon) * width / (2 * np.pi) - 0.5
    rows = (np.pi / 2 - la) * height / np.pi - 0.5
    if cols.max() - cols.min() > width / 2:
        raise ValueError("the board spans the panorama's seam: place it elsewhere")
    c0, c1 = max(int(cols.min()) - 3, 0), min(int(cols.max()) + 4, width)
    r0, r1 = max(int(rows.min()) - 3, 0), min(int(rows.max()) + 4, height)
    cc, rr = np.meshgrid(np.arange(c0, c1), np.arange(r0, r1))
    acc = np.zeros(cc.shape + (3,))
    hits = np.zeros(cc.shape)
    o = T_base_camera[:3, 3]
    for sy in range(supersample):
        for sx in range(supersample):
            lon = np.pi - 2 * np.pi * (cc + (sx + 0.5) / supersample) / width
            la = np.pi / 2 - np.pi * (rr + (sy + 0.5) / supersample) / height
            d = np.stack([np.cos(la) * np.cos(lon), np.cos(la) * np.sin(lon), np.sin(la)], -1).reshape(-1, 3)
            dirs = d @ T_base_camera[:3, :3].T
            t, x, y = _board_hit(np.broadcast_to(o, dirs.shape), dirs, T_base_board, board)
            on = np.isfinite(t)
            i = np.floor(x / board.square + (board.cols + 1) / 2).astype(int)
            j = np.floor(y / board.square + (board.rows + 1) / 2).astype(int)
            black = (i >= 0) & (i <= board.cols) & (j >= 0) & (j <= board.rows) & ((i + j) % 2 == 0)
            col = np.where(black, 25.0, 235.0)
            acc += np.where(on, col, 0.0).reshape(cc.shape)[..., None]
            hits += on.reshape(cc.shape)
    frac = hits / supersample ** 2
    box = img[r0:r1, c0:c1]
    img[r0:r1, c0:c1] = box * (1 - frac[..., None]) + acc / supersample ** 2
    img = img + rng.normal(0, noise, img.shape)
    return np.clip(np.round(img), 0, 255).astype(np.uint8)


def scan_capture(T_base_lidar: np.ndarray, T_base_board: np.ndarray, board: Board, angles: np.ndarray,
                 range_noise: float, rng: np.random.Generator, range_max: float = 30.0) -> np.ndarray:
    d_s = np.stack([np.cos(angles), np.sin(angles), np.zeros_like(angles)], 1)
    dirs = d_s @ T_base_lidar[:3, :3].T
    origins = np.broadcast_to(T_base_lidar[:3, 3], dirs.shape)
    t_board, _, _ = _board_hit(origins, dirs, T_base_board, board)
    t = np.minimum(t_board, _room_hit(origins, dirs))
    r = t + rng.normal(0, range_noise, t.shape)
    return np.where(np.isfinite(t) & (t < range_max), r, np.nan).astype(np.float32)


def simulate_captures(n: int = 24, seed: int = 0, width: int = 2048, height: int = 1024,
                      range_noise: float = 0.01, beams: int = 1081,
                      camera_error: tuple[float, ...] = (0.012, -0.008, 0.015, 0.6, -0.4, 1.2)) -> Captures:
    """`n` captures of a board beside the rig (left and right in turn, 1.2 to 2.2 m away, tilted
    up to 35 degrees), crossing the vertical LiDAR's plane. The true camera mounting is the rig's
    nominal one (the simulator's) moved by `camera_error` (dx, dy, dz in m, roll, pitch, yaw in
    degrees): what the calibration has to find."""
    rng = np.random.default_rng(seed)
    board = Board()
    T_bl = mount((-0.1, 0.0, 1.3), R_BASE_VERTICAL)
    T_bc_nominal = mount((0.0, 0.0, 1.7))
    dx, dy, dz, roll, pitch, yaw = camera_error
    T_bc = mount((dx, dy, 1.7 + dz), _rotation(*np.radians([roll, pitch, yaw])))
    fov = math.radians(270.0)
    angles = -fov / 2 + fov / (beams - 1) * np.arange(beams)
    images, scans, poses = [], [], []
    for k in range(n):
        side = 1.0 if k % 2 == 0 else -1.0
        dist = rng.uniform(1.2, 2.2)
        centre = np.array([-0.1 + rng.uniform(-0.12, 0.12), side * dist, rng.uniform(1.0, 2.0)])
        # the board faces the rig (its z axis, the normal, towards the rig; x along the base's x), then tilts
        face = np.array([[1.0, 0.0, 0.0], [0.0, 0.0, -side], [0.0, side, 0.0]])
        tilt = _rotation(*np.radians(rng.uniform(-35, 35, 3)))
        T_bb = np.eye(4)
        T_bb[:3, :3] = face @ tilt
        T_bb[:3, 3] = centre
        images.append(render_capture(T_bc, T_bb, board, width, height, rng))
        scans.append(scan_capture(T_bl, T_bb, board, angles, range_noise, rng))
        poses.append(T_bb)
    return Captures(CameraModel("equirectangular", width, height), T_bc_nominal, T_bl, angles, 0.1, 30.0, board,
                    images, np.stack(scans), T_bc, poses)
