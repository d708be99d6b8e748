"""Keyframe nodes and the odometry edges between them, from a pose for every scan."""

from __future__ import annotations

import math

import numpy as np

from ..config import FilterConfig, KeyframeConfig
from .. import se2
from .rbpf import motion_sigmas
from .result import Node, OdometryEdge


def select_nodes(timestamps: np.ndarray, poses: np.ndarray, cfg: KeyframeConfig) -> list[Node]:
    """A node at the first scan, then whenever the rig has moved or turned past the thresholds."""
    nodes = [Node(0, 0, float(timestamps[0]), poses[0].copy())]
    last = poses[0]
    min_rot = math.radians(cfg.min_rotation_deg)
    for k in range(1, len(poses)):
        d = se2.between(last, poses[k])
        if math.hypot(d[0], d[1]) >= cfg.min_translation or abs(d[2]) >= min_rot:
            nodes.append(Node(len(nodes), k, float(timestamps[k]), poses[k].copy()))
            last = poses[k]
    if nodes[-1].scan_index != len(poses) - 1:  # the end of the trajectory is a node too
        k = len(poses) - 1
        nodes.append(Node(len(nodes), k, float(timestamps[k]), poses[k].copy()))
    return nodes


def motion_agrees(nodes: list[Node], motion: np.ndarray, cfg: KeyframeConfig) -> np.ndarray:
    """For each edge between consecutive nodes [len(nodes) - 1]: whether the nodes' poses and
    `motion` agree on the stretch around it (`edge_window_m`) within `edge_max_disagreement` of
    its length (all of them where that is None)."""
    if cfg.edge_max_disagreement is None:
        return np.ones(max(len(nodes) - 1, 0), bool)
    P = np.array([n.pose for n in nodes])
    M = motion[[n.scan_index for n in nodes]]
    s = np.r_[0.0, np.cumsum(np.hypot(*np.diff(P[:, :2], axis=0).T))]
    half = cfg.edge_window_m / 2
    out = np.zeros(max(len(nodes) - 1, 0), bool)
    for i in range(len(out)):
        j0 = int(np.searchsorted(s, s[i] - half))
        j1 = max(int(np.searchsorted(s, s[i + 1] + half, side="right")) - 1, i + 1)
        f, g = se2.between(P[j0], P[j1]), se2.between(M[j0], M[j1])
        length = max(s[j1] - s[j0], cfg.edge_window_m)
        out[i] = math.hypot(f[0] - g[0], f[1] - g[1]) <= cfg.edge_max_disagreement * length
    return out


def odometry_edges(nodes: list[Node], cfg: KeyframeConfig, motion: np.ndarray | None = None,
                   mean_where: np.ndarray | None = None, weak_axes: list[np.ndarray | None] | None = None,
                   wheels: np.ndarray | None = None, wheel_model: FilterConfig | None = None,
                   jumps: np.ndarray | None = None) -> list[OdometryEdge]:
    """Consecutive nodes joined by their relative pose: the nodes' own, or that of `motion`
    [N, 3] (a pose at every scan) between their scans, or, given `mean_where` [len(nodes) - 1]
    (motion_agrees), the mean of the two on the edges where it holds and the nodes' own
    elsewhere. Covariance grows with the motion; along `weak_axes[i]` (a unit vector
    in the first node's frame: the scans did not fix the motion along it) by
    `weak_edge_sigma_per_m` of it. Given `wheels` [N, 3] (wheel odometry at every scan), such
    an edge is fused with the wheels' relative motion under the filter's motion model
    (`wheel_model`: fuse_with_wheels): along the axis the scans left unfixed, the wheels measured the motion.
    Elsewhere the edge stays the scans' own: there the filter is as often more precise than
    the wheels as less (docs/slam.md). Where `jumps` [len(nodes) - 1] (sideways_jumps) holds, the
    edge's motion across the rig's heading is the wheels': there the filter jumped sideways back
    onto its map of an earlier pass, a loop's correction, which the graph spreads over the loop
    only if the edge leaves it out."""
    if wheels is not None and wheel_model is None:
        raise ValueError("odometry_edges: the wheels need the motion model they are weighed by (wheel_model)")
    if jumps is not None and wheels is None:
        raise ValueError("odometry_edges: where the filter jumped the edges take the wheels' motion (wheels)")
    edges = []
    for i, (a, b) in enumerate(zip(nodes[:-1], nodes[1:])):
        d = se2.between(a.pose, b.pose)
        if jumps is not None and wheels is not None and jumps[i]:
            d = np.array([d[0], se2.between(wheels[a.scan_index], wheels[b.scan_index])[1], d[2]])
        if motion is not None:
            m = se2.between(motion[a.scan_index], motion[b.scan_index])
            if mean_where is None:
                d = m
            elif mean_where[i]:
                d = np.array([(d[0] + m[0]) / 2, (d[1] + m[1]) / 2, d[2] + se2.wrap(m[2] - d[2]) / 2])
        dist = math.hypot(d[0], d[1])
        s_xy = cfg.odom_sigma_xy_base + cfg.odom_sigma_xy_per_m * dist
        s_th = math.radians(cfg.odom_sigma_theta_base_deg) + cfg.odom_sigma_theta_per_rad * abs(d[2])
        info = np.diag([1 / s_xy**2, 1 / s_xy**2, 1 / s_th**2])
        if weak_axes is not None and weak_axes[i] is not None:
            v = np.asarray(weak_axes[i], float)
            s_weak = cfg.odom_sigma_xy_base + cfg.weak_edge_sigma_per_m * dist
            R = np.array([[v[0], -v[1]], [v[1], v[0]]])
            info[:2, :2] = R @ np.diag([1 / s_weak**2, 1 / s_xy**2]) @ R.T
            if wheels is not None and wheel_model is not None:
                d, info = fuse_with_wheels(d, info, se2.between(wheels[a.scan_index], wheels[b.scan_index]), wheel_model)
        edges.append(OdometryEdge(a.index, b.index, d, info))
    return edges


def _wheel_variance_so_far(nodes: list[Node], wheels: np.ndarray, model: FilterConfig) -> np.ndarray:
    """The motion model's variance of the wheels' motion (along, across, heading) summed from the
    first node to each [len(nodes), 3]: a window's variance is the difference of two rows."""
    ks = [n.scan_index for n in nodes]
    var = np.square(np.array([motion_sigmas(se2.between(wheels[a], wheels[b]), model)
                              for a, b in zip(ks[:-1], ks[1:])]).reshape(-1, 3))
    return np.vstack([np.zeros(3), np.cumsum(var, axis=0)])


def wheel_disagreement(nodes: list[Node], wheels: np.ndarray, model: FilterConfig, short: int = 4,
                       long: int = 40) -> float:
    """How far the wheels' motion strays from the nodes', in units of the motion model's
    variance over the same stretch: over `short` edges at a time (about a metre) per axis
    (along, across, heading), and over `long` edges (about 10 m) in the length moved, where a
    wheel's scale error adds up (`model`: the filter's motion model). Each is the median of the windows' squared differences over the
    model's variance, divided by the median of a unit chi-square (0.455), so that wheels erring
    as the model says give 1; returns the largest. 0 with fewer than `short` edges."""
    ks = [n.scan_index for n in nodes]
    cum = _wheel_variance_so_far(nodes, wheels, model)
    out = 0.0
    for window in (short, long):
        z = []
        for i in range(0, len(ks) - window, window):
            f = se2.between(nodes[i].pose, nodes[i + window].pose)
            w = se2.between(wheels[ks[i]], wheels[ks[i + window]])
            v = cum[i + window] - cum[i]
            if window == short:
                z.append(np.square(se2.between(f, w)) / v)
            else:
                z.append([(math.hypot(f[0], f[1]) - math.hypot(w[0], w[1])) ** 2 / v[0]])
        if z:
            out = max(out, float(np.max(np.median(np.array(z), axis=0))) / 0.455)
    return out


def sideways_jumps(nodes: list[Node], wheels: np.ndarray, model: FilterConfig, spread: float, window: int = 4,
                   gate: float = 5.0) -> np.ndarray:
    """The edges between consecutive nodes [len(nodes) - 1] inside a stretch of `window` edges
    over which the nodes moved sideways (across the first one's heading) more than `gate` sigma
    away from the wheels (`wheels` [N, 3], at every scan), sigma being the wheels' own spread
    about the filter: `spread` (wheel_disagreement) times the motion model's variance (`model`).
    Wheels do not slip sideways, so there it is the filter that jumped: coming back to a place it
    mapped before, it matches its scans against that map, and the error it gathered since goes
    into a few updates (world 1010: 11 cm sideways in a metre, where the wheels went straight).
    Along the motion and in heading the two part for other reasons (a tyre's scale, the filter
    catching up along a corridor: world 1000), so only across it."""
    ks = [n.scan_index for n in nodes]
    out = np.zeros(max(len(nodes) - 1, 0), bool)
    if len(nodes) <= window or spread <= 0:
        return out
    cum = _wheel_variance_so_far(nodes, wheels, model)[:, 1]
    for i in range(len(nodes) - window):
        f = se2.between(nodes[i].pose, nodes[i + window].pose)
        w = se2.between(wheels[ks[i]], wheels[ks[i + window]])
        if abs(se2.between(w, f)[1]) > gate * math.sqrt(spread * (cum[i + window] - cum[i])):
            out[i:i + window] = True
    return out


def fuse_with_wheels(d: np.ndarray, info: np.ndarray, wheel_d: np.ndarray,
                     model: FilterConfig) -> tuple[np.ndarray, np.ndarray]:
    """An edge's relative pose `d` (information `info`) and the wheels' `wheel_d` over the same
    stretch, as one Gaussian: the information-weighted mean in d's tangent space, the sum of the
    informations. The wheels' covariance is the filter's motion model (GMapping's srr, srt, str,
    stt: rbpf.motion_sigmas): they weigh most along the motion, and little in heading, which
    they lose with every turn and metre."""
    sx, sy, sth = motion_sigmas(wheel_d, model)
    info_w = np.diag([1 / sx**2, 1 / sy**2, 1 / sth**2])
    total = info + info_w
    e = se2.between(d, wheel_d)  # the wheels' motion in the tangent space at d (small: one edge)
    step = np.linalg.solve(total, info_w @ e)
    return se2.compose(d, step), total
