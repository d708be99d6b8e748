"""Targets: named points in the map, anchored to the nearest node so that they follow the map
when the graph is re-optimised; target lists in CSV."""

from __future__ import annotations

import csv
import io
import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..errors import InputError

ROLES = ("control", "check", "clicked")


@dataclass
class Anchor:
    node_index: int
    local_xy: np.ndarray  # in the node's frame
    z: float


@dataclass
class SurveyedTarget:
    name: str
    xyz: np.ndarray
    role: str


def anchor_point(xyz, node_indices: np.ndarray, node_poses: np.ndarray) -> Anchor:
    """The node nearest to the point (in the plane) and the point in that node's frame."""
    p = np.asarray(xyz, np.float64)
    k = int(np.argmin(np.hypot(node_poses[:, 0] - p[0], node_poses[:, 1] - p[1])))
    x, y, th = node_poses[k]
    c, s = math.cos(th), math.sin(th)
    dx, dy = p[0] - x, p[1] - y
    return Anchor(int(node_indices[k]), np.array([c * dx + s * dy, -s * dx + c * dy]), float(p[2]))


# a pass of the walk whose nearest node lies within this of the nearest node of all passed the
# same place (the office loop's middle: two passes 3 cm apart); a corridor behind a wall is further
PASS_MARGIN_M = 0.5


def passes_near(xy, node_scans: np.ndarray, node_xy: np.ndarray, margin: float = PASS_MARGIN_M) -> list[int]:
    """The scan of the nearest node of each pass of the walk by a point: the nodes (in walk
    order) within `margin` of the nearest one's distance, split where they stop being
    consecutive, each run's nearest. A target is anchored to one of them, the nearest; the map
    around it was built on every pass."""
    d = np.hypot(node_xy[:, 0] - xy[0], node_xy[:, 1] - xy[1])
    if not len(d):
        return []
    near = np.flatnonzero(d <= d.min() + margin)
    runs = np.split(near, np.flatnonzero(np.diff(near) > 1) + 1)
    return [int(node_scans[r[np.argmin(d[r])]]) for r in runs]


def locate(anchor: Anchor, pose) -> np.ndarray:
    """The anchored point in the map, at its node's (current) pose."""
    x, y, th = pose
    c, s = math.cos(th), math.sin(th)
    lx, ly = anchor.local_xy
    return np.array([x + c * lx - s * ly, y + s * lx + c * ly, anchor.z])


def read_targets_csv(source: str | Path, default_role: str = "check", name: str = "targets.csv") \
        -> list[SurveyedTarget]:
    """`id,x,y,z[,role]` rows (a header line is optional; '#' starts a comment), as a total
    station exports them. Errors name the line and the field."""
    if default_role not in ("control", "check"):
        raise InputError(name, f"role must be control or check, not {default_role!r}", field="role")
    if isinstance(source, Path):
        name, text = str(source), source.read_text()
    else:
        text = source
    out, seen = [], set()
    for lineno, row in enumerate(csv.reader(io.StringIO(text)), start=1):
        if not row or not "".join(row).strip() or row[0].strip().startswith("#"):
            continue
        cells = [c.strip() for c in row]
        if lineno == 1 and cells[0].lower() in ("id", "name", "target"):
            continue  # the header
        if len(cells) < 4:
            raise InputError(name, f"expected id,x,y,z[,role], got {len(cells)} fields", line=lineno)
        try:
            xyz = np.array([float(c) for c in cells[1:4]])
        except ValueError:
            bad = next(i for i, c in enumerate(cells[1:4]) if not _is_float(c))
            raise InputError(name, f"{cells[1 + bad]!r} is not a number", line=lineno, field="xyz"[bad]) from None
        if not np.isfinite(xyz).all():
            raise InputError(name, "coordinates must be finite", line=lineno)
        role = cells[4].lower() if len(cells) > 4 and cells[4] else default_role
        if role not in ("control", "check"):
            raise InputError(name, f"role must be control or check, not {cells[4]!r}", line=lineno, field="role")
        if not cells[0]:
            raise InputError(name, "the target has no id", line=lineno, field="id")
        if cells[0] in seen:
            raise InputError(name, f"target {cells[0]!r} appears twice", line=lineno, field="id")
        seen.add(cells[0])
        out.append(SurveyedTarget(cells[0], xyz, role))
    if not out:
        raise InputError(name, "holds no targets (expected id,x,y,z[,role] rows)")
    return out


def _is_float(s: str) -> bool:
    try:
        float(s)
        return True
    except ValueError:
        return False
