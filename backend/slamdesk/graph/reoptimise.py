"""A (re-)optimisation as one step, the optimise stage's algorithm: the pose graph with the
accepted loops, the landmarks and the control points optimised, every scan's pose corrected by
its nodes' shift and refined against the new map, the sub-maps rendered again."""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Callable

import numpy as np

from .. import se2
from ..config import PipelineConfig
from ..recording.model import ScanStream, ScanWindows
from ..slam.refine import RefineStats, refine_scan_poses
from ..slam.result import Node, Submap
from ..slam.submaps import build_submaps
from .pose_graph import ControlPoint, GraphEdge, GraphOptions, GraphResult, LandmarkObservation, correct_scan_poses, optimise

Progress = Callable[[float, str], None]


@dataclass
class Reoptimised:
    nodes: list[Node]  # at their new poses, each with the sub-map it starts in
    poses: np.ndarray  # [N, 3] every scan's pose
    graph: GraphResult
    submaps: list[Submap]
    node_shift_m: np.ndarray  # [len(nodes)] how far each node moved
    refine: RefineStats | None = None
    submaps_kept: int = 0  # of `submaps`, those kept as they were (their nodes did not move)

    def stats(self) -> dict:
        moved = self.node_shift_m
        out = {"iterations": self.graph.iterations, "error_before": self.graph.error_before,
               "error_after": self.graph.error_after, "graph_seconds": round(self.graph.seconds, 3),
               "max_node_shift_m": float(moved.max(initial=0.0)),
               "mean_node_shift_m": float(moved.mean()) if len(moved) else 0.0,
               "loops_down_weighted": sum(1 for r in self.graph.residuals if r.kind == "loop" and r.weight < 0.5),
               "submaps": len(self.submaps), "submaps_kept": self.submaps_kept}
        if self.refine is not None:
            out.update(refined_scans=self.refine.refined, refine_median_shift_m=self.refine.median_shift_m,
                       refine_median_turn_deg=self.refine.median_turn_deg)
        return out


def moved_scans(before: np.ndarray, after: np.ndarray, min_shift: float, min_turn: float) -> np.ndarray | None:
    """The indices of the scans that moved further than min_shift (m) or turned more than min_turn
    (rad) from `before` to `after`; None (every scan) where both limits are 0."""
    if min_shift <= 0 and min_turn <= 0:
        return None
    d = after - before
    turn = np.abs(se2.wrap(d[:, 2]))
    return np.flatnonzero((np.hypot(d[:, 0], d[:, 1]) > min_shift) | (turn > min_turn))


def reoptimise(scans: ScanStream, nodes: list[Node], edges: list[GraphEdge], observations: list[LandmarkObservation],
               controls: list[ControlPoint], scan_poses: np.ndarray, cfg: PipelineConfig, first: bool = True,
               progress: Progress | None = None, windows: ScanWindows | None = None,
               previous: list[Submap] | None = None) -> Reoptimised:
    """`first`: the graph's first optimisation, from the SLAM estimate: graduated robustness. A
    re-optimisation starts at the last optimum, where the accepted loops already hold (and a loop
    the reviewer approved is trusted in full). The nodes are moved in place. `windows`: where
    `scans` holds only the nodes' scans, every scan read a window at a time for the refinement.
    `previous`: the sub-maps as rendered at the nodes' poses before; those whose nodes the graph
    moved less than the refinement's rerefine limits are kept, not rendered again."""
    report = progress or (lambda f, m: None)
    g = cfg.graph
    # a re-optimisation starts at an optimum that a review changed locally: GTSAM's own tolerance
    # ends it one iteration sooner on a 10,000-node graph, the poses within 0.15 mm of the stricter one's
    opts = GraphOptions(g.robust_kernel, g.robust_scale, g.click_sigma, g.max_iterations,
                        relative_tolerance=g.relative_tolerance if first else g.reoptimise_tolerance,
                        graduated_from=g.graduated_from if first else 1.0)
    result = optimise({n.index: n.pose for n in nodes}, edges, observations, controls, opts)
    before = np.stack([n.pose for n in nodes])
    for n in nodes:
        n.pose = result.poses[n.index]
    after = np.stack([n.pose for n in nodes])
    poses = correct_scan_poses(scan_poses, np.array([n.scan_index for n in nodes]), before, after)
    refine = None
    if cfg.slam.refinement.enabled:
        # After a review the graph moves the scans near the decision and leaves the rest where
        # their last refinement put them: refining those again from there gives their pose back
        # (docs/benchmarks.md, "The pose graph"), and is most of a re-optimisation's time.
        only = None if first else moved_scans(scan_poses, poses, cfg.slam.refinement.rerefine_min_shift,
                                              math.radians(cfg.slam.refinement.rerefine_min_turn_deg))
        report(0.3, "refining every scan against the optimised map" if only is None else
               f"refining the {len(only)} scans the graph moved against the optimised map")
        poses, refine = refine_scan_poses(scans, nodes, poses, cfg.slam.refinement, cfg.slam.matching, cfg.map, only,
                                          windows)
    report(0.6, "rendering the sub-maps")
    for n in nodes:
        n.submap_index = None
    r = cfg.slam.refinement
    moved = moved_scans(before, after, r.rerefine_min_shift, math.radians(r.rerefine_min_turn_deg))
    unmoved = set() if moved is None else {n.index for n in nodes} - {nodes[i].index for i in moved}
    submaps = build_submaps(scans, nodes, cfg.map, lambda f, msg: report(0.6 + 0.35 * f, msg), previous, unmoved)
    old = {id(sm.grid) for sm in previous or []}
    return Reoptimised(nodes, poses, result, submaps, np.hypot(*(after[:, :2] - before[:, :2]).T), refine,
                       sum(id(sm.grid) in old for sm in submaps))
