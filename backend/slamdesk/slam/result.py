"""What the slam stage produces (DESIGN.md `SlamResult`)."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from .grid import CountGrid
from .uncertainty import WeakStretch


@dataclass
class Node:
    index: int
    scan_index: int
    timestamp: float
    pose: np.ndarray  # (x, y, theta) of the base in the map frame
    submap_index: int | None = None


@dataclass
class OdometryEdge:
    node_from: int
    node_to: int
    delta: np.ndarray  # pose of node_to in node_from's frame
    information: np.ndarray  # 3x3, inverse covariance of delta


@dataclass
class Submap:
    index: int
    first_scan: int
    last_scan: int
    anchor_node: int
    grid: CountGrid


@dataclass
class SlamResult:
    method: str
    timestamps: np.ndarray  # [N] every horizontal scan
    poses: np.ndarray  # [N, 3] base pose at every scan, map frame
    nodes: list[Node] = field(default_factory=list)
    edges: list[OdometryEdge] = field(default_factory=list)
    submaps: list[Submap] = field(default_factory=list)
    stats: dict = field(default_factory=dict)  # e.g. the filter's updates and resamples
    weak_stretches: list[WeakStretch] = field(default_factory=list)  # where the scans did not fix the map
