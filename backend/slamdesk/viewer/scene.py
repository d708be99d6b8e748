"""What the viewer shows, read from the store as plain arrays (no viser here, so it is testable
alone): sub-maps as tinted RGBA images, the trajectory, nodes, graph edges by kind, landmarks,
targets, camera positions, and the cloud thinned to a level of detail in a local frame."""

from __future__ import annotations

import colorsys
import functools
from dataclasses import dataclass, field

import numpy as np

from ..cloud import Cloud
from ..errors import NotFound
from ..export.occupancy import OCCUPIED, UNKNOWN, occupancy_image
from ..store.recordings import cached_recording
from ..recording.model import interpolate_poses
from ..store import Store
from ..store import models as m
from ..store import repo

EDGE_COLOURS = {"odometry": (150, 150, 150), "accepted": (30, 160, 70), "pending": (240, 150, 0),
                "rejected": (210, 40, 40)}


@dataclass
class SubmapImage:
    index: int
    grey: np.ndarray  # [H, W] uint8 occupancy image (export.occupancy), row 0 at the top (largest y)
    colour: tuple[int, int, int] | None  # its walls' colour (None: black)
    centre: np.ndarray  # (x, y) of the image centre in the map frame
    size: tuple[float, float]  # metres (width, height)

    @property
    def rgba(self) -> np.ndarray:
        """[H, W, 4] uint8, made when it is drawn: an hour's 202 sub-maps are 777 MiB as RGBA,
        a quarter of it as the occupancy images kept."""
        return submap_rgba(self.grey, self.colour)


@dataclass
class SceneData:
    recording_id: int
    graph_version: int
    submaps: list[SubmapImage]
    timestamps: np.ndarray  # [N] every scan's time
    trajectory: np.ndarray  # [N, 3] every scan's pose
    nodes: np.ndarray  # [K, 3]
    edges: dict[str, np.ndarray]  # kind -> [E, 2, 3] segment end points
    landmarks: list[tuple[int, str, str, np.ndarray]]  # id, name, kind, xyz
    targets: list[tuple[str, str, np.ndarray]]  # name, role, xyz
    cameras: np.ndarray  # [C, 3] camera centres
    previous: tuple[int, np.ndarray, np.ndarray] | None = None  # the version before: (version, times, poses)
    cloud_tiles: "CloudTiles | None" = None  # the cloud for display, with level of detail
    cloud_total: int = 0
    cloud_full: Cloud | None = None  # for picking: every point, float64
    # the stretches the scans did not fix: (id, status, [M, 2] path in the current map)
    weak: list[tuple[int, str, np.ndarray]] = field(default_factory=list)


def submap_colour(k: int) -> tuple[int, int, int]:
    """A distinct colour per sub-map (golden-angle hues), as the paper's Fig. 4."""
    r, g, b = colorsys.hsv_to_rgb((k * 0.618034) % 1.0, 0.75, 0.85)
    return int(255 * r), int(255 * g), int(255 * b)


def submap_rgba(grey: np.ndarray, colour: tuple[int, int, int] | None) -> np.ndarray:
    """An occupancy image as RGBA: walls black (or in the sub-map's colour), free space faint,
    unknown transparent, so that sub-maps can be stacked."""
    out = np.zeros(grey.shape + (4,), np.uint8)
    wall = grey == OCCUPIED
    free = (grey != OCCUPIED) & (grey != UNKNOWN)
    out[free] = (255, 255, 255, 60)
    out[wall, :3] = colour if colour is not None else (0, 0, 0)
    out[wall, 3] = 255
    return out


def load_scene(store: Store, recording_id: int, coloured_submaps: bool = True, seed: int = 0) -> SceneData:
    with store.session() as s:
        repo.get_or_404(s, m.Recording, recording_id)
        cfg = repo.config_of_recording(s, recording_id)
        traj, t, poses = repo.latest_trajectory(s, recording_id)
        try:  # what the last optimisation changed (the first one: the SLAM trajectory before it)
            row, t_prev, p_prev = repo.trajectory_version(s, recording_id, below=traj.version)
            previous = (row.version, t_prev, p_prev)
        except NotFound:
            previous = None
        nodes = repo.load_nodes(s, recording_id)
        node_pose = {n.index: n.pose for n in nodes}
        subs = []
        for sm in repo.load_submaps(s, recording_id):
            img, origin = occupancy_image(sm.grid, cfg.map.occupied_threshold)
            res = cfg.map.resolution
            size = (img.shape[1] * res, img.shape[0] * res)
            centre = np.array([origin[0] + size[0] / 2, origin[1] + size[1] / 2])
            subs.append(SubmapImage(sm.index, img, submap_colour(sm.index) if coloured_submaps else None,
                                    centre, size))
        edges: dict[str, list] = {k: [] for k in EDGE_COLOURS}
        for e in repo.load_edges(s, recording_id, ("odometry",)):
            edges["odometry"].append((node_pose[e.node_from], node_pose[e.node_to]))
        for c in repo.loop_candidates(s, recording_id):
            if c.node_a in node_pose and c.node_b in node_pose:
                edges[c.status].append((node_pose[c.node_a], node_pose[c.node_b]))
        lms = [(lm.id, lm.name or f"landmark {lm.id}", lm.kind, np.array([lm.x, lm.y, 0.0]))
               for lm in repo.landmarks(s, recording_id)
               if lm.x is not None]
        pos = repo.target_positions(s, recording_id, nodes)
        tgs = [(tg.name, tg.role, xyz) for tg in repo.targets(s, recording_id) if (xyz := pos[tg.id]) is not None]
        weak = [(w.id, w.status, poses[w.first_scan:min(w.last_scan, len(poses) - 1) + 1, :2])
                for w in repo.load_weak_stretches(s, recording_id)]
        cloud_row = repo.newest_cloud(s, recording_id)
        cloud_path = store.local(cloud_row.path) if cloud_row is not None and cloud_row.num_points else None
    seg = {k: (np.array([[[a[0], a[1], 0.0], [b[0], b[1], 0.0]] for a, b in v]) if v else np.zeros((0, 2, 3)))
           for k, v in edges.items()}
    cams = np.zeros((0, 3))
    rec = cached_recording(store, recording_id)
    if rec.cameras:
        c = rec.cameras[0]
        inside = (c.timestamps >= t.min()) & (c.timestamps <= t.max())
        base = interpolate_poses(t, poses, c.timestamps[inside])
        T = np.asarray(c.T_base_camera)
        cams = np.c_[base[:, 0] + np.cos(base[:, 2]) * T[0, 3] - np.sin(base[:, 2]) * T[1, 3],
                     base[:, 1] + np.sin(base[:, 2]) * T[0, 3] + np.cos(base[:, 2]) * T[1, 3],
                     np.full(len(base), T[2, 3])]
    scene = SceneData(recording_id, traj.version, subs, t, poses, np.stack([n.pose for n in nodes]) if nodes
                      else np.zeros((0, 3)), seg, lms, tgs, cams, previous, weak=weak)
    if cloud_path is not None and cloud_path.is_file():
        cloud, scene.cloud_tiles = _cloud_and_tiles(str(cloud_path), cloud_path.stat().st_mtime_ns, seed)
        scene.cloud_full, scene.cloud_total = cloud, len(cloud)
    return scene


@functools.lru_cache(maxsize=1)
def _cloud_and_tiles(path: str, mtime_ns: int, seed: int) -> tuple[Cloud, "CloudTiles"]:
    """The cloud file read and tiled once: a landmark edit or a decision rebuilds the scene but
    leaves the cloud as it was (each optimisation writes a new file)."""
    cloud = Cloud.load(path)
    return cloud, tile_cloud(cloud, seed=seed)


# -- level of detail ----------------------------------------------------------------------------------
# The browser renders a few hundred thousand points smoothly; a building's cloud has tens of
# millions. The cloud is cut into square tiles on the floor plan, each tile's points shuffled so
# that any prefix of it is an even sample; a point budget is shared between the tiles by their
# distance from the eye (a tile twice as far looks a quarter as big, so it needs a quarter of the
# points for the same density on screen). The full cloud stays on the server for picking/exports.

@dataclass
class CloudTiles:
    origin: np.ndarray  # the local frame's origin in the map frame: float32 offsets keep mm steps
    size: float  # metres per tile side
    centres: np.ndarray  # [T, 3] map frame
    points: list[np.ndarray]  # per tile [n, 3] float32 relative to origin, in shuffled order
    colours: list[np.ndarray]  # per tile [n, 3] uint8; uncoloured points grey

    @property
    def counts(self) -> np.ndarray:
        return np.array([len(p) for p in self.points], np.int64)


def tile_cloud(cloud: Cloud, size: float = 8.0, seed: int = 0) -> CloudTiles:
    xyz = cloud.xyz
    origin = np.round(xyz.mean(axis=0), 1) if len(xyz) else np.zeros(3)
    if not len(xyz):
        return CloudTiles(origin, size, np.zeros((0, 3)), [], [])
    cell = np.floor((xyz[:, :2] - xyz[:, :2].min(axis=0)) / size).astype(np.int64)
    key = cell[:, 0] * (int(cell[:, 1].max()) + 1) + cell[:, 1]  # one integer per tile: a 1-D unique is fast
    _, tile_of, per_tile = np.unique(key, return_inverse=True, return_counts=True)
    order = np.random.default_rng(seed).permutation(len(xyz))
    by = tile_of[order]
    if len(per_tile) < 2**15:
        by = by.astype(np.int16)  # numpy's stable sort of 16-bit keys is a radix sort: linear
    order = order[np.argsort(by, kind="stable")]  # by tile, shuffled within each
    bounds = np.r_[0, np.cumsum(per_tile)]
    cols_all = cloud.rgb.copy()
    cols_all[~cloud.coloured] = (128, 128, 128)
    pts, cols, centres = [], [], []
    for k in range(len(bounds) - 1):
        idx = order[bounds[k]:bounds[k + 1]]
        pts.append((xyz[idx] - origin).astype(np.float32))
        cols.append(cols_all[idx])
        centres.append(xyz[idx].mean(axis=0))
    return CloudTiles(origin, size, np.array(centres), pts, cols)


def allocate_points(counts: np.ndarray, centres: np.ndarray, eye, budget: int, near: float = 8.0) -> np.ndarray:
    """Points to show per tile: every point if the whole cloud fits the budget; else each tile
    gets lam * count / max(d, near)^2 (capped at its count), lam chosen so the shares fill the
    budget. Without an eye (no camera yet), the same fraction of every tile."""
    counts = np.asarray(counts, np.int64)
    if counts.sum() <= budget:
        return counts.copy()
    if eye is None:
        w = np.ones(len(counts))
    else:
        d = np.linalg.norm(np.asarray(centres, float) - np.asarray(eye, float), axis=1)
        w = 1.0 / np.maximum(d, near) ** 2
    share = counts * w
    lo, hi = 0.0, float(budget / share.min()) if share.min() > 0 else 1e12
    for _ in range(60):  # bisection on lam: sum(min(count, lam * share)) = budget
        lam = 0.5 * (lo + hi)
        if np.minimum(counts, lam * share).sum() > budget:
            hi = lam
        else:
            lo = lam
    return np.minimum(counts, np.floor(lo * share)).astype(np.int64)


def pick(origin, direction, cloud: Cloud | None, max_distance: float = 0.05) -> tuple[np.ndarray, str]:
    """The point a click ray selects: the cloud point nearest the ray (within max_distance of
    it, the nearest to the eye among those), else the ray's hit on the ground plane z = 0.
    Returns (xyz, "cloud" | "ground")."""
    o = np.asarray(origin, np.float64)
    d = np.asarray(direction, np.float64)
    d = d / np.linalg.norm(d)
    if cloud is not None and len(cloud):
        v = cloud.xyz - o
        along = v @ d
        ahead = along > 0
        perp2 = np.einsum("ij,ij->i", v, v) - along ** 2
        near = ahead & (perp2 <= max_distance ** 2)
        if near.any():
            k = np.flatnonzero(near)[np.argmin(along[near])]
            return cloud.xyz[k].copy(), "cloud"
    if abs(d[2]) < 1e-9:
        raise ValueError("the click ray runs parallel to the ground")
    s = -o[2] / d[2]
    if s <= 0:
        raise ValueError("the click ray points away from the ground")
    return o + s * d, "ground"
