"""How well a scan fixes the pose it is matched at: the information matrix of a point-to-line
match, from the scan's own surfaces, and the direction it leaves weakest.

A hit on a flat surface fixes the pose only across the surface (its normal n): the row
[n_x, n_y, n x p] of the match's Jacobian. A hit whose neighbourhood is no line (a corner, a
post, a door frame's edge) fixes both directions. Summed over the beams matched, J^T J is the
Gauss-Newton information in beams (each beam one unit of range noise); its translational part
with the rotation left free (the Schur complement) has an eigenvalue near zero along a plain
corridor: the scan says nothing about how far along the rig is, and a match there is pulled
towards where the map's scans were taken (bench/lo_corridor_bias.py)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from . import kernels

# the neighbourhood a surface is fitted to, and the most beams either side it reaches (a
# 0.25-degree laser puts ~60 hits in 0.25 m on a wall 1 m away)
NORMAL_RADIUS_M = 0.25
NORMAL_MAX_STEP = 40
NORMAL_MIN_POINTS = 5
# a fit whose minor variance is under this fraction of its major one is a line (a wall); a
# corner or a post spreads both ways
LINE_FLATNESS = 0.25
# where the beams are further apart than that neighbourhood allows (1 degree beyond ~6 m), the
# SPARSE_MIN_POINTS nearest hits within this, if they lie on a line (scan_information's `sparse`):
# a far end wall is what fixes how far along a corridor the rig is, and LiDAR odometry, whose
# local maps keep the hits to 40 m, matches it. Three, the fewest a line can be told by: a 1-degree
# laser puts 3 hits on a 1.8 m end wall 31 m ahead, and with 5 needed the wall fixed nothing
# (generated world 1014, a SICK at 1 degree: LiDAR odometry held the last second's mean velocity,
# the start from standing still in it, and fell 35 cm a second short)
SPARSE_RADIUS_M = 2.0
SPARSE_MIN_POINTS = 3


@dataclass(frozen=True)
class WeakDirection:
    information: float  # beams: the information along `direction` (the smallest)
    strongest: float  # beams: ... along the perpendicular
    direction: np.ndarray  # unit 2-vector in the frame the points were given in


def scan_information(ranges: np.ndarray, cosa: np.ndarray, sina: np.ndarray, beams: np.ndarray,
                     sparse: bool = True) -> np.ndarray:
    """The 3x3 information over (x, y, theta) of the sensor pose that the hits of `beams` give,
    in the sensor frame. `ranges`: every beam of the scan (NaN: no return), so that the
    surfaces are fitted to all of its hits; `beams`: the ones matched; `sparse`: surfaces fitted
    to hits as far apart as SPARSE_RADIUS_M too."""
    ranges = kernels.as_ranges(ranges)
    normals, flatness = kernels.scan_normals(ranges, cosa, sina, NORMAL_RADIUS_M, NORMAL_MAX_STEP, NORMAL_MIN_POINTS,
                                             SPARSE_RADIUS_M if sparse else 0.0, LINE_FLATNESS,
                                             SPARSE_MIN_POINTS)
    beams = np.asarray(beams)
    beams = beams[np.isfinite(flatness[beams])]
    px, py = ranges[beams] * cosa[beams], ranges[beams] * sina[beams]
    line = flatness[beams] < LINE_FLATNESS
    n = normals[beams[line]]
    J = np.column_stack([n[:, 0], n[:, 1], px[line] * n[:, 1] - py[line] * n[:, 0]])
    H = J.T @ J
    # the rest fix both directions: rows (1, 0, -py) and (0, 1, px)
    qx, qy = px[~line], py[~line]
    H[0, 0] += len(qx)
    H[1, 1] += len(qx)
    H[0, 2] -= qy.sum()
    H[1, 2] += qx.sum()
    H[2, 2] += float((qx * qx + qy * qy).sum())
    H[2, 0], H[2, 1] = H[0, 2], H[1, 2]
    return H


def weakest_direction(H: np.ndarray) -> WeakDirection:
    """The translation's weakest direction under information H [3x3], the rotation left free."""
    Htt = H[:2, :2] - np.outer(H[:2, 2], H[2, :2]) / H[2, 2] if H[2, 2] > 1e-9 else H[:2, :2]
    w, v = np.linalg.eigh(Htt)
    return WeakDirection(float(max(w[0], 0.0)), float(w[1]), v[:, 0])
