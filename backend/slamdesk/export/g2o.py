"""g2o text format: VERTEX_SE2 id x y theta; EDGE_SE2 i j dx dy dtheta + upper-triangular information."""

from __future__ import annotations

from pathlib import Path

import numpy as np


def write_g2o(path: Path, node_poses: dict[int, np.ndarray], edges: list[tuple[int, int, np.ndarray, np.ndarray]],
              fixed: int | None = 0) -> None:
    with open(path, "w") as f:
        for i in sorted(node_poses):
            x, y, th = np.asarray(node_poses[i], dtype=float).tolist()
            f.write(f"VERTEX_SE2 {i} {x!r} {y!r} {th!r}\n")
        if fixed is not None and fixed in node_poses:
            f.write(f"FIX {fixed}\n")
        for a, b, d, info in edges:
            I = np.asarray(info, dtype=float).tolist()
            d = np.asarray(d, dtype=float).tolist()
            f.write(f"EDGE_SE2 {a} {b} {d[0]!r} {d[1]!r} {d[2]!r} "
                    f"{I[0][0]!r} {I[0][1]!r} {I[0][2]!r} {I[1][1]!r} {I[1][2]!r} {I[2][2]!r}\n")
