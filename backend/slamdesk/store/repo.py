"""Reading and writing algorithm results in the store (the only place that maps between the
algorithm dataclasses and the tables)."""

from __future__ import annotations

import numpy as np
from sqlalchemy import delete, select
from sqlalchemy.orm import Session

from ..errors import NotFound
from ..slam.grid import CountGrid, GridSpec
from ..slam.result import Node, OdometryEdge, SlamResult, Submap
from . import models as m
from .arrays import pack_array, unpack_array


def log_event(s: Session, actor: str, action: str, entity: str, entity_id: int | None,
              project_id: int | None = None, **details) -> None:
    s.add(m.Event(actor=actor, action=action, entity=entity, entity_id=entity_id,
                  project_id=project_id, details=details))


def get_or_404(s: Session, model, id_: int):
    obj = s.get(model, id_)
    if obj is None:
        raise NotFound(f"{model.__tablename__} {id_} does not exist")
    return obj


def save_slam_result(s: Session, recording_id: int, res: SlamResult, job_id: int | None) -> None:
    """Replace the recording's SLAM trajectory, nodes and odometry edges."""
    s.execute(delete(m.Trajectory).where(m.Trajectory.recording_id == recording_id))
    s.execute(delete(m.Node).where(m.Node.recording_id == recording_id))
    s.execute(delete(m.Edge).where(m.Edge.recording_id == recording_id, m.Edge.kind == "odometry"))
    s.add(m.Trajectory(recording_id=recording_id, kind="slam", method=res.method, version=0,
                       timestamps=pack_array(res.timestamps), poses=pack_array(res.poses), job_id=job_id))
    s.add_all(m.Node(recording_id=recording_id, index=n.index, scan_index=n.scan_index, timestamp=n.timestamp,
                     x=float(n.pose[0]), y=float(n.pose[1]), theta=float(n.pose[2]), submap_index=n.submap_index)
              for n in res.nodes)
    s.add_all(m.Edge(recording_id=recording_id, kind="odometry", node_from=e.node_from, node_to=e.node_to,
                     dx=float(e.delta[0]), dy=float(e.delta[1]), dtheta=float(e.delta[2]),
                     information=np.asarray(e.information).tolist())
              for e in res.edges)


def latest_trajectory(s: Session, recording_id: int) -> tuple[m.Trajectory, np.ndarray, np.ndarray]:
    row = s.scalars(select(m.Trajectory).where(m.Trajectory.recording_id == recording_id)
                    .order_by(m.Trajectory.version.desc(), m.Trajectory.id.desc())).first()
    if row is None:
        raise NotFound(f"recording {recording_id} has no trajectory yet: run the slam stage")
    return row, unpack_array(row.timestamps), unpack_array(row.poses)


def load_nodes(s: Session, recording_id: int) -> list[Node]:
    rows = s.scalars(select(m.Node).where(m.Node.recording_id == recording_id).order_by(m.Node.index))
    return [Node(r.index, r.scan_index, r.timestamp, np.array([r.x, r.y, r.theta]), r.submap_index) for r in rows]


def load_edges(s: Session, recording_id: int, kinds: tuple[str, ...] = ("odometry", "loop")) -> list[OdometryEdge]:
    rows = s.scalars(select(m.Edge).where(m.Edge.recording_id == recording_id, m.Edge.kind.in_(kinds))
                     .order_by(m.Edge.id))
    return [OdometryEdge(r.node_from, r.node_to, np.array([r.dx, r.dy, r.dtheta]), np.array(r.information))
            for r in rows]


def save_submaps(s: Session, recording_id: int, submaps: list[Submap], nodes: list[Node], version: int) -> None:
    """Replace the recording's sub-maps and record each node's sub-map."""
    s.execute(delete(m.Submap).where(m.Submap.recording_id == recording_id))
    for sm in submaps:
        spec = sm.grid.spec
        row = m.Submap(recording_id=recording_id, index=sm.index, first_scan=sm.first_scan, last_scan=sm.last_scan,
                       anchor_node=sm.anchor_node, resolution=spec.resolution, grid_size=spec.grid_size,
                       tile_size=spec.tile_size, bounds=list(sm.grid.bounds() or (0, 0, -1, -1)), version=version)
        row.tiles = [m.SubmapTile(ti=ti, tj=tj, hits=pack_array(h), misses=pack_array(mi))
                     for (ti, tj), (h, mi) in sorted(sm.grid.tiles.items())]
        s.add(row)
    by_index = {n.index: n.submap_index for n in nodes}
    for row in s.scalars(select(m.Node).where(m.Node.recording_id == recording_id)):
        row.submap_index = by_index.get(row.index)


def load_submaps(s: Session, recording_id: int) -> list[Submap]:
    out = []
    for row in s.scalars(select(m.Submap).where(m.Submap.recording_id == recording_id).order_by(m.Submap.index)):
        g = CountGrid(GridSpec(row.resolution, row.grid_size, row.tile_size))
        for t in row.tiles:
            g.tiles[(t.ti, t.tj)] = (unpack_array(t.hits), unpack_array(t.misses))
        out.append(Submap(row.index, row.first_scan, row.last_scan, row.anchor_node or 0, g))
    return out
