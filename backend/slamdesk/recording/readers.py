"""One entry point for every recording format: `read_recording(path)`."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from ..errors import InputError
from .carmen import looks_like_carmen, read_carmen
from .folder import is_recording_folder, read_recording_folder
from .model import Recording
from .rosbag import looks_like_rosbag, read_rosbag

FORMATS = ("carmen", "rosbag", "folder")
# what each reader can be told; `image_dir` is where a bag's images are written, so it is set by
# the import stage (a folder it owns), never by a request
FLAG_OPTIONS = ("line_odometry",)
OPTIONS = {"carmen": ("laser", "line_odometry"), "rosbag": ("horizontal_topic", "vertical_topic", "image_dir"), "folder": ()}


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
    if fmt not in FORMATS:
        raise InputError(path, f"unknown format {fmt!r}; expected one of {', '.join(FORMATS)}")
    for k, v in options.items():
        if k not in OPTIONS[fmt]:
            raise InputError(path, f"a {fmt} recording takes no option {k!r}; it takes: "
                                   f"{', '.join(OPTIONS[fmt]) or 'none'}", field=k)
        kind = (bool,) if k in FLAG_OPTIONS else (str, Path)
        if v is not None and not isinstance(v, kind):
            raise InputError(path, f"option {k!r} must be {'true or false' if k in FLAG_OPTIONS else 'text'}, "
                                   f"got {type(v).__name__}", field=k)
    if fmt == "carmen":
        rec = read_carmen(path, **options)
    elif fmt == "rosbag":
        rec = read_rosbag(path, **options)
    else:
        rec = read_recording_folder(path)
    check_recording(rec, Path(path))
    return rec


def check_recording(rec: Recording, path: Path) -> None:
    """What every reader's result must hold, whatever the format: finite times and geometry."""
    streams = [("horizontal", rec.horizontal)] + ([("vertical", rec.vertical)] if rec.vertical else [])
    for name, st in streams:
        t = np.asarray(st.timestamps)
        if t.ndim != 1 or len(t) == 0:
            raise InputError(path, f"the {name} stream has no scans", field=name)
        bad = np.flatnonzero(~np.isfinite(t))
        if len(bad):
            raise InputError(path, f"{name} scan {bad[0]} has a timestamp that is not finite ({t[bad[0]]})", field=name)
        geom = (st.angle_min, st.angle_increment, st.range_min, st.range_max)
        if not all(np.isfinite(geom)) or st.angle_increment == 0 or st.range_max <= 0:
            raise InputError(path, f"the {name} stream's angles or range limits are not usable: angle_min "
                                   f"{st.angle_min}, increment {st.angle_increment}, ranges {st.range_min}.."
                                   f"{st.range_max}", field=name)
        T = np.asarray(st.T_base_sensor, dtype=float)
        if T.shape != (4, 4) or not np.isfinite(T).all():
            raise InputError(path, f"the {name} LiDAR's mounting is not a finite 4x4 matrix", field=name)
        if np.asarray(st.ranges).ndim != 2:
            raise InputError(path, f"the {name} stream's ranges are not one row per scan", field=name)
    if rec.odometry is not None:
        o = rec.odometry
        if not (np.isfinite(o.timestamps).all() and np.isfinite(o.poses).all()):
            raise InputError(path, "the odometry has a pose or timestamp that is not finite", field="odometry")
    for cam in rec.cameras:
        if not np.isfinite(np.asarray(cam.timestamps, dtype=float)).all():
            raise InputError(path, f"camera {cam.name} has a timestamp that is not finite", field=cam.name)
