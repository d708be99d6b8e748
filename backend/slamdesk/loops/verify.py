"""Geometric verification of a loop candidate: is node b's scan really at the place of node a?

1. A local map of the earlier pass: the scans of the nodes within `local_map_m` of trajectory
   around node a, at their current poses.
2. Scan matching of b's scan against it (slam/matcher.py): a brute-force window as wide as the
   drift may be, then hill climbing; the pose's covariance from the likelihood's spread.
3. Refinement by point-to-plane ICP (open3d) against the local map's points, with normals from
   each scan's neighbouring beams (open3d's own normals of a flat scan point up, DESIGN.md).
The result is the relative pose of b in a's frame, its information, and the evidence a reviewer
needs: match score, matched fraction, ICP fitness and RMSE, how far the match moved b."""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
import open3d as o3d

from ..config import LoopConfig, MapConfig, MatchConfig
from ..recording.model import ScanStream
from .. import se2
from ..slam.matcher import ScanMatcher
from ..slam.result import Node
from ..slam.uncertainty import scan_weak_direction


@dataclass
class LoopCandidate:
    node_a: int  # the earlier node
    node_b: int  # the later node
    delta: np.ndarray  # pose of b in a's frame
    information: np.ndarray  # 3x3
    method: str  # lidar | visual | manual
    status: str  # accepted (automatically) | pending
    match_score: float
    matched_fraction: float
    icp_fitness: float
    icp_rmse: float
    time_gap: float
    correction: float  # m: how far verification moved b from where the estimate had it
    image_score: float | None = None
    evidence: dict = field(default_factory=dict)


def scan_points(ranges: np.ndarray, cos_a: np.ndarray, sin_a: np.ndarray, sensor_pose: np.ndarray,
                max_gap: float = 0.25) -> tuple[np.ndarray, np.ndarray]:
    """The scan's points in the map frame and their in-plane normals (towards the sensor),
    from the neighbouring beams; points whose neighbours are missing or far are dropped."""
    x = ranges * cos_a
    y = ranges * sin_a
    p = np.stack([x, y], 1)
    prev, nxt = np.roll(p, 1, 0), np.roll(p, -1, 0)
    t = nxt - prev
    ok = np.isfinite(p).all(1) & np.isfinite(t).all(1)
    ok[0] = ok[-1] = False
    gap = np.maximum(np.linalg.norm(p - prev, axis=1), np.linalg.norm(nxt - p, axis=1))
    ok &= gap < np.maximum(max_gap, 0.05 * np.nan_to_num(ranges, nan=0.0))
    n = np.stack([-t[:, 1], t[:, 0]], 1)
    norm = np.linalg.norm(n, axis=1)
    ok &= norm > 1e-9
    p, n = p[ok], n[ok] / norm[ok, None]
    flip = (n * p).sum(1) > 0  # point the normals back at the sensor
    n[flip] *= -1
    c, s = math.cos(sensor_pose[2]), math.sin(sensor_pose[2])
    R = np.array([[c, -s], [s, c]])
    return p @ R.T + sensor_pose[:2], n @ R.T


class LoopVerifier:
    def __init__(self, scans: ScanStream, nodes: list[Node], cfg: LoopConfig, matching: MatchConfig, map_cfg: MapConfig,
                 weak_ranges: list[tuple[int, int]] | None = None):
        """`weak_ranges`: the (first, last) scans of the weak stretches (slam/uncertainty.py): a
        loop with both ends in them is never accepted automatically (ambiguity). `matching`: the
        scan matching's settings (slam.matching), which the loop's matches share."""
        self.scans, self.nodes, self.cfg = scans, nodes, cfg
        self.weak_ranges = list(weak_ranges or [])
        self.weak_information = matching.weak_information
        self.match_beams = scans.match_beams(matching.max_beams)
        self.max_free = min(map_cfg.max_free_range, scans.range_max)
        self.mount = se2.from_matrix(scans.T_base_sensor)
        self.angles = scans.angles()
        self.cos_a, self.sin_a = np.cos(self.angles), np.sin(self.angles)
        self.matcher = ScanMatcher(self.angles, self.mount, scans.range_max, matching, map_cfg,
                                   beams=scans.match_beams(matching.max_beams))
        self.poses = np.stack([n.pose for n in nodes])
        steps = np.hypot(*np.diff(self.poses[:, :2], axis=0).T)
        self.travelled = np.concatenate([[0.0], np.cumsum(steps)])
        self._map_of: tuple | None = None  # (node a, exclusion) of the local map built last
        self._map_nodes = 0
        self._target: o3d.geometry.PointCloud | None = None

    def local_map_nodes(self, a: int, exclude_after: float | None = None) -> np.ndarray:
        """Nodes within `local_map_m` of trajectory around node a."""
        s = self.travelled
        sel = np.flatnonzero(np.abs(s - s[a]) <= self.cfg.local_map_m)
        if exclude_after is not None:
            sel = sel[s[sel] < exclude_after]
        # one node per `local_map_step_m` of trajectory is enough to see every wall
        _, first = np.unique(np.floor(s[sel] / self.cfg.local_map_step_m), return_index=True)
        return sel[first]

    def _build(self, a: int, exclude_after: float | None) -> None:
        key = (a, exclude_after)
        if self._map_of == key:
            return
        self.matcher.clear()
        pts, nrm = [], []
        sel = self.local_map_nodes(a, exclude_after)
        self._map_nodes = len(sel)
        for i in sel:
            n = self.nodes[i]
            r = self.scans.scan(n.scan_index)
            self.matcher.add_scan(n.pose, r)
            own = self.scans.own_beams(n.scan_index)
            p, q = scan_points(r[own].astype(np.float64), self.cos_a[own], self.sin_a[own],
                               se2.compose(n.pose, self.mount))
            pts.append(p)
            nrm.append(q)
        P, Nn = np.concatenate(pts), np.concatenate(nrm)
        cloud = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(np.c_[P, np.zeros(len(P))]))
        cloud.normals = o3d.utility.Vector3dVector(np.c_[Nn, np.zeros(len(Nn))])
        self._target = cloud.voxel_down_sample(self.cfg.icp_voxel)
        self._map_of = key

    def ambiguity(self, a: int, b: int) -> str | None:
        """Why a match of node b's scan against the map around node a could be right in more than
        one place, or None: both ends in weak stretches (the map is loose at both), or b's scan
        leaves a direction of motion unfixed (a corridor's scan fits anywhere along the
        corridor, a row of identical bays at every bay)."""
        hits = []
        for i in (a, b):
            k = self.nodes[i].scan_index
            hits.append(next(((f, lst) for f, lst in self.weak_ranges if f <= k <= lst), None))
        if hits[0] is not None and hits[1] is not None:
            return (f"both ends lie in weak stretches of the map (scans {hits[0][0]}-{hits[0][1]} and "
                    f"{hits[1][0]}-{hits[1][1]})")
        w = scan_weak_direction(self.scans.scan(self.nodes[b].scan_index), self.cos_a, self.sin_a,
                                self.match_beams, self.max_free)
        if w is None:
            return "node b's scan has almost no returns"
        if w.information < self.weak_information:
            along = self.nodes[b].pose[2] + self.mount[2] + math.atan2(w.direction[1], w.direction[0])
            return (f"node b's scan does not fix the position along {math.degrees(along) % 180:.0f} degrees "
                    f"({w.information:.2f} beams): the match could slide along it")
        return None

    def implausible(self, a: int, b: int, correction: float) -> str | None:
        """Why a loop moves node b further than the map can have drifted, or None. The filter's
        map drifts by a small fraction of the distance walked; a loop that asks for more is a
        match at another place that looks the same (a second T junction, an identical office),
        or a map that has broken, and either way a reviewer should see it before it is used."""
        walked = float(self.travelled[b] - self.travelled[a])
        limit = self.cfg.accept_max_drift_floor_m + self.cfg.accept_max_drift_per_m * walked
        if correction <= limit:
            return None
        return (f"it would move node b {correction:.2f} m from where the map has it, more than the {limit:.2f} m "
                f"the map can have drifted over the {walked:.0f} m walked between the two")

    def unverified(self, a: int, b: int, method: str, image_score: float | None = None) -> LoopCandidate:
        """A candidate that scan matching could not confirm, for review: the relative pose of the
        current estimate, a weak information, no automatic acceptance."""
        na, nb = self.nodes[a], self.nodes[b]
        info = np.diag([1.0, 1.0, 1.0 / math.radians(10.0) ** 2])
        return LoopCandidate(a, b, se2.between(na.pose, nb.pose), info, method, "pending", 0.0, 0.0, 0.0, 0.0,
                             float(nb.timestamp - na.timestamp), 0.0, image_score,
                             {"verification": "failed: the scans do not match near the estimate",
                              "travelled_between_m": float(self.travelled[b] - self.travelled[a])})

    def verify(self, a: int, b: int, window_xy: float, window_theta_deg: float, method: str,
               image_score: float | None = None, initial: np.ndarray | None = None) -> LoopCandidate | None:
        """Match node b's scan against the local map around node a, searching around b's current
        pose (or `initial`). None when the scan finds too little of the map to be a candidate."""
        cfg = self.cfg
        na, nb = self.nodes[a], self.nodes[b]
        # the local map is the earlier pass only: never the stretch that leads up to b
        self._build(a, exclude_after=self.travelled[b] - cfg.min_travel_m / 2)
        rb = self.scans.scan(nb.scan_index)
        m = self.matcher.match(rb, nb.pose if initial is None else initial, window_xy, window_theta_deg)
        if m.matched_fraction < cfg.candidate_min_matched:
            return None
        # ICP, starting from the scan-match pose
        sensor = se2.compose(m.pose, self.mount)
        own = self.scans.own_beams(nb.scan_index)
        src_p, src_n = scan_points(rb[own].astype(np.float64), self.cos_a[own], self.sin_a[own], np.zeros(3))
        if len(src_p) < 3 or self._target is None or len(self._target.points) < 3:
            return None  # too few surfaces in the scan or the map to verify anything by ICP
        # how well the scan's walls pin down the position in every direction: the eigenvalues of
        # sum(n n^T) of its normals; a corridor's walls all face one way and leave the other free
        ev = np.linalg.eigvalsh(src_n.T @ src_n) if len(src_n) >= 3 else np.zeros(2)
        constraint = float(ev[0] / ev[1]) if ev[1] > 0 else 0.0
        src = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(np.c_[src_p, np.zeros(len(src_p))]))
        c, s = math.cos(sensor[2]), math.sin(sensor[2])
        T0 = np.eye(4)
        T0[:2, :2] = [[c, -s], [s, c]]
        T0[:2, 3] = sensor[:2]
        reg = o3d.pipelines.registration
        icp = reg.registration_icp(src, self._target, cfg.icp_max_distance, T0,
                                   reg.TransformationEstimationPointToPlane(),
                                   reg.ICPConvergenceCriteria(max_iteration=cfg.icp_iterations))
        T = icp.transformation
        icp_sensor = np.array([T[0, 3], T[1, 3], math.atan2(T[1, 0], T[0, 0])])
        icp_base = se2.compose(icp_sensor, se2.inverse(self.mount))
        d_icp = se2.between(m.pose, icp_base)
        # ICP is kept where it refines the match; a jump means it fell into another basin
        agrees = math.hypot(d_icp[0], d_icp[1]) <= cfg.icp_max_jump and abs(d_icp[2]) <= math.radians(cfg.icp_max_jump_deg)
        pose_b = icp_base if (agrees and icp.fitness > 0) else m.pose
        delta = se2.between(na.pose, pose_b)
        moved = se2.between(se2.between(na.pose, nb.pose), delta)
        # the matcher's covariance is the likelihood's spread, optimistic about systematic
        # error: floor it, so no loop edge claims more than the map can show
        cov = m.covariance + np.diag([cfg.sigma_floor_xy ** 2, cfg.sigma_floor_xy ** 2,
                                      math.radians(cfg.sigma_floor_deg) ** 2])
        # in a's frame: rotate the map-frame xy block by a's heading
        ca, sa = math.cos(na.pose[2]), math.sin(na.pose[2])
        R = np.array([[ca, sa, 0], [-sa, ca, 0], [0, 0, 1]])
        cov_a = R @ cov @ R.T
        info = np.linalg.inv(cov_a)
        sig = np.sqrt(np.linalg.eigvalsh(cov[:2, :2]).max())
        auto = (m.matched_fraction >= cfg.accept_matched and icp.fitness >= cfg.accept_icp_fitness
                and icp.inlier_rmse <= cfg.accept_icp_rmse and agrees and sig <= cfg.accept_max_sigma
                and constraint >= cfg.accept_min_constraint)
        ambiguous = self.ambiguity(a, b) if auto else None
        implausible = self.implausible(a, b, math.hypot(moved[0], moved[1])) if auto and ambiguous is None else None
        auto = auto and ambiguous is None and implausible is None
        return LoopCandidate(
            a, b, delta, 0.5 * (info + info.T), method, "accepted" if auto else "pending",
            float(m.score), float(m.matched_fraction), float(icp.fitness), float(icp.inlier_rmse),
            float(nb.timestamp - na.timestamp), float(math.hypot(moved[0], moved[1])), image_score,
            {"constraint_ratio": constraint, "window_xy": window_xy, "window_theta_deg": window_theta_deg, "sigma_xy": float(sig),
             "sigma_theta_deg": float(math.degrees(math.sqrt(cov[2, 2]))),
             "icp_agrees": bool(agrees), "icp_jump": float(math.hypot(d_icp[0], d_icp[1])),
             "rotation_change_deg": float(math.degrees(abs(moved[2]))),
             "travelled_between_m": float(self.travelled[b] - self.travelled[a]),
             "search_score": float(m.search_score), "match_pose": m.pose.tolist(), "local_map_nodes": self._map_nodes,
             **({"held_for_review": f"ambiguous: {ambiguous}", "ambiguous": ambiguous} if ambiguous else {}),
             **({"held_for_review": f"implausible: {implausible}", "implausible": implausible} if implausible else {})})
