"""The relation metric of Kümmerle et al. 2009, "On measuring the accuracy of SLAM algorithms".

For each reference relation (t1, t2, δ_ref), compare the estimated relative pose
δ_est = x(t1)^-1 ⊕ x(t2) with it: ε = δ_ref^-1 ⊕ δ_est. Report mean and standard deviation of
|ε_xy| (m) and |ε_θ| (degrees). Poses are looked up by their timestamp exactly as logged
(microsecond keys, as the relations file writes them).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from .. import se2
from ..errors import InputError


@dataclass
class RelationsResult:
    count: int
    missing: int
    trans_mean: float
    trans_std: float
    rot_mean_deg: float
    rot_std_deg: float
    trans_errors: np.ndarray
    rot_errors_deg: np.ndarray

    def as_dict(self) -> dict:
        return {
            "relations_evaluated": self.count,
            "relations_missing": self.missing,
            "translational_error_m": {"mean": self.trans_mean, "std": self.trans_std},
            "rotational_error_deg": {"mean": self.rot_mean_deg, "std": self.rot_std_deg},
        }

    def summary(self) -> str:
        return (
            f"translational error {self.trans_mean:.4f} ± {self.trans_std:.4f} m, "
            f"rotational error {self.rot_mean_deg:.3f} ± {self.rot_std_deg:.3f} deg "
            f"({self.count} relations, {self.missing} not evaluated)"
        )


def read_relations(path: str | Path) -> np.ndarray:
    """[R, 8] t1 t2 x y z roll pitch yaw."""
    path = Path(path)
    rows = []
    try:
        f = open(path)
    except OSError as e:
        raise InputError(path, f"cannot be read: {e.strerror}") from None
    with f:
        for lineno, line in enumerate(f, 1):
            if not line.strip() or line.startswith("#"):
                continue
            parts = line.split()
            if len(parts) != 8:
                raise InputError(path, f"expected 8 fields (t1 t2 x y z roll pitch yaw), got {len(parts)}", line=lineno)
            try:
                rows.append([float(p) for p in parts])
            except ValueError:
                raise InputError(path, "a field is not a number", line=lineno) from None
    if not rows:
        raise InputError(path, "has no relations")
    return np.array(rows, dtype=np.float64)


def _key(t: float) -> int:
    return int(round(t * 1e6))


def evaluate_relations(timestamps: np.ndarray, poses: np.ndarray, relations: np.ndarray) -> RelationsResult:
    index: dict[int, int] = {}
    for i, t in enumerate(timestamps):
        index.setdefault(_key(t), i)
    i1, i2, keep = [], [], []
    for r, (t1, t2) in enumerate(relations[:, :2]):
        a, b = index.get(_key(t1)), index.get(_key(t2))
        if a is not None and b is not None:
            i1.append(a)
            i2.append(b)
            keep.append(r)
    missing = len(relations) - len(keep)
    if not keep:
        raise InputError("relations", "no relation timestamp matches a pose of the trajectory "
                                      "(are the trajectory's timestamps the log's ipc timestamps?)")
    ref = relations[keep][:, [2, 3, 7]]
    est = se2.between(poses[i1], poses[i2])
    err = se2.between(ref, est)
    te = np.hypot(err[:, 0], err[:, 1])
    re = np.degrees(np.abs(err[:, 2]))
    return RelationsResult(len(keep), missing, float(te.mean()), float(te.std()),
                           float(re.mean()), float(re.std()), te, re)
