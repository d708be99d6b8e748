"""Scan matching against a map built from scans: a pose and its covariance.

The same kernels as the particle filter (kernels.py): GMapping's likelihood field on the mean
hit points, a correlative window search when the start is uncertain, hill climbing, and the
covariance of the Gaussian fitted to the likelihood around the optimum."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ..config import MapConfig, SlamConfig
from . import kernels, se2
from .rbpf import ParticleFilter


@dataclass
class MatchResult:
    pose: np.ndarray  # base pose (x, y, theta) in the map frame
    covariance: np.ndarray  # 3x3
    score: float
    matched_fraction: float  # of the beams with a return, those that found a wall


class ScanMatcher:
    """A map made of scans at known poses, to match other scans against."""

    def __init__(self, angles: np.ndarray, mount: np.ndarray, range_max: float, slam: SlamConfig | None = None,
                 map_cfg: MapConfig | None = None):
        self.slam = (slam or SlamConfig()).model_copy(update={"particles": 1})
        self._pf = ParticleFilter(self.slam, map_cfg or MapConfig(), angles, mount, range_max)

    def add_scan(self, base_pose: np.ndarray, ranges: np.ndarray) -> None:
        self._pf.X[0] = base_pose
        self._pf._integrate(ranges)

    def match(self, ranges: np.ndarray, initial: np.ndarray, window_xy: float = 0.0,
              window_theta_deg: float = 0.0) -> MatchResult:
        pf, cfg = self._pf, self.slam
        m = pf.maps
        r = ranges[pf.match_idx]
        args = (m.TAB[0], m.t0, m.C, m.shift, pf.res, m.half)
        lik = (cfg.occupied_threshold, pf.kernel, pf.sig2_score, pf.sig2_lik, pf.null_lik)
        x, y, th = se2.compose(initial, pf.mount)
        if window_xy > 0 or window_theta_deg > 0:
            x, y, th, _ = kernels.correlative_search(*args, x, y, th, r, pf.cos_m, pf.sin_m, *lik, window_xy,
                                                     2 * pf.res, math.radians(window_theta_deg), math.radians(1.0))
        x, y, th, score = kernels.hill_climb(*args, x, y, th, r, pf.cos_m, pf.sin_m, *lik, cfg.match_linear_step,
                                             cfg.match_angular_step, cfg.match_iterations)
        _, _, matched = kernels.score_pose(*args, x, y, th, r, pf.cos_m, pf.sin_m, *lik)
        base = se2.compose(np.array([x, y, th]), se2.inverse(pf.mount))
        # the likelihood's own spread: no motion prior (zero inverse variances)
        step_xy, step_th = pf.res / 2, math.radians(0.5)
        mu, cov, _ = kernels.likelihood_gaussian(
            *args, base[0], base[1], base[2], r, pf.cos_m, pf.sin_m, *lik, step_xy, step_th,
            base[0], base[1], base[2], 0.0, 0.0, 0.0, pf.mount)
        # a likelihood sharper than the sampling grid puts all weight on one sample: the grid
        # cannot resolve less than its step (uniform quantisation: step^2 / 12)
        cov = cov + np.diag([step_xy ** 2 / 12, step_xy ** 2 / 12, step_th ** 2 / 12])
        valid = max(int(np.isfinite(r).sum()), 1)
        return MatchResult(base, cov, float(score), matched / valid)
