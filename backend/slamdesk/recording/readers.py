"""One entry point for every recording format: `read_recording(path)`."""

from __future__ import annotations

from pathlib import Path

from ..errors import InputError
from .carmen import looks_like_carmen, read_carmen
from .folder import is_recording_folder, read_recording_folder
from .model import Recording
from .rosbag import looks_like_rosbag, read_rosbag

FORMATS = ("carmen", "rosbag", "folder")


def detect_format(path: str | Path) -> str:
    path = Path(path)
    if not path.exists():
        raise InputError(path, "does not exist")
    if is_recording_folder(path):
        return "folder"
    if looks_like_rosbag(path):
        return "rosbag"
    if path.is_file():
        if path.stat().st_size == 0:
            raise InputError(path, "file is empty")
        if looks_like_carmen(path):
            return "carmen"
    raise InputError(
        path,
        "unknown recording format: expected a CARMEN log (.clf/.log, plain, .gz or .bz2), "
        "a ROS 1 .bag, a ROS 2 bag folder (metadata.yaml) or a slamdesk recording folder (recording.json)",
    )


def read_recording(path: str | Path, fmt: str | None = None, **options) -> Recording:
    """Read any supported recording. Options go to the format's reader (e.g. `laser` for CARMEN,
    `horizontal_topic` / `vertical_topic` / `image_dir` for bags)."""
    fmt = fmt or detect_format(path)
    if fmt == "carmen":
        return read_carmen(path, **options)
    if fmt == "rosbag":
        return read_rosbag(path, **options)
    if fmt == "folder":
        return read_recording_folder(path)
    raise InputError(path, f"unknown format {fmt!r}; expected one of {', '.join(FORMATS)}")
