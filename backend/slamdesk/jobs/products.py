"""The exported products of a processed recording, read from the store."""

from __future__ import annotations

from pathlib import Path

from sqlalchemy import select

from ..cloud import Cloud
from ..config import PipelineConfig
from ..export.pointcloud import write_cloud
from ..export import write_g2o, write_pgm_yaml, write_tum
from ..slam.submaps import fuse, grid_spec
from ..store import Store
from ..store import models as m
from ..store import repo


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
            cloud_file = store.path(cloud_row.path) if cloud_row is not None else None
    if submaps:
        grid = fuse(submaps, grid_spec(config.map))
        write_pgm_yaml(out / "map.pgm", grid, config.map.occupied_threshold)
        written["map"] = "map.pgm"
        written["map_yaml"] = "map.yaml"
    if cloud_row is not None and cloud_row.num_points > 0:
        cloud = Cloud.load(cloud_file)
        for product in (p for p in only if p in CLOUD_PRODUCTS):
            write_cloud(cloud, out / product)
            written[product] = product
    return written
