"""ODOMETRY PASS-THROUGH, not SLAM: the poses are the recording's odometry, unchanged.

It stands in for the slam stage until the particle filter (issue 3) lands, so that the rest of
the pipeline (nodes, edges, sub-maps, exports, the relation metric) runs end to end. On Intel it
reproduces the published raw-odometry error (7.37 m), which checks the reader and the metric.
"""

from __future__ import annotations


from ..config import KeyframeConfig
from ..errors import InputError
from ..recording.model import Recording, odometry_at_scans
from .. import se2
from .keyframes import odometry_edges, select_nodes
from .result import SlamResult

METHOD = "odometry-passthrough"


def odometry_passthrough(rec: Recording, cfg: KeyframeConfig) -> SlamResult:
    odo = odometry_at_scans(rec)
    if odo is None:
        raise InputError(rec.name, "has no odometry: the odometry pass-through slam stage needs it "
                                   "(the default method, rbpf, maps without odometry)")
    # The map frame is the first pose's frame.
    poses = se2.compose(se2.inverse(odo[0]), odo)
    t = rec.horizontal.timestamps
    nodes = select_nodes(t, poses, cfg)
    return SlamResult(METHOD, t.copy(), poses, nodes, odometry_edges(nodes, cfg))
