"""Writers for the products: trajectory (TUM), 2D map (PGM + YAML), pose graph (g2o)."""

from ..recording.tum import write_tum
from .g2o import write_g2o
from .occupancy import write_pgm_yaml

__all__ = ["write_tum", "write_g2o", "write_pgm_yaml"]
