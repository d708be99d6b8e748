"""Keyframe nodes and the odometry edges between them, from a pose for every scan."""

from __future__ import annotations

import math

import numpy as np

from ..config import SlamConfig
from . import se2
from .result import Node, OdometryEdge


def select_nodes(timestamps: np.ndarray, poses: np.ndarray, cfg: SlamConfig) -> list[Node]:
    """A node at the first scan, then whenever the rig has moved or turned past the thresholds."""
    nodes = [Node(0, 0, float(timestamps[0]), poses[0].copy())]
    last = poses[0]
    min_rot = math.radians(cfg.node_min_rotation_deg)
    for k in range(1, len(poses)):
        d = se2.between(last, poses[k])
        if math.hypot(d[0], d[1]) >= cfg.node_min_translation or abs(d[2]) >= min_rot:
            nodes.append(Node(len(nodes), k, float(timestamps[k]), poses[k].copy()))
            last = poses[k]
    if nodes[-1].scan_index != len(poses) - 1:  # the end of the trajectory is a node too
        k = len(poses) - 1
        nodes.append(Node(len(nodes), k, float(timestamps[k]), poses[k].copy()))
    return nodes


def odometry_edges(nodes: list[Node], cfg: SlamConfig) -> list[OdometryEdge]:
    """Consecutive nodes joined by their relative pose; covariance grows with the motion."""
    edges = []
    for a, b in zip(nodes[:-1], nodes[1:]):
        d = se2.between(a.pose, b.pose)
        dist = math.hypot(d[0], d[1])
        s_xy = cfg.odom_sigma_xy_base + cfg.odom_sigma_xy_per_m * dist
        s_th = math.radians(cfg.odom_sigma_theta_base_deg) + cfg.odom_sigma_theta_per_rad * abs(d[2])
        info = np.diag([1 / s_xy**2, 1 / s_xy**2, 1 / s_th**2])
        edges.append(OdometryEdge(a.index, b.index, d, info))
    return edges
