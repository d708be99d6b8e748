"""TUM trajectory files: `t x y z qx qy qz qw`, planar poses (rotation about z)."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from ..errors import InputError


def format_time(t: float) -> str:
    """Microseconds as logs write them (976052857.337530), or more digits when needed to be exact."""
    s = f"{t:.6f}"
    return s if float(s) == t else repr(t)


def write_tum(path: Path, t: np.ndarray, poses: np.ndarray) -> None:
    """TUM trajectory: `t x y z qx qy qz qw`, one line per pose, rotation about z."""
    with open(path, "w") as f:
        # tolist(): Python floats, whose repr is the shortest string that reads back exactly.
        for ti, (x, y, th) in zip(np.asarray(t).tolist(), np.asarray(poses).tolist()):
            f.write(f"{format_time(ti)} {x!r} {y!r} 0 0 0 {math.sin(th / 2)!r} {math.cos(th / 2)!r}\n")


def read_tum(path: Path) -> tuple[np.ndarray, np.ndarray]:
    ts, ps = [], []
    with open(path) as f:
        for lineno, line in enumerate(f, 1):
            if not line.strip() or line.startswith("#"):
                continue
            parts = line.split()
            if len(parts) != 8:
                raise InputError(path, f"expected 8 fields (t x y z qx qy qz qw), got {len(parts)}", line=lineno)
            try:
                v = [float(p) for p in parts]
            except ValueError:
                raise InputError(path, "a field is not a number", line=lineno) from None
            qx, qy, qz, qw = v[4:8]
            yaw = math.atan2(2 * (qw * qz + qx * qy), 1 - 2 * (qy * qy + qz * qz))
            ts.append(v[0])
            ps.append((v[1], v[2], yaw))
    return np.array(ts, dtype=np.float64), np.array(ps, dtype=np.float64).reshape(-1, 3)
