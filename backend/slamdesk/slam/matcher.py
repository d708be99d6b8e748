"""Scan matching against a map built from scans: a pose and its covariance.

The same kernels as the particle filter (kernels.py): GMapping's likelihood field on the mean
hit points and hill climbing, and the covariance of the Gaussian fitted to the likelihood around
the optimum. When the start is uncertain, a correlative search of a window first, on a dense
likelihood field (the distance transform of the scans' end points, Olson 2009), where each pose
costs one lookup per beam."""

from __future__ import annotations

import math
from dataclasses import dataclass

import cv2
import numpy as np

from ..config import FilterConfig, MapConfig, MatchConfig
from .. import se2
from . import kernels
from .rbpf import ParticleFilter


@dataclass
class MatchResult:
    pose: np.ndarray  # base pose (x, y, theta) in the map frame
    covariance: np.ndarray  # 3x3
    score: float
    matched_fraction: float  # of the beams with a return, those that found a wall
    search_score: float = 0.0  # the window search's mean field value (0..1), if it searched


class ScanMatcher:
    """A map made of scans at known poses, to match other scans against."""

    def __init__(self, angles: np.ndarray, mount: np.ndarray, range_max: float, matching: MatchConfig | None = None,
                 map_cfg: MapConfig | None = None, search_sigma: float = 0.1, beams: np.ndarray | None = None):
        self.matching = matching or MatchConfig()
        # the filter's map machinery with one particle: its tiles only store the map, each
        # read the same whatever their size
        self._pf = ParticleFilter(FilterConfig(particles=1), self.matching, map_cfg or MapConfig(), angles, mount,
                                  range_max, beams=beams, all_in_memory=True)
        self.search_sigma = search_sigma
        self._points: list[np.ndarray] = []
        self._field: tuple[np.ndarray, float, float] | None = None  # (field, x0, y0), made on demand

    def add_scan(self, base_pose: np.ndarray, ranges: np.ndarray) -> None:
        pf = self._pf
        ranges = kernels.as_ranges(ranges)
        pf.X[0] = base_pose
        pf._integrate(ranges)
        s = se2.compose(base_pose, pf.mount)
        ok = np.isfinite(ranges) & (ranges < pf.max_free)
        a = pf.angles[ok] + s[2]
        self._points.append(np.stack([s[0] + ranges[ok] * np.cos(a), s[1] + ranges[ok] * np.sin(a)], 1))
        self._field = None

    def clear(self) -> None:
        """Forget every scan (keeps the memory, for the next map)."""
        m = self._pf.maps
        m.nfree = kernels.clear_table(m.TAB, 0, m.REF, m.FREE, m.nfree)
        self._points, self._field = [], None

    def _search_field(self):
        """exp(-d^2 / 2 sigma^2) of the distance d to the nearest end point, on the map's cells."""
        if self._field is None:
            res = self._pf.res
            P = np.concatenate(self._points) if self._points else np.zeros((1, 2))
            margin = 4 * self.search_sigma + res
            lo = P.min(0) - margin
            shape = np.ceil((P.max(0) + margin - lo) / res).astype(int) + 1
            occ = np.full((shape[0], shape[1]), 255, np.uint8)
            ij = np.floor((P - lo) / res).astype(int)
            occ[ij[:, 0], ij[:, 1]] = 0
            d = cv2.distanceTransform(occ, cv2.DIST_L2, 5) * res
            F = np.exp(-0.5 * (d / self.search_sigma) ** 2).astype(np.float32)
            self._field = (F, float(lo[0]), float(lo[1]))
        return self._field

    def match(self, ranges: np.ndarray, initial: np.ndarray, window_xy: float = 0.0,
              window_theta_deg: float = 0.0) -> MatchResult:
        """The best pose of the scan near `initial`; with a window, searched in it first."""
        pf, matching = self._pf, self.matching
        m = pf.maps
        r = pf.match_ranges(ranges)
        tm, beams, lik = pf.tile_map(m.TAB[0]), pf.beam_set(r), pf.likelihood()
        x, y, th = se2.compose(initial, pf.mount)
        search_score = 0.0
        if window_xy > 0 or window_theta_deg > 0:
            F, ox, oy = self._search_field()
            step = self.search_sigma
            x, y, th, search_score = kernels.field_search(
                F, ox, oy, pf.res, x, y, th, r, pf.cos_m, pf.sin_m, window_xy, step,
                math.radians(window_theta_deg), math.radians(1.0))
            # from the search's grid into the fine basin: a wider scoring window first
            x, y, th, _ = kernels.hill_climb(tm, x, y, th, beams, pf.likelihood(3), step / 2, math.radians(0.5),
                                             matching.iterations, 0)
        x, y, th, score = kernels.hill_climb(tm, x, y, th, beams, lik, matching.linear_step,
                                             matching.angular_step, *matching.climb(matching.iterations, finished_map=True))
        _, _, matched = kernels.score_pose(tm, x, y, th, beams, lik)
        base = se2.compose(np.array([x, y, th]), se2.inverse(pf.mount))
        # the likelihood's own spread: no motion prior (zero inverse variances)
        step_xy, step_th = pf.res / 2, math.radians(0.5)
        mu, cov, _ = kernels.likelihood_gaussian(tm, base[0], base[1], base[2], beams, lik, step_xy, step_th,
                                                 base[0], base[1], base[2], 0.0, 0.0, 0.0, pf.mount)
        # a likelihood sharper than the sampling grid puts all weight on one sample: the grid
        # cannot resolve less than its step (uniform quantisation: step^2 / 12)
        cov = cov + np.diag([step_xy ** 2 / 12, step_xy ** 2 / 12, step_th ** 2 / 12])
        valid = max(int(np.isfinite(r).sum()), 1)
        return MatchResult(base, cov, float(score), matched / valid, float(search_score))

    def refine(self, ranges: np.ndarray, base_poses: np.ndarray, linear_step: float = 0.02,
               angular_step: float = 0.01, iterations: int = 5) -> tuple[np.ndarray, np.ndarray]:
        """Hill-climb many scans [N, beams] from their poses [N, 3], in parallel. Returns (base
        poses [N, 3], matched fraction [N])."""
        pf = self._pf
        m = pf.maps
        if pf.smooth_half == 0:
            r = np.ascontiguousarray(pf.matchable(kernels.as_ranges(ranges)[:, pf.match_idx]))
        else:
            r = np.stack([pf.match_ranges(row) for row in ranges])
        sensor = se2.compose(base_poses, pf.mount)
        out, matched = kernels.refine_poses(pf.tile_map(m.TAB[0]), sensor, r, pf.cos_m, pf.sin_m, pf.likelihood(),
                                            linear_step, angular_step, *self.matching.climb(iterations, finished_map=True))
        valid = np.maximum(np.isfinite(r).sum(1), 1)
        return se2.compose(out, se2.inverse(pf.mount)), matched / valid
