"""The exported products of a processed recording, read from the store."""

from __future__ import annotations

from pathlib import Path

import numpy as np
from sqlalchemy import select

from ..cloud import Cloud
from ..config import PipelineConfig
from ..export.occupancy import occupancy_image_of, write_pgm_yaml_of
from ..export.pointcloud import write_cloud, write_ply_from_file
from ..export import write_g2o, write_tum
from ..slam.submaps import grid_spec
from ..slam.uncertainty import REASONS
from ..store import Store
from ..store import models as m
from ..store import repo
from ..store.models import utcnow
from ..survey import ReportInputs, ReportTarget, build_report, draw_targets


PRODUCTS = ("trajectory", "graph", "map", "cloud.ply")
CLOUD_PRODUCTS = ("cloud.ply", "cloud.las", "cloud.laz", "cloud.e57")


def export_products(store: Store, recording_id: int, out: Path, config: PipelineConfig,
                    only: tuple[str, ...] = PRODUCTS) -> dict[str, str]:
    """trajectory.tum (every scan, input timestamps unchanged), graph.g2o, map.pgm + map.yaml,
    the cloud (cloud.ply by default; also cloud.las, cloud.laz, cloud.e57) where there is one;
    `only` picks some of them. Returns {product: file name} of what was written."""
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    written = {}
    with store.session() as s:
        if "trajectory" in only:
            _, t, poses = repo.latest_trajectory(s, recording_id)
            write_tum(out / "trajectory.tum", t, poses)
            written["trajectory"] = "trajectory.tum"
        if "graph" in only:
            nodes = repo.load_nodes(s, recording_id)
            edges = repo.load_edges(s, recording_id)
            write_g2o(out / "graph.g2o", {n.index: n.pose for n in nodes},
                      [(e.node_from, e.node_to, e.delta, e.information) for e in edges])
            written["graph"] = "graph.g2o"
        submaps = repo.load_submaps(s, recording_id) if "map" in only else []
        cloud_row = None
        if any(p in CLOUD_PRODUCTS for p in only):
            cloud_row = s.scalars(select(m.Cloud).where(m.Cloud.recording_id == recording_id)
                                  .order_by(m.Cloud.id.desc())).first()
            cloud_file = store.local(cloud_row.path) if cloud_row is not None else None
    if submaps:
        # a row of tiles at a time: an hour's map drawn whole at 5 cm was the job's peak memory
        write_pgm_yaml_of(out / "map.pgm", [sm.grid for sm in submaps], grid_spec(config.map),
                          config.map.occupied_threshold)
        written["map"] = "map.pgm"
        written["map_yaml"] = "map.yaml"
    if cloud_row is not None and cloud_row.num_points > 0 and cloud_file is not None:
        cloud = None
        for product in (p for p in only if p in CLOUD_PRODUCTS):
            if product.endswith(".ply"):  # streamed: an hour's cloud need not be held
                write_ply_from_file(cloud_file, out / product)
            else:  # laspy's and pye57's writers take the whole cloud
                if cloud is None:
                    cloud = Cloud.load(cloud_file)
                write_cloud(cloud, out / product)
            written[product] = product
    return written


def survey_report(store: Store, recording_id: int, config: PipelineConfig) -> tuple[dict, np.ndarray | None]:
    """The accuracy report of a recording from the database as it is now (the current graph
    version): (the report as a dict, the map with the targets drawn, BGR)."""
    with store.session() as s:
        rec = repo.get_or_404(s, m.Recording, recording_id)
        project = repo.get_or_404(s, m.Project, rec.project_id).name
        traj, _, _ = repo.latest_trajectory(s, recording_id)
        nodes = repo.load_nodes(s, recording_id)
        pos = repo.target_positions(s, recording_id, nodes)
        targets: list[ReportTarget] = []
        controls = 0
        for row in s.scalars(select(m.Target).where(m.Target.recording_id == recording_id).order_by(m.Target.id)):
            surveyed = (None if row.surveyed_x is None or row.surveyed_y is None
                        else [row.surveyed_x, row.surveyed_y, row.surveyed_z or 0.0])
            p = pos[row.id]
            controls += row.role == "control" and surveyed is not None and p is not None
            targets.append(ReportTarget(row.name, row.role, None if p is None else [float(v) for v in p], surveyed))
        spans = [res for _, res, _ in repo.span_results(s, recording_id, nodes)]
        cands = list(s.scalars(select(m.LoopCandidate).where(m.LoopCandidate.recording_id == recording_id)))
        loops = {"candidates": len(cands),
                 "auto_accepted": sum(c.status == "accepted" and c.decided_by is None for c in cands),
                 "approved": sum(c.status == "accepted" and c.decided_by is not None for c in cands),
                 "rejected": sum(c.status == "rejected" for c in cands),
                 "pending": sum(c.status == "pending" for c in cands),
                 "visual": sum(c.method == "visual" for c in cands), "lidar": sum(c.method == "lidar" for c in cands)}
        by_id = {c.id: c for c in cands}
        loop_edges = []
        for e in s.scalars(select(m.Edge).where(m.Edge.recording_id == recording_id, m.Edge.kind == "loop")
                           .order_by(m.Edge.residual.desc())):
            c = None if e.loop_candidate_id is None else by_id.get(e.loop_candidate_id)
            loop_edges.append({"candidate": e.loop_candidate_id, "node_from": e.node_from, "node_to": e.node_to,
                               "method": c.method if c else None, "decided_by": c.decided_by if c else None,
                               "residual": e.residual})
        submaps = repo.load_submaps(s, recording_id)
        paths = {p.id: p.path for p in repo.stretch_paths(s, recording_id, include_checked=True)}
        weak = [{"id": w.id, "first_scan": w.first_scan, "last_scan": w.last_scan, "reasons": list(w.reasons),
                 "explanation": [REASONS.get(r, r) for r in w.reasons], "length_m": w.length_m,
                 "direction_deg": w.direction_deg, "status": w.status, "decided_by": w.decided_by,
                 "path": paths[w.id].tolist() if w.id in paths else []}
                for w in repo.load_weak_stretches(s, recording_id)]
    # with two or more control points the map is in the survey frame: check points compare directly
    frame = "survey" if controls >= 2 else "map"
    if frame == "survey":
        for t in targets:
            if t.role == "check" and t.map_xyz is not None and t.surveyed_xyz is not None:
                t.error_m = float(np.hypot(t.map_xyz[0] - t.surveyed_xyz[0], t.map_xyz[1] - t.surveyed_xyz[1]))
    img, origin = (None, (0.0, 0.0))
    if submaps:
        img, origin = occupancy_image_of([sm.grid for sm in submaps], grid_spec(config.map),
                                         config.map.occupied_threshold)
    inputs = ReportInputs(project, rec.name, recording_id, traj.version, utcnow().isoformat(timespec="seconds"),
                          targets, spans, loops, loop_edges, img, origin, config.map.resolution, frame, weak)
    return build_report(inputs), draw_targets(inputs)

