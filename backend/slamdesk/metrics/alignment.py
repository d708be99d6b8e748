"""Laying an estimated trajectory on the truth: the map's frame is its first pose, so its position
error is judged after the rigid motion that fits it best (what spans between targets see)."""

from __future__ import annotations

import numpy as np


def rigid_fit_2d(est: np.ndarray, truth: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The rotation R [2, 2] and translation t [2] minimising sum |R est_i + t - truth_i|^2
    (Kabsch / Umeyama without scale) over matched points [N, 2]."""
    ma, mb = est.mean(0), truth.mean(0)
    U, _, Vt = np.linalg.svd((truth - mb).T @ (est - ma))
    R = U @ np.diag([1.0, np.sign(np.linalg.det(U @ Vt))]) @ Vt
    return R, mb - R @ ma
