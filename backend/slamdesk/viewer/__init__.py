"""The 3D viewer (viser): the map, the graph, the targets and the coloured cloud, with a measure
tool. `slamdesk serve` starts it beside the API."""

from .app import LAYERS, MapViewer
from .scene import SceneData, level_of_detail, load_scene, pick

__all__ = ["LAYERS", "MapViewer", "SceneData", "level_of_detail", "load_scene", "pick"]
