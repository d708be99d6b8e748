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
                  progress: Callable[[float, str], None] | None = None) -> list[Submap]:
    """Render one sub-map per stretch of nodes from the nodes' scans at the nodes' poses.

    Sets each node's `submap_index` (the sub-map it starts in). Each is packed as soon as it is
    rendered: only one is ever held as counts."""
    spec = grid_spec(cfg)
    mount = se2.from_matrix(scans.T_base_sensor)
    angles = scans.angles()
    groups = split_nodes(nodes, cfg.submap_length_m)
    out = []
    for k, group in enumerate(groups):
        idx = np.array([n.scan_index for n in group])
        base = np.stack([n.pose for n in group])
        sensor = se2.compose(base, mount)
        grid = integrate_scans(spec, sensor, scans.scans(idx), angles, cfg.max_free_range, CountGrid(spec))
        for n in group:
            if n.submap_index is None:
                n.submap_index = k
        out.append(Submap(k, int(idx[0]), int(idx[-1]), group[0].index, PackedGrid.of(grid)))
        if progress:
            progress((k + 1) / len(groups), f"sub-map {k + 1}/{len(groups)}")
    return out


def fuse(submaps: list[Submap], spec: GridSpec) -> CountGrid:
    """The global map: all sub-maps' counts added in the shared index space."""
    g = CountGrid(spec)
    for s in submaps:
        g.merge(s.grid)
    return g
