"""LiDAR loop candidates: for recordings without images (the Freiburg logs), and for what the camera
misses. A query every `query_every_m` of trajectory: the earlier nodes, at least `min_travel_m` of
trajectory back, that lie within a radius of the query node in the current estimate (the radius
grows with the trajectory between them, as the drift may), seen from a similar heading; the
closest one is verified (verify.py) with a window that grows the same way."""

from __future__ import annotations

import math
from typing import Callable

import numpy as np

from ..config import LoopConfig
from .. import se2
from .verify import LoopCandidate, LoopVerifier


def lidar_candidates(verifier: LoopVerifier, cfg: LoopConfig,
                     progress: Callable[[float, str], None] | None = None) -> list[LoopCandidate]:
    s, P = verifier.travelled, verifier.poses
    out: list[LoopCandidate] = []
    last_query = -math.inf
    n = len(P)
    max_dth = math.radians(cfg.max_heading_diff_deg)
    queries = 0
    for b in range(n):
        if s[b] - last_query < cfg.query_every_m:
            continue
        last_query = s[b]
        earlier = np.flatnonzero(s < s[b] - cfg.min_travel_m)
        if earlier.size:
            gap = s[b] - s[earlier]
            radius = np.minimum(cfg.search_radius_m + cfg.drift_per_m * gap, cfg.max_search_radius_m)
            dist = np.hypot(P[earlier, 0] - P[b, 0], P[earlier, 1] - P[b, 1])
            dth = np.abs(se2.wrap(P[earlier, 2] - P[b, 2]))
            ok = (dist <= radius) & (dth <= max_dth)
            if ok.any():
                # the most similar view: near, and turned little (1 rad counts as 1 m)
                cost = dist[ok] + dth[ok]
                a = int(earlier[ok][np.argmin(cost)])
                g = s[b] - s[a]
                window = min(cfg.window_m + cfg.drift_per_m * g, cfg.max_window_m)
                window_deg = min(cfg.window_deg + cfg.drift_deg_per_m * g, cfg.max_window_deg)
                queries += 1
                cand = verifier.verify(a, b, window, window_deg, "lidar")
                if cand is not None:
                    out.append(cand)
        if progress and b % 50 == 0:
            progress(b / n, f"LiDAR loops: node {b}/{n}, {queries} verified, {len(out)} candidates")
    return out
