"""The 3D viewer (viser): the map, the graph, the targets and the coloured cloud, with a measure
tool, landmarks, loop review and re-optimisation. `slamdesk serve` starts it beside the API."""

from .app import LAYERS, MapViewer
from .scene import SceneData, allocate_points, tile_cloud, load_scene, pick

__all__ = ["LAYERS", "MapViewer", "SceneData", "allocate_points", "load_scene", "pick", "tile_cloud"]
