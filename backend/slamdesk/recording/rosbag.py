"""ROS 1 (`.bag`) and ROS 2 (folder with metadata.yaml) bags, through the `rosbags` library.

Topics read: sensor_msgs/LaserScan and MultiEchoLaserScan (horizontal and vertical chosen by
topic name, as in the Cartographer backpack recordings: `horizontal_laser_2d`,
`vertical_laser_2d`), sensor_msgs/Image and CompressedImage (+ CameraInfo when present),
nav_msgs/Odometry, and /tf_static for the mounting transforms.
"""

from __future__ import annotations

import math
import shutil
import tempfile
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, cast

import numpy as np

from ..errors import InputError
from .paths import inside, slug
from .layouts import Layout, LayoutError, merge_layouts
from .model import Camera, CameraModel, Odometry, Recording, ScanStream

SCAN_TYPES = ("sensor_msgs/msg/LaserScan", "sensor_msgs/msg/MultiEchoLaserScan")
IMAGE_TYPES = ("sensor_msgs/msg/Image", "sensor_msgs/msg/CompressedImage")
ODOM_TYPE = "nav_msgs/msg/Odometry"
TF_TYPE = "tf2_msgs/msg/TFMessage"
INFO_TYPE = "sensor_msgs/msg/CameraInfo"


def looks_like_rosbag(path: Path) -> bool:
    if path.is_file() and path.suffix == ".bag":
        return True
    return path.is_dir() and (path / "metadata.yaml").is_file()


def _stamp(msg, fallback_ns: int) -> float:
    s = msg.header.stamp
    t = float(s.sec) + float(s.nanosec) * 1e-9
    return t if t > 0 else fallback_ns * 1e-9


def _yaw(q) -> float:
    return math.atan2(2.0 * (q.w * q.z + q.x * q.y), 1.0 - 2.0 * (q.y * q.y + q.z * q.z))


def _matrix(tr) -> np.ndarray:
    q = tr.rotation
    x, y, z, w = q.x, q.y, q.z, q.w
    T = np.eye(4)
    T[:3, :3] = [
        [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
        [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
        [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
    ]
    T[:3, 3] = [tr.translation.x, tr.translation.y, tr.translation.z]
    return T


class _TfTree:
    def __init__(self):
        self.parent: dict[str, tuple[str, np.ndarray]] = {}

    def add(self, parent: str, child: str, T: np.ndarray) -> None:
        self.parent[child.lstrip("/")] = (parent.lstrip("/"), T)

    def to_root(self, frame: str) -> tuple[str, np.ndarray]:
        """(root frame, T_root_frame)."""
        frame = frame.lstrip("/")
        T = np.eye(4)
        seen = set()
        while frame in self.parent and frame not in seen:
            seen.add(frame)
            p, Tp = self.parent[frame]
            T = Tp @ T
            frame = p
        return frame, T

    def lookup(self, base: str, frame: str) -> np.ndarray | None:
        """T_base_frame, or None if the two are not connected."""
        if not frame or not base:
            return None
        rb, Tb = self.to_root(base)
        rf, Tf = self.to_root(frame)
        if rb != rf:
            return None
        return np.linalg.inv(Tb) @ Tf


@dataclass
class _Scans:
    topic: str
    stamps: list[float] = field(default_factory=list)
    ranges: list[np.ndarray] = field(default_factory=list)
    meta: tuple | None = None
    frame: str = ""
    layouts: list = field(default_factory=list)  # each scan's own (layouts.py)


def _scan_ranges(msg, msgtype: str) -> np.ndarray:
    if msgtype.endswith("MultiEchoLaserScan"):
        # Nearest echo of each beam (what a single-echo scan would have reported).
        r = np.array([e.echoes[0] if len(e.echoes) else np.nan for e in msg.ranges], dtype=np.float32)
    else:
        r = np.asarray(msg.ranges, dtype=np.float32).copy()
    bad = ~np.isfinite(r) | (r < msg.range_min) | (r > msg.range_max)
    r[bad] = np.nan
    return r


def _pick_topics(path: Path, scan_topics: list[str], horizontal: str | None, vertical: str | None):
    for name, t in (("horizontal", horizontal), ("vertical", vertical)):
        if t is not None and t not in scan_topics:
            raise InputError(path, f"{name} topic {t!r} is not a laser scan topic of this bag "
                                   f"(laser topics: {', '.join(scan_topics) or 'none'})")
    if horizontal is None:
        named = [t for t in scan_topics if "horizontal" in t.lower()]
        rest = [t for t in scan_topics if t != vertical and "vertical" not in t.lower()]
        if len(named) == 1:
            horizontal = named[0]
        elif len(rest) == 1:
            horizontal = rest[0]
        else:
            raise InputError(path, "cannot tell which laser topic is the horizontal one "
                                   f"(laser topics: {', '.join(scan_topics) or 'none'}); name it with --horizontal-topic")
    if vertical is None:
        named = [t for t in scan_topics if "vertical" in t.lower() and t != horizontal]
        vertical = named[0] if len(named) == 1 else None
    return horizontal, vertical


def read_rosbag(path: str | Path, horizontal_topic: str | None = None, vertical_topic: str | None = None,
                image_dir: str | Path | None = None) -> Recording:
    from rosbags.highlevel import AnyReader, AnyReaderError
    from rosbags.typesys import Stores, get_typestore

    path = Path(path)
    if not path.exists():
        raise InputError(path, "does not exist")
    if path.is_dir():  # a ROS 2 bag: its files must be its own, not links to files elsewhere
        for f in path.iterdir():
            inside(path, f.name, path / "metadata.yaml")
    try:
        reader = AnyReader([path], default_typestore=get_typestore(Stores.ROS2_HUMBLE))
        reader.open()
    except (AnyReaderError, Exception) as e:  # rosbags raises several error types
        raise InputError(path, f"cannot be opened as a ROS bag: {e}") from None
    # without image_dir, the images go to a temporary folder of the reader's own: the caller
    # owns it once the recording is read, and it is removed if the read fails
    own = image_dir is None
    images = Path(tempfile.mkdtemp(prefix="slamdesk-bag-images-")) if image_dir is None else Path(image_dir)
    try:
        rec = _read(reader, path, horizontal_topic, vertical_topic, images)
    except BaseException as e:
        if own:
            shutil.rmtree(images, ignore_errors=True)
        if isinstance(e, InputError) or not isinstance(e, Exception):
            raise
        # a damaged bag: rosbags and the message decoders raise many kinds
        raise InputError(path, f"cannot be read as a ROS bag: {type(e).__name__}: {e}") from None
    finally:
        reader.close()
    if own and not any(images.iterdir()):
        images.rmdir()
    return rec


def _read(reader, path, horizontal_topic, vertical_topic, image_dir: Path) -> Recording:
    conns = reader.connections
    scan_topics = sorted({c.topic for c in conns if c.msgtype in SCAN_TYPES})
    if not scan_topics:
        raise InputError(path, "has no sensor_msgs/LaserScan or MultiEchoLaserScan topic")
    h_topic, v_topic = _pick_topics(path, scan_topics, horizontal_topic, vertical_topic)
    scans = {h_topic: _Scans(h_topic)}
    if v_topic:
        scans[v_topic] = _Scans(v_topic)
    image_topics = sorted({c.topic for c in conns if c.msgtype in IMAGE_TYPES})
    images: dict[str, list] = {t: [] for t in image_topics}
    infos: dict[str, Any] = {}  # a camera's CameraInfo message, by its namespace
    odo_t, odo_p, odo_child = [], [], ""
    tf = _TfTree()
    wanted = [c for c in conns if c.topic in scans or c.topic in images
              or c.msgtype in (ODOM_TYPE, INFO_TYPE) or c.topic == "/tf_static"]
    import cv2

    for idx, (conn, t_ns, raw) in enumerate(reader.messages(connections=wanted)):
        try:
            msg = reader.deserialize(raw, conn.msgtype)
        except Exception as e:
            raise InputError(path, f"message {idx} on {conn.topic} cannot be decoded: {e}", field=conn.topic) from None
        if conn.topic in scans:
            s = scans[conn.topic]
            r = _scan_ranges(msg, conn.msgtype)
            meta = (float(msg.angle_min), float(msg.angle_increment), float(msg.range_min), float(msg.range_max))
            if s.meta is None:
                s.meta, s.frame = meta, msg.header.frame_id
            s.layouts.append(Layout(meta[0], meta[1], r.shape[0]))
            t = _stamp(msg, t_ns)
            if s.stamps and t < s.stamps[-1]:
                raise InputError(path, f"scan {len(s.ranges)} has timestamp {t:.9f}, before the one "
                                       f"before it ({s.stamps[-1]:.9f})", field=conn.topic)
            s.stamps.append(t)
            s.ranges.append(r)
        elif conn.topic in images:
            k = len(images[conn.topic])
            stem = image_dir / slug(conn.topic, "image")
            stem.mkdir(parents=True, exist_ok=True)
            if conn.msgtype.endswith("CompressedImage"):
                ext = ".png" if "png" in msg.format.lower() else ".jpg"
                out = stem / f"{k:06d}{ext}"
                out.write_bytes(bytes(msg.data))
                shape = cv2.imdecode(np.frombuffer(bytes(msg.data), np.uint8), cv2.IMREAD_UNCHANGED)
                if shape is None:
                    raise InputError(path, f"image {k} cannot be decoded", field=conn.topic)
                hw = shape.shape[:2]
            else:
                img = _decode_raw_image(path, conn.topic, k, msg)
                out = stem / f"{k:06d}.png"
                cv2.imwrite(str(out), img)
                hw = img.shape[:2]
            images[conn.topic].append((_stamp(msg, t_ns), out, hw, msg.header.frame_id))
        elif conn.msgtype == ODOM_TYPE:
            p = msg.pose.pose
            odo_t.append(_stamp(msg, t_ns))
            odo_p.append((p.position.x, p.position.y, _yaw(p.orientation)))
            odo_child = odo_child or msg.child_frame_id
        elif conn.msgtype == INFO_TYPE:
            infos[conn.topic.rsplit("/", 1)[0]] = msg
        elif conn.topic == "/tf_static":
            for ts in msg.transforms:
                tf.add(ts.header.frame_id, ts.child_frame_id, _matrix(ts.transform))

    h = scans[h_topic]
    if not h.ranges:
        raise InputError(path, "has no messages on the horizontal laser topic", field=h_topic)
    base = odo_child or ("base_link" if "base_link" in tf.parent or any(p == "base_link" for p, _ in tf.parent.values()) else "")
    if not base:
        base = tf.to_root(h.frame)[0] if h.frame else ""
    notes = []

    def mount(frame: str) -> np.ndarray:
        T = tf.lookup(base, frame)
        if T is None:
            notes.append(f"no /tf_static transform from {base or '?'} to {frame or '?'}: identity used")
            return np.eye(4)
        return T

    def stream(s: _Scans) -> ScanStream:
        if s.meta is None:
            raise InputError(path, "has no LaserScan message with its angles and ranges", field=s.topic)
        _, _, rmin, rmax = s.meta
        try:
            ranges, a0, da, layouts, scan_layout = merge_layouts(s.layouts, s.ranges)
        except LayoutError as e:
            raise InputError(path, f"scan {e.index}: {e}", field=s.topic) from None
        return ScanStream(np.array(s.stamps, dtype=np.float64), ranges, a0, da, rmin, rmax,
                          T_base_sensor=mount(s.frame), frame_id=s.frame, layouts=layouts, scan_layout=scan_layout)

    horizontal = stream(h)
    vertical = stream(scans[v_topic]) if v_topic and scans[v_topic].ranges else None
    cameras = []
    for topic, rows in images.items():
        if not rows:
            continue
        hgt, wid = rows[0][2]
        ns = topic.rsplit("/", 1)[0]
        info = infos.get(ns)
        if info is not None:
            K = np.asarray(info.k, dtype=np.float64).reshape(3, 3)
            model = CameraModel("pinhole", int(info.width), int(info.height), K[0, 0], K[1, 1], K[0, 2], K[1, 2],
                                [float(d) for d in info.d])
        elif wid == 2 * hgt:
            model = CameraModel("equirectangular", wid, hgt)
        else:
            model = CameraModel("pinhole", wid, hgt)
            notes.append(f"{topic}: no CameraInfo, pinhole intrinsics unknown")
        cameras.append(Camera(
            name=slug(topic, "camera"),
            model=model,
            timestamps=np.array([r[0] for r in rows], dtype=np.float64),
            image_paths=[r[1] for r in rows],
            T_base_camera=mount(rows[0][3]),
        ))
    odometry = None
    if odo_t:
        order = np.argsort(np.array(odo_t), kind="stable")
        odometry = Odometry(np.array(odo_t)[order], np.array(odo_p, dtype=np.float64)[order])
    return Recording(
        name=path.stem,
        horizontal=horizontal,
        vertical=vertical,
        odometry=odometry,
        cameras=cameras,
        source_format="ros1-bag" if path.suffix == ".bag" else "ros2-bag",
        metadata={"horizontal_topic": h_topic, "vertical_topic": v_topic, "base_frame": base,
                  "image_topics": image_topics, "notes": notes},
    )


def _decode_raw_image(path, topic, k, msg) -> np.ndarray:
    enc = msg.encoding.lower()
    data = np.frombuffer(bytes(msg.data), dtype=np.uint16 if "16" in enc else np.uint8)
    ch = {"mono8": 1, "mono16": 1, "8uc1": 1, "16uc1": 1, "rgb8": 3, "bgr8": 3, "8uc3": 3,
          "rgba8": 4, "bgra8": 4}.get(enc)
    if ch is None:
        raise InputError(path, f"image {k}: encoding {msg.encoding!r} is not supported "
                               "(expected mono8, mono16, rgb8, bgr8, rgba8 or bgra8)", field=topic)
    step_px = msg.step // data.itemsize
    if msg.width <= 0 or msg.height <= 0 or step_px < msg.width * ch:
        raise InputError(path, f"image {k}: a row of {msg.width} pixels x {ch} channels does not fit its step of "
                               f"{msg.step} bytes", field=topic)
    if data.size < msg.height * step_px:
        raise InputError(path, f"image {k}: {data.size} values for {msg.height}x{msg.width}x{ch}", field=topic)
    img = data[: msg.height * step_px].reshape(msg.height, step_px)[:, : msg.width * ch]
    img = img.reshape(msg.height, msg.width, ch) if ch > 1 else img.reshape(msg.height, msg.width)
    import cv2

    if enc == "rgb8":
        img = cv2.cvtColor(cast(np.ndarray, img), cv2.COLOR_RGB2BGR)
    elif enc == "rgba8":
        img = cv2.cvtColor(cast(np.ndarray, img), cv2.COLOR_RGBA2BGRA)
    return np.ascontiguousarray(img)
