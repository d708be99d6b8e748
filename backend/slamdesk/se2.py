"""SE(2) pose algebra on arrays [..., 3] = (x, y, theta): the one place poses are composed,
inverted and angles wrapped, for every layer (readers, simulator, SLAM, loops, graph, cloud,
metrics). The numba kernels (slam/kernels.py) inline the same formulas."""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike


def wrap(a):
    return (np.asarray(a) + np.pi) % (2 * np.pi) - np.pi


def compose(a: ArrayLike, b: ArrayLike) -> np.ndarray:
    """a ⊕ b."""
    a, b = np.asarray(a, float), np.asarray(b, float)
    c, s = np.cos(a[..., 2]), np.sin(a[..., 2])
    out = np.empty(np.broadcast(a, b).shape)
    out[..., 0] = a[..., 0] + c * b[..., 0] - s * b[..., 1]
    out[..., 1] = a[..., 1] + s * b[..., 0] + c * b[..., 1]
    out[..., 2] = wrap(a[..., 2] + b[..., 2])
    return out


def inverse(a: ArrayLike) -> np.ndarray:
    a = np.asarray(a, float)
    c, s = np.cos(a[..., 2]), np.sin(a[..., 2])
    out = np.empty(a.shape)
    out[..., 0] = -c * a[..., 0] - s * a[..., 1]
    out[..., 1] = s * a[..., 0] - c * a[..., 1]
    out[..., 2] = wrap(-a[..., 2])
    return out


def between(a: ArrayLike, b: ArrayLike) -> np.ndarray:
    """a^-1 ⊕ b."""
    return compose(inverse(a), b)


def from_matrix(T: np.ndarray) -> np.ndarray:
    """The planar part (x, y, yaw) of a 4x4 transform."""
    return np.array([T[0, 3], T[1, 3], np.arctan2(T[1, 0], T[0, 0])])


def to_matrix(pose) -> np.ndarray:
    """The 4x4 transform of a planar pose (x, y, theta) with z = 0."""
    c, s = np.cos(pose[2]), np.sin(pose[2])
    T = np.eye(4)
    T[:2, :2] = [[c, -s], [s, c]]
    T[0, 3], T[1, 3] = pose[0], pose[1]
    return T
