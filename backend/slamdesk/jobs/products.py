"""The exported products of a processed recording, read from the store."""

from __future__ import annotations

from pathlib import Path

from ..config import PipelineConfig
from ..export import write_g2o, write_pgm_yaml, write_tum
from ..slam.submaps import fuse, grid_spec
from ..store import Store
from ..store import repo


PRODUCTS = ("trajectory", "graph", "map")


def export_products(store: Store, recording_id: int, out: Path, config: PipelineConfig,
                    only: tuple[str, ...] = PRODUCTS) -> dict[str, str]:
    """trajectory.tum (every scan, input timestamps unchanged), graph.g2o, map.pgm + map.yaml;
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
    if submaps:
        grid = fuse(submaps, grid_spec(config.map))
        write_pgm_yaml(out / "map.pgm", grid, config.map.occupied_threshold)
        written["map"] = "map.pgm"
        written["map_yaml"] = "map.yaml"
    return written
