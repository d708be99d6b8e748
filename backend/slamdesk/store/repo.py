"""Reading and writing algorithm results in the store (the only place that maps between the
algorithm dataclasses and the tables)."""

from __future__ import annotations

from datetime import timedelta
from typing import TYPE_CHECKING, TypeVar, cast

import numpy as np
from sqlalchemy import CursorResult, Select, case, delete, func, or_, select, update
from sqlalchemy.orm import Session

from ..config import PipelineConfig
from ..errors import NotFound
from ..graph import ControlPoint, GraphEdge, GraphResult, LandmarkObservation
from ..slam.grid import GridSpec, PackedGrid, PackedTiles
from ..slam.result import Node, OdometryEdge, SlamResult, Submap
from ..slam.uncertainty import WeakStretch
from ..survey import Anchor, StretchPath, locate, measure, passes_near, stretches_across
from . import models as m
from ..npz import pack_array, unpack_array

T = TypeVar("T")

if TYPE_CHECKING:
    from ..loops.verify import LoopCandidate


def log_event(s: Session, actor: str, action: str, entity: str, entity_id: int | None,
              project_id: int | None = None, **details) -> None:
    s.add(m.Event(actor=actor, action=action, entity=entity, entity_id=entity_id,
                  project_id=project_id, details=details))


def events_by(s: Session, project_id: int, actor: str, limit: int) -> list[m.Event]:
    """A person's newest events in a project, newest first."""
    return list(s.scalars(select(m.Event).where(m.Event.project_id == project_id, m.Event.actor == actor)
                          .order_by(m.Event.id.desc()).limit(limit)))


def get_or_404(s: Session, model: type[T], id_: int) -> T:
    obj = s.get(model, id_)
    if obj is None:
        raise NotFound(f"{getattr(model, '__tablename__', model.__name__)} {id_} does not exist")
    return obj


def config_of_recording(s: Session, recording_id: int):
    """The config the recording was last processed with (the defaults if never)."""
    job = s.scalars(select(m.Job).where(m.Job.recording_id == recording_id).order_by(m.Job.id.desc())).first()
    return PipelineConfig.model_validate(job.config) if job else PipelineConfig()


def save_slam_result(s: Session, recording_id: int, res: SlamResult, job_id: int | None) -> None:
    """Replace the recording's SLAM trajectory, nodes and odometry edges."""
    s.execute(delete(m.Trajectory).where(m.Trajectory.recording_id == recording_id))
    s.execute(delete(m.Node).where(m.Node.recording_id == recording_id))
    s.execute(delete(m.Edge).where(m.Edge.recording_id == recording_id))
    # the machine's loop candidates refer to the old nodes; an operator's decisions stay
    s.execute(delete(m.LoopCandidate).where(m.LoopCandidate.recording_id == recording_id,
                                            m.LoopCandidate.decided_by.is_(None)))
    s.add(m.Trajectory(recording_id=recording_id, kind="slam", method=res.method, version=0,
                       timestamps=pack_array(res.timestamps), poses=pack_array(res.poses), job_id=job_id))
    s.add_all(m.Node(recording_id=recording_id, index=n.index, scan_index=n.scan_index, timestamp=n.timestamp,
                     x=float(n.pose[0]), y=float(n.pose[1]), theta=float(n.pose[2]), submap_index=n.submap_index)
              for n in res.nodes)
    s.add_all(m.Edge(recording_id=recording_id, kind="odometry", node_from=e.node_from, node_to=e.node_to,
                     dx=float(e.delta[0]), dy=float(e.delta[1]), dtheta=float(e.delta[2]),
                     information=np.asarray(e.information).tolist())
              for e in res.edges)
    save_weak_stretches(s, recording_id, res.weak_stretches)


def save_weak_stretches(s: Session, recording_id: int, stretches: list[WeakStretch]) -> None:
    """Replace the machine's weak stretches. A reviewer's decision stays, and a new stretch
    that overlaps a decided one is left out: the decision covers it."""
    s.execute(delete(m.WeakStretch).where(m.WeakStretch.recording_id == recording_id,
                                          m.WeakStretch.decided_by.is_(None)))
    decided = s.scalars(select(m.WeakStretch).where(m.WeakStretch.recording_id == recording_id)).all()
    s.add_all(m.WeakStretch(recording_id=recording_id, first_scan=w.first_scan, last_scan=w.last_scan,
                            reasons=list(w.reasons), length_m=w.length_m, direction_deg=w.direction_deg,
                            information=w.information, failed_fraction=w.failed_fraction, spread_m=w.spread_m,
                            status="open")
              for w in stretches
              if not any(d.first_scan <= w.last_scan and w.first_scan <= d.last_scan for d in decided))


def load_weak_stretches(s: Session, recording_id: int) -> list[m.WeakStretch]:
    return list(s.scalars(select(m.WeakStretch).where(m.WeakStretch.recording_id == recording_id)
                          .order_by(m.WeakStretch.first_scan)).all())


def stretch_paths(s: Session, recording_id: int, max_points: int = 200, include_checked: bool = False):
    """The recording's open weak stretches (and the checked ones too, with `include_checked`) as
    survey.StretchPath: the base's path through each in the current trajectory, at most
    `max_points` points. A stretch a reviewer marked checked no longer counts against a span."""
    rows = [r for r in load_weak_stretches(s, recording_id) if include_checked or r.status == "open"]
    if not rows:
        return []
    _, _, poses = latest_trajectory(s, recording_id)
    out = []
    for r in rows:
        idx = np.arange(r.first_scan, min(r.last_scan, len(poses) - 1) + 1)
        if len(idx) > max_points:
            idx = idx[np.linspace(0, len(idx) - 1, max_points).round().astype(int)]
        if len(idx):
            out.append(StretchPath(r.id, poses[idx, :2], r.direction_deg if r.reasons == ["unconstrained"] else None,
                                   (r.first_scan, r.last_scan)))
    return out


def latest_trajectory(s: Session, recording_id: int) -> tuple[m.Trajectory, np.ndarray, np.ndarray]:
    row = s.scalars(select(m.Trajectory).where(m.Trajectory.recording_id == recording_id)
                    .order_by(m.Trajectory.version.desc(), m.Trajectory.id.desc())).first()
    if row is None:
        raise NotFound(f"recording {recording_id} has no trajectory yet: run the slam stage")
    return row, unpack_array(row.timestamps), unpack_array(row.poses)


def trajectory_version(s: Session, recording_id: int, version: int | None = None,
                       below: int | None = None) -> tuple[m.Trajectory, np.ndarray, np.ndarray]:
    """The trajectory of one graph version (the newest row of it), or the newest version below
    `below`: what the graph looked like before a re-optimisation."""
    q = select(m.Trajectory).where(m.Trajectory.recording_id == recording_id)
    if version is not None:
        q = q.where(m.Trajectory.version == version)
    if below is not None:
        q = q.where(m.Trajectory.version < below)
    row = s.scalars(q.order_by(m.Trajectory.version.desc(), m.Trajectory.id.desc())).first()
    if row is None:
        what = f"graph version {version}" if version is not None else f"a graph version before {below}"
        raise NotFound(f"recording {recording_id} has no trajectory of {what}")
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
        packed = sm.grid if isinstance(sm.grid, PackedGrid) else PackedGrid.of(sm.grid)
        row.tiles = [m.SubmapTile(ti=ti, tj=tj, hits=h, misses=mi) for (ti, tj), (h, mi) in sorted(packed.tiles.blobs.items())]
        s.add(row)
    by_index = {n.index: n.submap_index for n in nodes}
    for node in s.scalars(select(m.Node).where(m.Node.recording_id == recording_id)):
        node.submap_index = by_index.get(node.index)


def load_submaps(s: Session, recording_id: int, index: int | None = None) -> list[Submap]:
    """The recording's sub-maps (with `index`, that one only), packed as stored (each tile
    unpacked when read)."""
    out = []
    q = select(m.Submap).where(m.Submap.recording_id == recording_id)
    if index is not None:
        q = q.where(m.Submap.index == index)
    for row in s.scalars(q.order_by(m.Submap.index)):
        blobs = {(t.ti, t.tj): (t.hits, t.misses) for t in row.tiles}
        b = tuple(int(v) for v in row.bounds)
        g = PackedGrid(GridSpec(row.resolution, row.grid_size, row.tile_size), PackedTiles(blobs),
                       b if b[0] <= b[2] else None)  # type: ignore[arg-type]
        out.append(Submap(row.index, row.first_scan, row.last_scan, row.anchor_node or 0, g))
    return out


def save_cloud(s: Session, recording_id: int, path: str, num_points: int, version: int, summary: dict) -> list[str]:
    """Record the recording's new cloud file; the older ones' rows go, and their paths are
    returned for the caller to delete once the transaction holds (only the latest is kept:
    each is hundreds of MB)."""
    old = list(s.scalars(select(m.Cloud).where(m.Cloud.recording_id == recording_id)))
    for row in old:
        s.delete(row)
    s.add(m.Cloud(recording_id=recording_id, path=path, num_points=num_points, graph_version=version,
                  summary=summary))
    return [row.path for row in old if row.path != path]


def latest_cloud(s: Session, recording_id: int) -> m.Cloud:
    row = newest_cloud(s, recording_id)
    if row is None:
        raise NotFound(f"recording {recording_id} has no cloud yet: run the cloud stage "
                       "(it needs a vertical LiDAR)")
    return row


# -- survey: targets and spans ----------------------------------------------------------------------

def target_positions(s: Session, recording_id: int, nodes: list[Node] | None = None) -> dict[int, np.ndarray | None]:
    """Every target's position in the current map (its anchor node's latest pose), None where
    it is not located."""
    nodes = load_nodes(s, recording_id) if nodes is None else nodes
    pose_of = {n.index: n.pose for n in nodes}
    out: dict[int, np.ndarray | None] = {}
    for t in s.scalars(select(m.Target).where(m.Target.recording_id == recording_id)):
        if t.node_index is None or t.node_index not in pose_of:
            out[t.id] = None
        else:
            out[t.id] = locate(Anchor(t.node_index, np.array([t.x_local, t.y_local]), t.z), pose_of[t.node_index])
    return out


def span_results(s: Session, recording_id: int, nodes: list[Node] | None = None):
    """[(measurement row, SpanResult, reference source)] in the current map. A span without a
    typed reference takes the distance between its targets' surveyed coordinates, if both have
    them."""
    nodes = load_nodes(s, recording_id) if nodes is None else nodes
    node_scans = np.array([n.scan_index for n in nodes], np.int64)
    node_xy = np.array([n.pose[:2] for n in nodes], np.float64).reshape(-1, 2)
    pos = target_positions(s, recording_id, nodes)
    paths = stretch_paths(s, recording_id)
    # every pass by each target, not only the one it is anchored to: which of two passes a few
    # cm apart is the nearer must not decide whether a stretch is between two targets
    passes = {tid: passes_near(p, node_scans, node_xy) for tid, p in pos.items() if p is not None} if paths else {}
    targets = {t.id: t for t in s.scalars(select(m.Target).where(m.Target.recording_id == recording_id))}
    out = []
    for row in s.scalars(select(m.Measurement).where(m.Measurement.recording_id == recording_id)
                         .order_by(m.Measurement.id)):
        a, b = targets[row.target_a], targets[row.target_b]
        ref, source = row.reference_distance, "typed"
        if ref is None:
            source = "none"
            if a.surveyed_x is not None and b.surveyed_x is not None and a.surveyed_y is not None \
                    and b.surveyed_y is not None:
                d = np.array([b.surveyed_x - a.surveyed_x, b.surveyed_y - a.surveyed_y,
                              (b.surveyed_z or 0.0) - (a.surveyed_z or 0.0)])
                ref = float(np.linalg.norm(d) if row.reference_kind == "3d" else np.hypot(d[0], d[1]))
                source = "surveyed"
        res = measure(row.name, a.name, b.name, pos[a.id], pos[b.id], ref, row.reference_kind, row.tolerance)
        if res.distance_3d_m is not None and paths:
            res.weak_stretches = stretches_across(pos[a.id], pos[b.id], paths,
                                                  between_scans=[(x, y) for x in passes[a.id] for y in passes[b.id]])
        out.append((row, res, source))
    return out


# -- loops, the graph, landmarks ----------------------------------------------------------------

def save_loop_candidates(s: Session, recording_id: int, cands: list[LoopCandidate]) -> dict:
    """Replace the machine's candidates (pending and auto-accepted) with new ones. Candidates an
    operator decided, and manual ones, stay, and a new candidate for a pair of nodes that an
    operator already decided is not added again: a decision is never lost."""
    kept = s.scalars(select(m.LoopCandidate).where(m.LoopCandidate.recording_id == recording_id,
                                                   (m.LoopCandidate.decided_by.is_not(None))
                                                   | (m.LoopCandidate.method == "manual"))).all()
    kept_pairs = {(c.node_a, c.node_b) for c in kept}
    kept_ids = [c.id for c in kept]
    s.execute(delete(m.LoopCandidate).where(m.LoopCandidate.recording_id == recording_id,
                                            m.LoopCandidate.id.not_in(kept_ids)))
    added = 0
    for c in cands:
        if (c.node_a, c.node_b) in kept_pairs:
            continue
        s.add(m.LoopCandidate(
            recording_id=recording_id, node_a=c.node_a, node_b=c.node_b, dx=float(c.delta[0]), dy=float(c.delta[1]),
            dtheta=float(c.delta[2]), information=np.asarray(c.information).tolist(), method=c.method,
            image_score=c.image_score, match_score=c.match_score, icp_fitness=c.icp_fitness, icp_rmse=c.icp_rmse,
            time_gap=c.time_gap, evidence={**c.evidence, "matched_fraction": c.matched_fraction,
                                           "correction_m": c.correction},
            status=c.status, reason="auto-accepted: every score above its threshold" if c.status == "accepted" else None))
        added += 1
    return {"candidates": added, "kept_decided": len(kept)}


def load_graph_inputs(s: Session, recording_id: int, click_sigma: float, control_sigma: float):
    """(nodes, edges: odometry + accepted loops, landmark observations, control points)."""
    nodes = load_nodes(s, recording_id)
    edges = [GraphEdge(e.node_from, e.node_to, e.delta, e.information, "odometry")
             for e in load_edges(s, recording_id, ("odometry",))]
    for c in s.scalars(select(m.LoopCandidate).where(m.LoopCandidate.recording_id == recording_id,
                                                     m.LoopCandidate.status == "accepted")
                       .order_by(m.LoopCandidate.id)):
        edges.append(GraphEdge(c.node_a, c.node_b, np.array([c.dx, c.dy, c.dtheta]), np.array(c.information),
                               "loop", c.id, robust=c.decided_by is None))
    observations, controls = [], []
    for lm in s.scalars(select(m.Landmark).where(m.Landmark.recording_id == recording_id,
                                                 m.Landmark.deleted.is_(False)).order_by(m.Landmark.id)):
        obs = s.scalars(select(m.Observation).where(m.Observation.landmark_id == lm.id)
                        .order_by(m.Observation.id)).all()
        observations += [LandmarkObservation(lm.id, o.node_index, np.array([o.x_local, o.y_local])) for o in obs]
        if lm.kind == "control" and lm.surveyed_x is not None and lm.surveyed_y is not None:
            controls.append(ControlPoint(lm.id, np.array([lm.surveyed_x, lm.surveyed_y]), control_sigma))
    # survey targets that are control points, located in the map: one observation each (their
    # anchor), as landmarks with negative ids; check points never enter (they validate)
    for t in s.scalars(select(m.Target).where(m.Target.recording_id == recording_id, m.Target.role == "control",
                                              m.Target.node_index.is_not(None), m.Target.surveyed_x.is_not(None))
                       .order_by(m.Target.id)):
        assert t.node_index is not None  # the query's condition
        observations.append(LandmarkObservation(-t.id, t.node_index, np.array([t.x_local, t.y_local])))
        controls.append(ControlPoint(-t.id, np.array([t.surveyed_x, t.surveyed_y]), control_sigma))
    return nodes, edges, observations, controls


def save_optimisation(s: Session, recording_id: int, version: int, timestamps: np.ndarray, poses: np.ndarray,
                      nodes: list[Node], result: GraphResult, edges: list[GraphEdge], job_id: int | None) -> None:
    """The graph's new version: node poses, a trajectory, residuals on the edges, landmark positions."""
    s.add(m.Trajectory(recording_id=recording_id, kind="optimised", method="pose-graph", version=version,
                       timestamps=pack_array(timestamps), poses=pack_array(poses), job_id=job_id))
    by_index = {n.index: n for n in nodes}
    for row in s.scalars(select(m.Node).where(m.Node.recording_id == recording_id)):
        p = by_index[row.index].pose
        row.x, row.y, row.theta = float(p[0]), float(p[1]), float(p[2])
    res_of = {(r.kind, edges[r.index].node_from, edges[r.index].node_to, edges[r.index].ref): r
              for r in result.residuals}
    for edge in s.scalars(select(m.Edge).where(m.Edge.recording_id == recording_id, m.Edge.kind == "odometry")):
        r = res_of.get(("odometry", edge.node_from, edge.node_to, None))
        edge.residual = r.mahalanobis if r else None
    s.execute(delete(m.Edge).where(m.Edge.recording_id == recording_id, m.Edge.kind == "loop"))
    for r in result.residuals:
        e = edges[r.index]
        if e.kind == "loop":
            s.add(m.Edge(recording_id=recording_id, kind="loop", node_from=e.node_from, node_to=e.node_to,
                         dx=float(e.delta[0]), dy=float(e.delta[1]), dtheta=float(e.delta[2]),
                         information=np.asarray(e.information).tolist(), residual=r.mahalanobis,
                         loop_candidate_id=e.ref))
    for lid, xy in result.landmarks.items():
        if lid < 0:  # a control target: it follows its anchor node
            continue
        lm = get_or_404(s, m.Landmark, lid)
        lm.x, lm.y = float(xy[0]), float(xy[1])


# -- the rows people edit and the lists they see (edits.py and the routers) ----------------------

def project_of(s: Session, recording_id: int) -> int:
    return get_or_404(s, m.Recording, recording_id).project_id


def set_status_if(s: Session, model, row_id: int, expected: str, **values) -> bool:
    """A reviewer's decision as one conditional update: the row changes only if its status is
    still the one the reviewer saw. False (nothing written) if someone decided it meanwhile."""
    res = s.execute(update(model).where(model.id == row_id, model.status == expected).values(**values))
    return cast(CursorResult, res).rowcount == 1


def node_row(s: Session, recording_id: int, index: int) -> m.Node | None:
    return s.scalars(select(m.Node).where(m.Node.recording_id == recording_id, m.Node.index == index)).first()


def node_rows(s: Session, recording_id: int, submap_index: int | None = None) -> list[m.Node]:
    """The recording's nodes in order; with `submap_index`, those that start in that sub-map."""
    q = select(m.Node).where(m.Node.recording_id == recording_id)
    if submap_index is not None:
        q = q.where(m.Node.submap_index == submap_index)
    return list(s.scalars(q.order_by(m.Node.index)))


def edge_rows(s: Session, recording_id: int) -> list[m.Edge]:
    return list(s.scalars(select(m.Edge).where(m.Edge.recording_id == recording_id).order_by(m.Edge.id)))


def submaps_query(recording_id: int) -> Select:
    return select(m.Submap).where(m.Submap.recording_id == recording_id).order_by(m.Submap.index)


def submap_rows(s: Session, recording_id: int) -> list[m.Submap]:
    return list(s.scalars(submaps_query(recording_id)))


def paged(s: Session, q: Select, limit: int, offset: int) -> tuple[list, int]:
    """One page of a query's rows (in its order) and how many rows it has in all."""
    total = s.scalar(select(func.count()).select_from(q.order_by(None).subquery())) or 0
    return list(s.scalars(q.limit(limit).offset(offset))), int(total)


def loop_candidates_query(recording_id: int, status: str | None = None, method: str | None = None,
                          pending_first: bool = False) -> Select:
    q = select(m.LoopCandidate).where(m.LoopCandidate.recording_id == recording_id)
    if status is not None:
        q = q.where(m.LoopCandidate.status == status)
    if method is not None:
        q = q.where(m.LoopCandidate.method == method)
    if pending_first:  # the review queue
        q = q.order_by(case((m.LoopCandidate.status == "pending", 0), else_=1))
    return q.order_by(m.LoopCandidate.id)


def loop_candidates(s: Session, recording_id: int, status: str | None = None,
                    method: str | None = None) -> list[m.LoopCandidate]:
    return list(s.scalars(loop_candidates_query(recording_id, status, method)))


def landmarks_query(recording_id: int, include_deleted: bool = False) -> Select:
    q = select(m.Landmark).where(m.Landmark.recording_id == recording_id)
    if not include_deleted:
        q = q.where(m.Landmark.deleted.is_(False))
    return q.order_by(m.Landmark.id)


def landmarks(s: Session, recording_id: int, include_deleted: bool = False) -> list[m.Landmark]:
    return list(s.scalars(landmarks_query(recording_id, include_deleted)))


def last_landmark_id(s: Session, recording_id: int) -> int:
    """The newest landmark's id in the recording, 0 if none (a default name counts on from it)."""
    return s.scalar(select(m.Landmark.id).where(m.Landmark.recording_id == recording_id)
                    .order_by(m.Landmark.id.desc())) or 0


def targets_query(recording_id: int) -> Select:
    return select(m.Target).where(m.Target.recording_id == recording_id).order_by(m.Target.id)


def targets(s: Session, recording_id: int) -> list[m.Target]:
    return list(s.scalars(targets_query(recording_id)))


def target_named(s: Session, name: str, recording_id: int | None = None, project_id: int | None = None,
                 exclude: int | None = None) -> m.Target | None:
    """The target of that name in the recording (or the project: names are unique there)."""
    q = select(m.Target).where(m.Target.name == name)
    if recording_id is not None:
        q = q.where(m.Target.recording_id == recording_id)
    if project_id is not None:
        q = q.where(m.Target.project_id == project_id)
    if exclude is not None:
        q = q.where(m.Target.id != exclude)
    return s.scalars(q).first()


def spans_of_target(s: Session, target_id: int) -> list[m.Measurement]:
    return list(s.scalars(select(m.Measurement).where(or_(m.Measurement.target_a == target_id,
                                                          m.Measurement.target_b == target_id))))


def span_between(s: Session, recording_id: int, a: int, b: int) -> m.Measurement | None:
    """The span between targets a and b (either way round), if there is one."""
    return s.scalars(select(m.Measurement).where(m.Measurement.recording_id == recording_id, or_(
        (m.Measurement.target_a == a) & (m.Measurement.target_b == b),
        (m.Measurement.target_a == b) & (m.Measurement.target_b == a)))).first()


def projects_query() -> Select:
    return select(m.Project).order_by(m.Project.id)


def projects(s: Session) -> list[m.Project]:
    return list(s.scalars(projects_query()))


def project_named(s: Session, name: str) -> m.Project | None:
    return s.scalars(select(m.Project).where(m.Project.name == name)).first()


def recording_ids(s: Session) -> list[int]:
    return list(s.scalars(select(m.Recording.id).order_by(m.Recording.id)))


def recordings_query(project_id: int) -> Select:
    return select(m.Recording).where(m.Recording.project_id == project_id).order_by(m.Recording.id)


def recordings_of(s: Session, project_id: int) -> list[m.Recording]:
    return list(s.scalars(recordings_query(project_id)))


def jobs_query(project_id: int | None = None, active_only: bool = False) -> Select:
    """Jobs, newest first; `active_only`: those queued or running."""
    q = select(m.Job).order_by(m.Job.id.desc())
    if project_id is not None:
        q = q.where(m.Job.project_id == project_id)
    if active_only:
        q = q.where(m.Job.status.in_(["queued", "running"]))
    return q


def jobs(s: Session, project_id: int | None = None, active_only: bool = False) -> list[m.Job]:
    return list(s.scalars(jobs_query(project_id, active_only)))


def newest_cloud(s: Session, recording_id: int) -> m.Cloud | None:
    return s.scalars(select(m.Cloud).where(m.Cloud.recording_id == recording_id).order_by(m.Cloud.id.desc())).first()


def change_marks(s: Session) -> tuple[int, int]:
    """(the newest event's id, the newest finished job's id): every edit logs an event and every
    processing ends a job, so a reader that keeps these knows when to look again."""
    event = s.scalar(select(m.Event.id).order_by(m.Event.id.desc())) or 0
    job = s.scalar(select(m.Job.id).where(m.Job.status == "done").order_by(m.Job.id.desc())) or 0
    return int(event), int(job)


def running_preview(s: Session) -> m.JobPreview | None:
    """The newest map preview of a job still running (the map its slam stage has made so far)."""
    return s.scalars(select(m.JobPreview).join(m.Job, m.Job.id == m.JobPreview.job_id)
                     .where(m.Job.status == "running").order_by(m.JobPreview.at.desc())).first()


# -- workers seen (the health page) -------------------------------------------------------------

def worker_started(s: Session, name: str, kind: str, host: str, pid: int, forget_after_s: float = 7 * 86400) -> None:
    """A worker's row, written anew on its start; rows unseen for a week are dropped."""
    now = m.utcnow()
    s.execute(delete(m.WorkerSeen).where(or_(m.WorkerSeen.name == name,
                                             m.WorkerSeen.seen_at < now - timedelta(seconds=forget_after_s))))
    s.add(m.WorkerSeen(name=name, kind=kind, host=host, pid=pid, started_at=now, seen_at=now))


def worker_alive(s: Session, name: str) -> None:
    s.execute(update(m.WorkerSeen).where(m.WorkerSeen.name == name).values(seen_at=m.utcnow()))


def worker_stopped(s: Session, name: str) -> None:
    s.execute(delete(m.WorkerSeen).where(m.WorkerSeen.name == name))


def workers_seen(s: Session) -> list[tuple[m.WorkerSeen, m.Job | None]]:
    """Every worker seen, with the job it runs now (None: idle, or dead)."""
    rows = list(s.scalars(select(m.WorkerSeen).order_by(m.WorkerSeen.name)))
    running = {j.worker: j for j in s.scalars(select(m.Job).where(m.Job.status == "running"))}
    return [(w, running.get(w.name)) for w in rows]
