"""Sub-maps: stretches of the trajectory, each with its own occupancy counts."""

from __future__ import annotations

import math
from typing import Callable

import numpy as np

from ..config import MapConfig
from ..recording.model import ScanStream
from .. import se2
from .grid import CountGrid, GridSpec, PackedGrid, integrate_scans
from .result import Node, Submap


def grid_spec(cfg: MapConfig) -> GridSpec:
    return GridSpec(cfg.resolution, cfg.grid_size, cfg.tile_size)


def split_nodes(nodes: list[Node], length_m: float) -> list[list[Node]]:
    """Consecutive runs of nodes, each covering about `length_m` of trajectory."""
    groups, cur, travelled = [], [nodes[0]], 0.0
    for a, b in zip(nodes[:-1], nodes[1:]):
        travelled += math.hypot(*(b.pose[:2] - a.pose[:2]))
        cur.append(b)
        if travelled >= length_m:
            groups.append(cur)
            cur, travelled = [b], 0.0  # consecutive sub-maps share their boundary node
    if len(cur) > 1 or not groups:
        groups.append(cur)
    return groups


def build_submaps(scans: ScanStream, nodes: list[Node], cfg: MapConfig,
                  progress: Callable[[float, str], None] | None = None, previous: list[Submap] | None = None,
                  unmoved: set[int] | None = None) -> list[Submap]:
    """Render one sub-map per stretch of nodes from the nodes' scans at the nodes' poses.

    Sets each node's `submap_index` (the sub-map it starts in). Each is packed as soon as it is
    rendered: only one is ever held as counts. A stretch that one of `previous` (rendered at the
    nodes' earlier poses) covered, first scan to last, whose nodes are all `unmoved` (indices),
    keeps that sub-map's grid: a re-optimisation after a review moves a few sub-maps' nodes."""
    spec = grid_spec(cfg)
    kept = {(sm.first_scan, sm.last_scan): sm.grid for sm in previous or [] if sm.grid.spec == spec}
    unmoved = unmoved or set()
    mount = se2.from_matrix(scans.T_base_sensor)
    angles = scans.angles()
    groups = split_nodes(nodes, cfg.submap_length_m)
    out = []
    for k, group in enumerate(groups):
        idx = np.array([n.scan_index for n in group])
        grid = kept.get((int(idx[0]), int(idx[-1])))
        if grid is None or not all(n.index in unmoved for n in group):
            sensor = se2.compose(np.stack([n.pose for n in group]), mount)
            grid = PackedGrid.of(integrate_scans(spec, sensor, scans.scans(idx), angles, cfg.max_free_range,
                                                 CountGrid(spec)))
        for n in group:
            if n.submap_index is None:
                n.submap_index = k
        out.append(Submap(k, int(idx[0]), int(idx[-1]), group[0].index, grid))
        if progress:
            progress((k + 1) / len(groups), f"sub-map {k + 1}/{len(groups)}")
    return out


def fuse(submaps: list[Submap], spec: GridSpec) -> CountGrid:
    """The global map: all sub-maps' counts added in the shared index space."""
    g = CountGrid(spec)
    for s in submaps:
        g.merge(s.grid)
    return g
