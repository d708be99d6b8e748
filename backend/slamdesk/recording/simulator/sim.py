"""Simulate a survey: the rig walks the world's path; the horizontal and vertical LiDARs and the
panoramic camera are ray cast against the world (raycast.py); the result is a Recording with its
ground truth. Seeded: the same world and seed give the same bytes."""

from __future__ import annotations

import math
import tempfile
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Callable

import cv2
import numpy as np

from ... import se2
from ..model import Camera, CameraModel, GroundTruth, Odometry, Recording, ScanStream, Target
from . import raycast
from .textures import make_texture
from .world import LidarModel, World

TURN_RATE = math.radians(120.0)  # the rig turns in place at waypoints at this rate


@dataclass
class CompiledWorld:
    segs: np.ndarray  # [S, 6] x0 y0 x1 y1 zmin zmax
    seg_u0: np.ndarray  # [S] u at the segment's start (metres along its polyline)
    seg_app: np.ndarray
    cyls: np.ndarray  # [C, 5] cx cy r zmin zmax
    cyl_app: np.ndarray
    tops: np.ndarray  # [B, 6] cx cy hx hy yaw z
    top_app: np.ndarray
    ceiling: float  # 0: none
    floor_app: int
    ceiling_app: int
    textures: np.ndarray  # [A, 256, 256, 3]
    tile: np.ndarray  # [A, 2] metres per repeat (u, v)
    sky: np.ndarray


def compile_world(world: World, base_dir: Path | None = None) -> CompiledWorld:
    names = sorted(set(world.appearances) | {"wall", "furniture", "pillar", "floor", "ceiling"})
    idx = {n: i for i, n in enumerate(names)}
    apps = [world.appearance(n) for n in names]
    textures = np.stack([make_texture(a, base_dir) for a in apps])
    tile = np.array([a.tile_size for a in apps], np.float64)
    default_h = world.ceiling_height or 3.0
    segs, u0, sapp = [], [], []
    for w in world.walls:
        pts = list(w.points) + ([w.points[0]] if w.closed else [])
        h = w.height or default_h
        u = 0.0
        for a, b in zip(pts[:-1], pts[1:]):
            segs.append((a[0], a[1], b[0], b[1], 0.0, h))
            u0.append(u)
            sapp.append(idx[w.appearance])
            u += math.dist(a, b)
    tops, tapp = [], []
    for box in world.boxes:
        c, s = math.cos(math.radians(box.yaw_deg)), math.sin(math.radians(box.yaw_deg))
        hx, hy = box.size[0] / 2, box.size[1] / 2
        corners = [(box.center[0] + c * x - s * y, box.center[1] + s * x + c * y)
                   for x, y in ((-hx, -hy), (hx, -hy), (hx, hy), (-hx, hy), (-hx, -hy))]
        u = 0.0
        for p, q in zip(corners[:-1], corners[1:]):
            segs.append((p[0], p[1], q[0], q[1], 0.0, box.size[2]))
            u0.append(u)
            sapp.append(idx[box.appearance])
            u += math.dist(p, q)
        tops.append((box.center[0], box.center[1], hx, hy, math.radians(box.yaw_deg), box.size[2]))
        tapp.append(idx[box.appearance])
    for r in world.roofs:
        tops.append((r.center[0], r.center[1], r.size[0] / 2, r.size[1] / 2, math.radians(r.yaw_deg), r.z))
        tapp.append(idx[r.appearance])
    cyls = [(c.center[0], c.center[1], c.radius, 0.0, c.height or default_h) for c in world.cylinders]
    return CompiledWorld(
        segs=np.array(segs, np.float64).reshape(-1, 6), seg_u0=np.array(u0, np.float64),
        seg_app=np.array(sapp, np.int64), cyls=np.array(cyls, np.float64).reshape(-1, 5),
        cyl_app=np.array([idx[c.appearance] for c in world.cylinders], np.int64),
        tops=np.array(tops, np.float64).reshape(-1, 6), top_app=np.array(tapp, np.int64),
        ceiling=float(world.ceiling_height or 0.0), floor_app=idx[world.floor_appearance],
        ceiling_app=idx[world.ceiling_appearance], textures=textures, tile=tile,
        sky=np.array(world.sky_colour, np.float64))


def _within(cw: CompiledWorld, origins: np.ndarray, reach: float) -> CompiledWorld:
    """The world with only the walls and pillars whose bounding box comes within `reach` of the
    origins' bounding box: a ray that stops at `reach` cannot hit the others, so its hits are the
    same, and a LiDAR's cost stays that of the walls around it in a district of any size (the
    hits' indices then number the kept walls: for ranges only)."""
    lo, hi = origins[:, :2].min(axis=0) - reach, origins[:, :2].max(axis=0) + reach
    sg = cw.segs
    keep = ((np.maximum(sg[:, 0], sg[:, 2]) >= lo[0]) & (np.minimum(sg[:, 0], sg[:, 2]) <= hi[0])
            & (np.maximum(sg[:, 1], sg[:, 3]) >= lo[1]) & (np.minimum(sg[:, 1], sg[:, 3]) <= hi[1]))
    cy = cw.cyls
    near = ((cy[:, 0] + cy[:, 2] >= lo[0]) & (cy[:, 0] - cy[:, 2] <= hi[0])
            & (cy[:, 1] + cy[:, 2] >= lo[1]) & (cy[:, 1] - cy[:, 2] <= hi[1]))
    if keep.all() and near.all():
        return cw
    return replace(cw, segs=np.ascontiguousarray(sg[keep]), seg_u0=np.ascontiguousarray(cw.seg_u0[keep]),
                   seg_app=cw.seg_app[keep], cyls=np.ascontiguousarray(cy[near]), cyl_app=cw.cyl_app[near])


def cast(cw: CompiledWorld, origins: np.ndarray, dirs: np.ndarray, max_t: float = 1e4):
    return raycast.cast(np.ascontiguousarray(origins, np.float64), np.ascontiguousarray(dirs, np.float64),
                        cw.segs, cw.seg_u0, cw.cyls, cw.tops, cw.ceiling, max_t)


def shade(cw: CompiledWorld, dirs: np.ndarray, hit, brightness: float = 1.0, noise_bank: np.ndarray | None = None,
          noise_offset: int = 0) -> np.ndarray:
    """RGB uint8 [R, 3] of the surfaces the rays hit (sky where none)."""
    t, kind, index, u, v = hit
    bank = np.zeros(1) if noise_bank is None else noise_bank
    return raycast.shade(np.ascontiguousarray(dirs, np.float64), kind, index, u, v, cw.segs, cw.seg_app, cw.cyls,
                         cw.cyl_app, cw.top_app, cw.floor_app, cw.ceiling_app, cw.textures, cw.tile, cw.sky,
                         float(brightness), bank, int(noise_offset))


# -- the rig's motion ---------------------------------------------------------------------------

@dataclass
class Motion:
    """Piecewise motion: straight legs at the path speed, turns in place at waypoints, pauses."""

    starts: np.ndarray  # [K] phase start times (relative)
    ends: np.ndarray
    p0: np.ndarray  # [K, 3] pose at the phase start
    p1: np.ndarray  # [K, 3] pose at the phase end (theta unwrapped)

    @property
    def duration(self) -> float:
        return float(self.ends[-1])

    def poses(self, t: np.ndarray) -> np.ndarray:
        k = np.clip(np.searchsorted(self.starts, t, side="right") - 1, 0, len(self.starts) - 1)
        span = np.maximum(self.ends[k] - self.starts[k], 1e-12)
        f = np.clip((t - self.starts[k]) / span, 0.0, 1.0)[:, None]
        p = self.p0[k] + f * (self.p1[k] - self.p0[k])
        p[:, 2] = se2.wrap(p[:, 2])
        return p


def plan_motion(world: World) -> Motion:
    wp = [np.array(p, float) for p in world.path.waypoints]
    pauses: dict[int, float] = {}
    for p in world.path.pauses:
        pauses[p.waypoint] = pauses.get(p.waypoint, 0.0) + p.seconds
    starts, ends, p0, p1 = [], [], [], []
    t = 0.0
    d0 = wp[1] - wp[0]
    heading = math.atan2(d0[1], d0[0])

    def add(duration, a, b):
        nonlocal t
        starts.append(t)
        ends.append(t + duration)
        p0.append(a)
        p1.append(b)
        t += duration

    for i in range(len(wp)):
        if i in pauses:
            pose = np.array([wp[i][0], wp[i][1], heading])
            add(pauses[i], pose, pose)
        if i == len(wp) - 1:
            break
        d = wp[i + 1] - wp[i]
        new_heading = math.atan2(d[1], d[0])
        turn = float(se2.wrap(new_heading - heading))
        if abs(turn) > 1e-9:
            add(abs(turn) / TURN_RATE, np.array([wp[i][0], wp[i][1], heading]),
                np.array([wp[i][0], wp[i][1], heading + turn]))
            heading = heading + turn
        length = float(np.hypot(*d))
        add(length / world.path.speed, np.array([wp[i][0], wp[i][1], heading]),
            np.array([wp[i + 1][0], wp[i + 1][1], heading]))
    return Motion(np.array(starts), np.array(ends), np.array(p0), np.array(p1))


def _rot_z(th: np.ndarray) -> np.ndarray:
    c, s = np.cos(th), np.sin(th)
    R = np.zeros((len(th), 3, 3))
    R[:, 0, 0], R[:, 0, 1], R[:, 1, 0], R[:, 1, 1], R[:, 2, 2] = c, -s, s, c, 1.0
    return R


def world_from_base(poses: np.ndarray) -> np.ndarray:
    """[N, 4, 4] T_world_base of planar poses (the base on the floor)."""
    T = np.zeros((len(poses), 4, 4))
    T[:, :3, :3] = _rot_z(poses[:, 2])
    T[:, 0, 3], T[:, 1, 3], T[:, 3, 3] = poses[:, 0], poses[:, 1], 1.0
    return T


# The vertical LiDAR: the horizontal model turned so that its scan plane is the base's y-z plane
# (across the direction of travel): sensor x = base z (up), sensor y = base y (left).
R_BASE_VERTICAL = np.array([[0.0, 0.0, -1.0], [0.0, 1.0, 0.0], [1.0, 0.0, 0.0]])


def mount(xyz, R=np.eye(3)) -> np.ndarray:
    T = np.eye(4)
    T[:3, :3] = R
    T[:3, 3] = xyz
    return T


def scan_lidar(cw: CompiledWorld, T_wb: np.ndarray, T_bs: np.ndarray, model: LidarModel,
               rng: np.random.Generator, chunk: int = 256) -> tuple[np.ndarray, float, float]:
    """Ranges [N, B] float32 (NaN: no return) of a 2D LiDAR at the base poses T_wb [N, 4, 4]."""
    fov = math.radians(model.fov_deg)
    a0, da = -fov / 2, fov / (model.beams - 1)
    ang = a0 + da * np.arange(model.beams)
    d_s = np.stack([np.cos(ang), np.sin(ang), np.zeros_like(ang)], 1)  # sensor frame
    out = np.empty((len(T_wb), model.beams), np.float32)
    max_t = model.range_max * 2
    for c0 in range(0, len(T_wb), chunk):
        T = T_wb[c0:c0 + chunk] @ T_bs
        dirs = np.einsum("nij,bj->nbi", T[:, :3, :3], d_s).reshape(-1, 3)
        origins = np.repeat(T[:, :3, 3], model.beams, axis=0)
        t, kind, *_ = cast(_within(cw, T[:, :3, 3], max_t), origins, dirs, max_t)
        r = t + rng.normal(0.0, model.range_noise, t.shape)
        r[(t > model.range_max) | (r < model.range_min) | (rng.random(t.shape) < model.dropout)] = np.nan
        out[c0:c0 + chunk] = r.reshape(-1, model.beams)
    return out, a0, da


def panorama_dirs(width: int, height: int) -> np.ndarray:
    """Unit rays [H*W, 3] in the camera frame (x forward, y left, z up) of an equirectangular
    image: column c at longitude pi - 2 pi (c + 0.5) / W (the centre column looks forward, the
    left half of the image is to the left), row r at latitude pi/2 - pi (r + 0.5) / H."""
    lon = np.pi - 2 * np.pi * (np.arange(width) + 0.5) / width
    lat = np.pi / 2 - np.pi * (np.arange(height) + 0.5) / height
    LON, LAT = np.meshgrid(lon, lat)
    return np.stack([np.cos(LAT) * np.cos(LON), np.cos(LAT) * np.sin(LON), np.sin(LAT)], -1).reshape(-1, 3)


def render_panorama(cw: CompiledWorld, T_wc: np.ndarray, width: int, height: int, brightness: float = 1.0,
                    noise: float = 0.0, rng: np.random.Generator | None = None,
                    noise_bank: np.ndarray | None = None) -> np.ndarray:
    """RGB uint8 [H, W, 3] seen from the camera pose T_wc (its z axis up: the rig stays level,
    so every image column is one azimuth, which raycast.cast_panorama exploits)."""
    if abs(T_wc[2, 2] - 1.0) > 1e-9:
        raise ValueError("the panorama renderer needs a level camera (z axis up)")
    yaw = math.atan2(T_wc[1, 0], T_wc[0, 0])
    lon = np.pi - 2 * np.pi * (np.arange(width) + 0.5) / width + yaw
    lat = np.pi / 2 - np.pi * (np.arange(height) + 0.5) / height
    col_dirs = np.stack([np.cos(lon), np.sin(lon)], 1)
    hit = raycast.cast_panorama(np.ascontiguousarray(T_wc[:3, 3], np.float64), col_dirs, np.tan(lat), cw.segs,
                                cw.seg_u0, cw.cyls, cw.tops, cw.ceiling, 1e4)
    # the 3D ray of each pixel, for the shading
    cl = np.cos(lat)[:, None]
    dirs = np.empty((height, width, 3))
    dirs[..., 0] = cl * col_dirs[None, :, 0]
    dirs[..., 1] = cl * col_dirs[None, :, 1]
    dirs[..., 2] = np.sin(lat)[:, None]
    rays = dirs.reshape(-1, 3)
    hit = tuple(a.reshape(-1) for a in hit)
    bank, offset = None, 0
    if noise > 0 and rng is not None:
        bank = noise_bank if noise_bank is not None else rng.normal(0.0, noise, 1 << 16)
        offset = int(rng.integers(0, bank.shape[0]))
    return shade(cw, rays, hit, brightness, bank, offset).reshape(height, width, 3)


# The pinhole camera's optical frame (x right, y down, z forward) in the base frame (x forward,
# y left, z up): its columns are the optical axes.
R_BASE_OPTICAL = np.array([[0.0, 0.0, 1.0], [-1.0, 0.0, 0.0], [0.0, -1.0, 0.0]])


def pinhole_model(cam) -> CameraModel:
    f = cam.width / 2 / math.tan(math.radians(cam.fov_deg) / 2)
    return CameraModel("pinhole", cam.width, cam.height, f, f, (cam.width - 1) / 2, (cam.height - 1) / 2,
                       list(cam.distortion))


def pinhole_dirs(model: CameraModel) -> np.ndarray:
    """Unit rays [H*W, 3] in the optical frame through every pixel centre of a distorted pinhole
    image (the distortion undone by OpenCV)."""
    u, v = np.meshgrid(np.arange(model.width, dtype=np.float64), np.arange(model.height, dtype=np.float64))
    K = np.array([[model.fx, 0, model.cx], [0, model.fy, model.cy], [0, 0, 1]])
    pts = cv2.undistortPoints(np.stack([u.ravel(), v.ravel()], 1)[:, None, :], K, np.array(model.distortion),
                              criteria=(cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 40, 1e-10))
    d = np.c_[pts.reshape(-1, 2), np.ones(u.size)]
    return d / np.linalg.norm(d, axis=1, keepdims=True)


def render_pinhole(cw: CompiledWorld, T_wc: np.ndarray, dirs_optical: np.ndarray, model: CameraModel,
                   brightness: float = 1.0, bank: np.ndarray | None = None, offset: int = 0) -> np.ndarray:
    """RGB uint8 [H, W, 3] seen by a pinhole camera at T_wc (its optical frame)."""
    dirs = dirs_optical @ T_wc[:3, :3].T
    origins = np.broadcast_to(T_wc[:3, 3], dirs.shape)
    hit = cast(cw, origins, dirs)
    return shade(cw, dirs, hit, brightness, bank, offset).reshape(model.height, model.width, 3)


def _timestamps(start: float, duration: float, rate: float, jitter: float, rng) -> np.ndarray:
    n = int(duration * rate) + 1
    t = start + np.arange(n) / rate + rng.normal(0.0, jitter, n)
    return np.maximum.accumulate(t)  # jitter never reorders


def _brightness(world: World, t_rel: np.ndarray) -> np.ndarray:
    b = np.ones_like(t_rel)
    for ch in sorted(world.lighting, key=lambda c: c.after_s):
        b[t_rel >= ch.after_s] = ch.brightness
    return b


def simulate(world: World, seed: int = 0, image_dir: Path | None = None, base_dir: Path | None = None,
             duration: float | None = None, progress: Callable[[float, str], None] | None = None) -> Recording:
    report = progress or (lambda f, m: None)
    rng = np.random.default_rng(seed)
    rig = world.rig
    cw = compile_world(world, base_dir)
    motion = plan_motion(world)
    T_total = min(duration, motion.duration) if duration else motion.duration
    t0 = rig.start_time
    # horizontal LiDAR
    h = rig.horizontal
    th = _timestamps(t0, T_total, h.rate_hz, rig.timestamp_jitter_s, rng)
    poses_h = motion.poses(th - t0)
    T_bh = mount(rig.horizontal_mount_xyz)
    report(0.02, f"horizontal LiDAR: {len(th)} scans")
    rh, a0, da = scan_lidar(cw, world_from_base(poses_h), T_bh, h, rng)
    horizontal = ScanStream(th, rh, a0, da, h.range_min, h.range_max, T_bh, "horizontal_laser")
    vertical = None
    if rig.vertical is not None:
        v = rig.vertical
        tv = _timestamps(t0 + 0.5 / v.rate_hz, T_total - 0.5 / v.rate_hz, v.rate_hz, rig.timestamp_jitter_s, rng)
        T_bv = mount(rig.vertical_mount_xyz, R_BASE_VERTICAL)
        report(0.1, f"vertical LiDAR: {len(tv)} scans")
        rv, a0v, dav = scan_lidar(cw, world_from_base(motion.poses(tv - t0)), T_bv, v, rng)
        vertical = ScanStream(tv, rv, a0v, dav, v.range_min, v.range_max, T_bv, "vertical_laser")
    cameras = []
    if rig.camera is not None:
        cam = rig.camera
        tc = _timestamps(t0 + 0.1, T_total - 0.1, cam.rate_hz, rig.timestamp_jitter_s, rng)
        T_bc = mount(cam.mount_xyz)
        T_wc = world_from_base(motion.poses(tc - t0)) @ T_bc
        bright = _brightness(world, tc - t0)
        image_dir = Path(image_dir or tempfile.mkdtemp(prefix="slamdesk-sim-"))
        image_dir.mkdir(parents=True, exist_ok=True)
        bank = rng.normal(0.0, cam.noise, 1 << 16) if cam.noise > 0 else None
        paths = []
        for k in range(len(tc)):
            img = render_panorama(cw, T_wc[k], cam.width, cam.height, bright[k], cam.noise, rng, bank)
            p = image_dir / f"pano_{k:06d}.jpg"
            cv2.imwrite(str(p), cv2.cvtColor(img, cv2.COLOR_RGB2BGR), [cv2.IMWRITE_JPEG_QUALITY, 92])
            paths.append(p)
            if k % 10 == 0:
                report(0.2 + 0.75 * k / len(tc), f"panorama {k + 1}/{len(tc)}")
        cameras.append(Camera("panorama", CameraModel("equirectangular", cam.width, cam.height), tc, paths, T_bc))
    if rig.front_camera is not None:
        fc = rig.front_camera
        model = pinhole_model(fc)
        dirs = pinhole_dirs(model)
        tf = _timestamps(t0 + 0.05, T_total - 0.1, fc.rate_hz, rig.timestamp_jitter_s, rng)
        T_bf = mount(fc.mount_xyz, R_BASE_OPTICAL)
        T_wf = world_from_base(motion.poses(tf - t0)) @ T_bf
        bright = _brightness(world, tf - t0)
        image_dir = Path(image_dir or tempfile.mkdtemp(prefix="slamdesk-sim-"))
        front_dir = image_dir / "front"
        front_dir.mkdir(parents=True, exist_ok=True)
        bank = rng.normal(0.0, fc.noise, 1 << 16) if fc.noise > 0 else None
        paths = []
        for k in range(len(tf)):
            img = render_pinhole(cw, T_wf[k], dirs, model, bright[k], bank, int(rng.integers(0, 1 << 16)))
            p = front_dir / f"front_{k:06d}.jpg"
            cv2.imwrite(str(p), cv2.cvtColor(img, cv2.COLOR_RGB2BGR), [cv2.IMWRITE_JPEG_QUALITY, 92])
            paths.append(p)
            if k % 10 == 0:
                report(0.95, f"front view {k + 1}/{len(tf)}")
        cameras.append(Camera("front", model, tf, paths, T_bf))
    odometry = None
    if rig.odometry:
        odometry = Odometry(th.copy(), _drifting_odometry(poses_h, rig, rng))
    targets = [Target(t.id, t.x, t.y, t.z) for t in world.targets]
    report(1.0, "done")
    return Recording(
        name=world.name, horizontal=horizontal, vertical=vertical, odometry=odometry, cameras=cameras,
        ground_truth=GroundTruth(th.copy(), poses_h, targets), source_format="simulator",
        metadata={"world": world.name, "seed": seed, "duration_s": T_total})


def _drifting_odometry(poses: np.ndarray, rig, rng) -> np.ndarray:
    d = se2.between(poses[:-1], poses[1:])
    dist = np.hypot(d[:, 0], d[:, 1])
    s_t, s_r = rig.odometry_noise
    d[:, 0] *= 1 + rng.normal(0, s_t, len(d)) / np.sqrt(np.maximum(dist, 1e-6)) * np.sqrt(dist)
    d[:, 2] += rng.normal(0, s_r, len(d)) * np.abs(d[:, 2]) + math.radians(rig.odometry_drift_deg_per_m) * dist
    out = np.zeros_like(poses)
    out[0] = poses[0]
    for k in range(len(d)):
        out[k + 1] = se2.compose(out[k], d[k])
    return out


def write_simulation(world: World, out: Path, seed: int = 0, base_dir: Path | None = None,
                     duration: float | None = None, progress: Callable[[float, str], None] | None = None) -> Path:
    """Simulate and write the native recording folder, with ground_truth/ (trajectory.tum,
    targets.csv) and the world file used."""

    from ..folder import write_recording_folder

    out = Path(out)
    with tempfile.TemporaryDirectory(prefix="slamdesk-sim-") as tmp:
        rec = simulate(world, seed, Path(tmp) / "images", base_dir, duration, progress)
        write_recording_folder(rec, out)
    (out / "ground_truth" / "world.json").write_text(world.model_dump_json(indent=2))
    return out
