"""The pose graph and its optimisation (GTSAM).

Variables: one Pose2 per keyframe node (x), one Point2 per virtual landmark (l).
Factors:
  - odometry edges between consecutive nodes, Gaussian with the edge's information;
  - loop edges, the same but behind a robust kernel (Cauchy or Huber), so one wrong loop that was
    accepted automatically is down-weighted instead of bending the whole map; a loop a reviewer
    approved is trusted in full (a robust kernel would also ignore a large, right correction);
  - landmark observations: the landmark's position in the observing node's frame, as bearing and
    range (the operator's click has an isotropic error of `click_sigma` metres);
  - control points: a prior on a landmark's map position (its surveyed coordinates);
  - a prior on the first node, unless at least two control points fix the frame.
Levenberg-Marquardt; per-edge residuals (Mahalanobis distance and the robust weight) so QA can see
the edge that fights the others; marginal covariances on request."""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field, replace
from typing import Literal, Sequence

import gtsam
import numpy as np

from .. import se2


def X(i: int) -> int:
    return gtsam.symbol("x", i)


def L(i: int) -> int:
    """A landmark's key; negative ids are survey targets (their own letter: keys are unsigned)."""
    return gtsam.symbol("l", i) if i >= 0 else gtsam.symbol("t", -i)


@dataclass
class GraphEdge:
    node_from: int
    node_to: int
    delta: np.ndarray  # pose of node_to in node_from's frame
    information: np.ndarray  # 3x3
    kind: Literal["odometry", "loop"] = "odometry"
    ref: int | None = None  # e.g. the loop candidate it came from
    robust: bool = True  # for loops: behind the robust kernel (an approved loop is trusted in full)


@dataclass
class LandmarkObservation:
    landmark: int
    node: int
    xy_local: np.ndarray  # the landmark in the node's frame


@dataclass
class ControlPoint:
    landmark: int
    xy: np.ndarray  # surveyed map coordinates
    sigma: float = 0.005


@dataclass
class GraphOptions:
    robust_kernel: Literal["cauchy", "huber", "none"] = "cauchy"
    robust_scale: float = 1.0  # in units of the edge's own sigma (whitened residual)
    click_sigma: float = 0.05  # m, a landmark click in a sub-map image
    max_iterations: int = 100
    relative_tolerance: float = 1e-6
    marginals: bool = False
    # graduated robustness (as in GNC, Yang et al. 2020): the kernel starts this many times wider
    # and narrows by thirds, so a right loop with a large correction is not taken for an outlier
    # at the start, while a wrong one still ends down-weighted
    graduated_from: float = 1.0


@dataclass
class EdgeResidual:
    index: int  # into the edges list given
    kind: str
    ref: int | None
    mahalanobis: float  # sqrt(r^T I r) with r the edge's error at the optimum
    weight: float  # the robust kernel's weight at the optimum (1 for Gaussian edges)
    translation: float  # |error| in metres
    rotation_deg: float


@dataclass
class GraphResult:
    poses: dict[int, np.ndarray]  # node index -> (x, y, theta)
    landmarks: dict[int, np.ndarray]  # landmark id -> (x, y)
    residuals: list[EdgeResidual]
    landmark_residuals: dict[int, float]  # landmark id -> RMS click residual, m
    error_before: float
    error_after: float
    iterations: int
    seconds: float
    covariances: dict[int, np.ndarray] = field(default_factory=dict)  # node -> 3x3 (if asked)
    landmark_covariances: dict[int, np.ndarray] = field(default_factory=dict)


def _robust(base, opts: GraphOptions):
    if opts.robust_kernel == "none":
        return base
    est = (gtsam.noiseModel.mEstimator.Cauchy if opts.robust_kernel == "cauchy"
           else gtsam.noiseModel.mEstimator.Huber).Create(opts.robust_scale)
    return gtsam.noiseModel.Robust.Create(est, base)


def optimise(node_poses: dict[int, np.ndarray], edges: list[GraphEdge],
             observations: Sequence[LandmarkObservation] = (), controls: Sequence[ControlPoint] = (),
             opts: GraphOptions | None = None) -> GraphResult:
    """Optimise node poses (and landmark positions) starting from `node_poses`."""
    opts = opts or GraphOptions()
    t0 = time.perf_counter()
    scale = opts.robust_scale * opts.graduated_from
    first = None
    if opts.robust_kernel != "none" and any(e.kind == "loop" and e.robust for e in edges):
        while scale > opts.robust_scale * 1.0001:
            step = _optimise(node_poses, edges, observations, controls,
                             replace(opts, robust_scale=scale, marginals=False,
                                     max_iterations=min(opts.max_iterations, 10)))
            first = first or step
            node_poses = step.poses
            scale = max(opts.robust_scale, scale / 3.0)
    out = _optimise(node_poses, edges, observations, controls, opts)
    if first is not None:
        out.error_before = first.error_before
    out.seconds = time.perf_counter() - t0
    return out


def _optimise(node_poses, edges, observations, controls, opts: GraphOptions) -> GraphResult:
    t0 = time.perf_counter()
    graph = gtsam.NonlinearFactorGraph()
    values = gtsam.Values()
    # plain Python numbers in bulk: per-element numpy access cost as much as GTSAM's own solve
    for i, (x, y, th) in zip(node_poses, np.asarray(list(node_poses.values()), float).tolist()):
        values.insert(X(i), gtsam.Pose2(x, y, th))
    if edges:
        deltas = np.stack([np.asarray(e.delta, float) for e in edges]).tolist()
        infos = np.stack([np.asarray(e.information, float) for e in edges])
        infos = 0.5 * (infos + infos.transpose(0, 2, 1))  # GTSAM takes the matrix as given: make it symmetric
    for k, e in enumerate(edges):
        if e.node_from not in node_poses or e.node_to not in node_poses:
            raise ValueError(f"edge {k} ({e.kind}) joins node {e.node_from} and {e.node_to}, "
                             f"and not both are in the graph")
        noise = gtsam.noiseModel.Gaussian.Information(infos[k])
        if e.kind == "loop" and e.robust:
            noise = _robust(noise, opts)
        graph.add(gtsam.BetweenFactorPose2(X(e.node_from), X(e.node_to), gtsam.Pose2(*deltas[k]), noise))
    n_edge_factors = graph.size()

    # landmarks: initial position from the first observation, at the current node pose
    first_obs: dict[int, np.ndarray] = {}
    for o in observations:
        if o.node not in node_poses:
            raise ValueError(f"landmark {o.landmark} is observed from node {o.node}, which is not in the graph")
        if o.landmark not in first_obs:
            first_obs[o.landmark] = se2.compose(node_poses[o.node], np.array([*o.xy_local, 0.0]))[:2]
    controlled = {c.landmark: c for c in controls}
    for lid in set(first_obs) | set(controlled):
        xy = controlled[lid].xy if lid in controlled else first_obs[lid]
        values.insert(L(lid), gtsam.Point2(float(xy[0]), float(xy[1])))
    obs_factor_at = []
    for o in observations:
        x, y = float(o.xy_local[0]), float(o.xy_local[1])
        rng = max(math.hypot(x, y), 1e-3)
        noise = gtsam.noiseModel.Diagonal.Sigmas(np.array([opts.click_sigma / rng, opts.click_sigma]))
        obs_factor_at.append(graph.size())
        graph.add(gtsam.BearingRangeFactor2D(X(o.node), L(o.landmark), gtsam.Rot2(math.atan2(y, x)), rng, noise))
    for c in controls:
        graph.add(gtsam.PriorFactorPoint2(L(c.landmark), gtsam.Point2(float(c.xy[0]), float(c.xy[1])),
                                          gtsam.noiseModel.Isotropic.Sigma(2, c.sigma)))
    if len(controls) < 2:  # the map frame is the first node's, as the SLAM left it
        first = min(node_poses)
        p = node_poses[first]
        graph.add(gtsam.PriorFactorPose2(X(first), gtsam.Pose2(float(p[0]), float(p[1]), float(p[2])),
                                         gtsam.noiseModel.Diagonal.Sigmas(np.array([1e-4, 1e-4, 1e-5]))))

    params = gtsam.LevenbergMarquardtParams()
    params.setMaxIterations(opts.max_iterations)
    params.setRelativeErrorTol(opts.relative_tolerance)
    optimizer = gtsam.LevenbergMarquardtOptimizer(graph, values, params)
    error_before = graph.error(values)
    result = optimizer.optimize()

    poses = {}
    for i in node_poses:
        q = result.atPose2(X(i))
        poses[i] = np.array([q.x(), q.y(), q.theta()])
    landmarks = {lid: np.asarray(result.atPoint2(L(lid)), float) for lid in set(first_obs) | set(controlled)}

    residuals = _residuals(edges[:n_edge_factors], poses, opts)
    lm_sq: dict[int, list[float]] = {}
    for o in observations:
        pred = se2.between(poses[o.node], np.array([*landmarks[o.landmark], 0.0]))[:2]
        lm_sq.setdefault(o.landmark, []).append(float(np.sum((pred - o.xy_local) ** 2)))
    out = GraphResult(poses, landmarks, residuals, {k: math.sqrt(sum(v) / len(v)) for k, v in lm_sq.items()},
                      float(error_before), float(graph.error(result)), int(optimizer.iterations()),
                      time.perf_counter() - t0)
    if opts.marginals:
        marg = gtsam.Marginals(graph, result)
        out.covariances = {i: marg.marginalCovariance(X(i)) for i in node_poses}
        out.landmark_covariances = {lid: marg.marginalCovariance(L(lid)) for lid in landmarks}
    return out


def _residuals(edges: list[GraphEdge], poses: dict[int, np.ndarray], opts: GraphOptions) -> list[EdgeResidual]:
    """Every edge's error at the optimum, its Mahalanobis length and the robust kernel's weight:
    all edges at once (one per node on a long walk: a Python loop over them cost twice the solve)."""
    if not edges:
        return []
    at = {i: k for k, i in enumerate(poses)}
    P = np.stack(list(poses.values()))
    a = P[[at[e.node_from] for e in edges]]
    b = P[[at[e.node_to] for e in edges]]
    D = np.stack([np.asarray(e.delta, float) for e in edges])
    info = np.stack([np.asarray(e.information, float) for e in edges])
    err = se2.between(se2.compose(a, D), b)
    maha = np.sqrt(np.maximum(np.einsum("ki,kij,kj->k", err, info, err), 0.0))
    c = opts.robust_scale
    if opts.robust_kernel == "cauchy":
        kernel = 1.0 / (1.0 + (maha / c) ** 2)
    else:
        kernel = np.minimum(1.0, c / np.maximum(maha, 1e-12))
    robust = np.array([e.kind == "loop" and e.robust and opts.robust_kernel != "none" for e in edges])
    weight = np.where(robust, kernel, 1.0)
    trans = np.hypot(err[:, 0], err[:, 1])
    rot = np.degrees(np.abs(err[:, 2]))
    return [EdgeResidual(k, e.kind, e.ref, float(maha[k]), float(weight[k]), float(trans[k]), float(rot[k]))
            for k, e in enumerate(edges)]


def correct_scan_poses(scan_poses: np.ndarray, node_scans: np.ndarray, before: np.ndarray,
                       after: np.ndarray) -> np.ndarray:
    """Every scan's pose after an optimisation: the node corrections (after ⊕ before^-1, in the
    map frame) interpolated between the nodes on either side, applied to the scan's pose before.
    Keeps the fine motion between nodes that the nodes alone do not have."""
    order = np.argsort(node_scans)
    node_scans, before, after = node_scans[order], before[order], after[order]
    corr = se2.compose(after, se2.inverse(before))
    k = np.arange(len(scan_poses))
    c = np.empty((len(scan_poses), 3))
    c[:, 0] = np.interp(k, node_scans, corr[:, 0])
    c[:, 1] = np.interp(k, node_scans, corr[:, 1])
    c[:, 2] = np.interp(k, node_scans, np.unwrap(corr[:, 2]))
    return se2.compose(c, scan_poses)
