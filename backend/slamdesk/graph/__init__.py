"""The pose graph (nodes, odometry and loop edges, virtual landmarks, control points) and its
optimisation with GTSAM."""

from .change import TrajectoryChange, trajectory_change
from .pose_graph import (ControlPoint, EdgeResidual, GraphEdge, GraphOptions, GraphResult, LandmarkObservation,
                         correct_scan_poses, optimise)
from .reoptimise import Reoptimised, reoptimise

__all__ = ["ControlPoint", "EdgeResidual", "GraphEdge", "GraphOptions", "GraphResult", "LandmarkObservation",
           "Reoptimised", "TrajectoryChange", "correct_scan_poses", "optimise", "reoptimise", "trajectory_change"]
