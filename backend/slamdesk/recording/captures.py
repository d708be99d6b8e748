"""Checkerboard captures for the LiDAR-camera calibration, as a folder (read by `read_captures`,
written by `write_captures`; `slamdesk simulate-calibration` makes one with a known extrinsic):

    calibration.json    the camera model, the nominal mountings (T_base_camera, T_base_lidar),
                        the LiDAR's angles and range limits, the board (inner corners, square)
    capture_NN.png      the panorama of capture NN (lossless)
    scans.npz           ranges [captures, beams] float32, NaN: no return
    ground_truth/extrinsic.json   (simulated only) the true T_base_camera
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path

import cv2
import numpy as np

from ..errors import InputError
from .model import CameraModel


@dataclass
class Board:
    cols: int = 9  # inner corners along the board's x
    rows: int = 6  # ... along its y
    square: float = 0.10  # metres (an A0 board)
    margin: float = 0.05  # white border around the squares

    @property
    def size(self) -> tuple[float, float]:
        return ((self.cols + 1) * self.square + 2 * self.margin, (self.rows + 1) * self.square + 2 * self.margin)

    def corners(self) -> np.ndarray:
        """Inner corners [rows * cols, 3] in the board frame (origin at the board's centre, z = 0),
        in OpenCV's row-major order."""
        xs = (np.arange(self.cols) - (self.cols - 1) / 2) * self.square
        ys = (np.arange(self.rows) - (self.rows - 1) / 2) * self.square
        X, Y = np.meshgrid(xs, ys)
        return np.stack([X.ravel(), Y.ravel(), np.zeros(X.size)], 1)


@dataclass
class Captures:
    camera: CameraModel
    T_base_camera: np.ndarray  # nominal (what the rig's drawing says)
    T_base_lidar: np.ndarray
    angles: np.ndarray  # [B] the LiDAR's beam angles
    range_min: float
    range_max: float
    board: Board
    images: list[np.ndarray]  # RGB panoramas
    ranges: np.ndarray  # [K, B]
    true_T_base_camera: np.ndarray | None = None
    board_poses: list[np.ndarray] = field(default_factory=list)  # simulated only: T_base_board


def write_captures(c: Captures, out: Path) -> Path:
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    meta = {"camera": {"kind": c.camera.kind, "width": c.camera.width, "height": c.camera.height,
                       "fx": c.camera.fx, "fy": c.camera.fy, "cx": c.camera.cx, "cy": c.camera.cy,
                       "distortion": list(c.camera.distortion)},
            "T_base_camera": c.T_base_camera.tolist(), "T_base_lidar": c.T_base_lidar.tolist(),
            "angle_min": float(c.angles[0]), "angle_increment": float(c.angles[1] - c.angles[0]),
            "beams": int(len(c.angles)), "range_min": c.range_min, "range_max": c.range_max,
            "board": {"cols": c.board.cols, "rows": c.board.rows, "square": c.board.square, "margin": c.board.margin},
            "captures": [f"capture_{k:02d}.png" for k in range(len(c.images))]}
    (out / "calibration.json").write_text(json.dumps(meta, indent=2))
    for k, img in enumerate(c.images):
        cv2.imwrite(str(out / f"capture_{k:02d}.png"), cv2.cvtColor(img, cv2.COLOR_RGB2BGR))
    np.savez_compressed(out / "scans.npz", ranges=c.ranges)
    if c.true_T_base_camera is not None:
        (out / "ground_truth").mkdir(exist_ok=True)
        (out / "ground_truth" / "extrinsic.json").write_text(json.dumps(
            {"T_base_camera": c.true_T_base_camera.tolist(),
             "T_base_board": [p.tolist() for p in c.board_poses]}, indent=2))
    return out


def read_captures(folder: Path) -> Captures:
    folder = Path(folder)
    try:
        meta = json.loads((folder / "calibration.json").read_text())
    except FileNotFoundError:
        raise InputError(folder, "has no calibration.json (see `slamdesk simulate-calibration`)") from None
    except json.JSONDecodeError as e:
        raise InputError(folder / "calibration.json", f"is not valid JSON: {e.msg}", line=e.lineno) from None
    try:
        cam = CameraModel(**meta["camera"])
        angles = meta["angle_min"] + meta["angle_increment"] * np.arange(meta["beams"])
        board = Board(**meta["board"])
        images = []
        for name in meta["captures"]:
            img = cv2.imread(str(folder / name), cv2.IMREAD_COLOR)
            if img is None:
                raise InputError(folder / name, "cannot be read as an image")
            images.append(cv2.cvtColor(img, cv2.COLOR_BGR2RGB))
        with np.load(folder / "scans.npz") as z:
            ranges = z["ranges"]
    except KeyError as e:
        raise InputError(folder / "calibration.json", "a key is missing", field=str(e.args[0])) from None
    if ranges.shape != (len(images), len(angles)):
        raise InputError(folder / "scans.npz", f"ranges have shape {ranges.shape}; expected "
                         f"({len(images)} captures, {len(angles)} beams)", field="ranges")
    truth = None
    gt = folder / "ground_truth" / "extrinsic.json"
    if gt.is_file():
        truth = np.array(json.loads(gt.read_text())["T_base_camera"])
    return Captures(cam, np.array(meta["T_base_camera"]), np.array(meta["T_base_lidar"]), angles, meta["range_min"],
                    meta["range_max"], board, images, ranges, truth)
