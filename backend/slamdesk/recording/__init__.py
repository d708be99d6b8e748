"""Recordings and their readers (CARMEN logs, ROS bags, the native folder)."""

from .model import (
    Camera,
    CameraModel,
    GroundTruth,
    Odometry,
    Recording,
    ScanStream,
    Target,
    interpolate_poses,
    odometry_at_scans,
)
from .readers import read_recording, detect_format

__all__ = [
    "Camera",
    "CameraModel",
    "GroundTruth",
    "Odometry",
    "Recording",
    "ScanStream",
    "Target",
    "interpolate_poses",
    "odometry_at_scans",
    "read_recording",
    "detect_format",
]
