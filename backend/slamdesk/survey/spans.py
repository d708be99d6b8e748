"""Spans: a pair of targets, its horizontal and 3D distances in the map, and how they compare
with a reference distance (a total station's) against a tolerance."""

from __future__ import annotations

import csv
import io
import math
from dataclasses import asdict, dataclass, field

import numpy as np

from ..errors import InputError

DEFAULT_TOLERANCE = 0.05  # m: the paper's figure
REFERENCE_KINDS = ("3d", "horizontal")


@dataclass
class SpanResult:
    name: str
    target_a: str
    target_b: str
    horizontal_m: float | None  # None: a target is not located in the map yet
    distance_3d_m: float | None
    reference_m: float | None
    reference_kind: str
    tolerance_m: float
    error_m: float | None  # measured - reference (signed)
    error_pct: float | None
    passed: bool | None  # None: nothing to compare
    # the weak stretches (their ids) the span runs across: the map does not vouch for its length
    weak_stretches: list[int] = field(default_factory=list)

    @property
    def verified_by_map(self) -> bool | None:
        """False where the span runs across a weak stretch; None where it is not located."""
        return None if self.distance_3d_m is None else not self.weak_stretches

    def to_dict(self) -> dict:
        return {**asdict(self), "verified_by_map": self.verified_by_map}


@dataclass(frozen=True)
class StretchPath:
    """A weak stretch as the survey sees it: its id, the path through it [M, 2] (map frame) and,
    where the scans left one direction unfixed, that axis (degrees, mod 180)."""

    id: int
    path: np.ndarray
    direction_deg: float | None = None
    scans: tuple[int, int] | None = None  # its first and last scan


def stretches_across(pa, pb, stretches: list[StretchPath], band: float = 0.25, min_band_m: float = 1.5,
                     min_cos: float = 0.5, between_scans: list[tuple[int, int]] | None = None) -> list[int]:
    """The stretches that lie between two targets: some of the path's points project inside
    the segment a-b and lie within `band` of its length (at least `min_band_m`) of it, and, given
    pairs of scans where the walk passed the two targets (`between_scans`: one pass by each,
    every pairing of them; targets.passes_near), the rig walked through it between the two scans
    of at least one pair (the map between the targets was built through it on that walk). A
    stretch that is loose along one axis only counts if the span runs along that axis within 60
    degrees (|cos| >= `min_cos`): a corridor that may slide along itself does not change a span
    across it."""
    a = np.asarray(pa, float)[:2]
    d = np.asarray(pb, float)[:2] - a
    length = float(np.hypot(*d))
    if length <= 0:
        return []
    u = d / length
    reach = max(band * length, min_band_m)
    out = []
    spans = None if between_scans is None else [(min(p), max(p)) for p in between_scans]
    for st in stretches:
        if spans is not None and st.scans is not None and \
                not any(st.scans[1] >= lo and st.scans[0] <= hi for lo, hi in spans):
            continue
        if st.direction_deg is not None:
            t = math.radians(st.direction_deg)
            if abs(u[0] * math.cos(t) + u[1] * math.sin(t)) < min_cos:
                continue
        q = np.asarray(st.path, float)[:, :2] - a
        along = q @ u
        across = np.abs(q[:, 0] * u[1] - q[:, 1] * u[0])
        if np.any((along > 0) & (along < length) & (across <= reach)):
            out.append(st.id)
    return out


def measure(name: str, a: str, b: str, pa, pb, reference: float | None, reference_kind: str = "3d",
            tolerance: float = DEFAULT_TOLERANCE) -> SpanResult:
    """The span between map points pa and pb (xyz, or None where a target is not located)."""
    if reference_kind not in REFERENCE_KINDS:
        raise ValueError(f"reference kind must be one of {REFERENCE_KINDS}, not {reference_kind!r}")
    if pa is None or pb is None:
        return SpanResult(name, a, b, None, None, reference, reference_kind, tolerance, None, None, None)
    d = np.asarray(pb, np.float64) - np.asarray(pa, np.float64)
    horizontal = float(math.hypot(d[0], d[1]))
    d3 = float(np.linalg.norm(d))
    err = pct = passed = None
    if reference is not None:
        measured = d3 if reference_kind == "3d" else horizontal
        err = measured - reference
        pct = 100.0 * err / reference if reference > 0 else None
        passed = abs(err) <= tolerance
    return SpanResult(name, a, b, horizontal, d3, reference, reference_kind, tolerance, err, pct, passed)


def summarise(results: list[SpanResult]) -> dict:
    """Mean signed error, RMSE, largest absolute error, and the pass count over the spans that
    have a reference."""
    errs = np.array([r.error_m for r in results if r.error_m is not None], float)
    return {"spans": len(results), "with_reference": int(errs.size),
            "mean_error_m": float(errs.mean()) if errs.size else None,
            "mean_abs_error_m": float(np.abs(errs).mean()) if errs.size else None,
            "rmse_m": float(np.sqrt(np.mean(errs ** 2))) if errs.size else None,
            "max_abs_error_m": float(np.abs(errs).max()) if errs.size else None,
            "passed": sum(1 for r in results if r.passed), "failed": sum(1 for r in results if r.passed is False),
            "not_located": sum(1 for r in results if r.distance_3d_m is None),
            "not_verified_by_map": sum(1 for r in results if r.verified_by_map is False)}


def read_references_csv(text: str, name: str = "references.csv") -> list[tuple[str, str, float, str, float]]:
    """`a,b,distance[,kind[,tolerance]]` rows: reference distances between two targets (kind 3d,
    the slope distance a total station measures, or horizontal; tolerance in m)."""
    out = []
    for lineno, row in enumerate(csv.reader(io.StringIO(text)), start=1):
        cells = [c.strip() for c in row]
        if not cells or not "".join(cells) or cells[0].startswith("#"):
            continue
        if lineno == 1 and cells[0].lower() in ("a", "from", "target_a"):
            continue
        if len(cells) < 3:
            raise InputError(name, f"expected a,b,distance[,kind[,tolerance]], got {len(cells)} fields", line=lineno)
        try:
            dist = float(cells[2])
        except ValueError:
            raise InputError(name, f"{cells[2]!r} is not a number", line=lineno, field="distance") from None
        if not (dist > 0 and math.isfinite(dist)):
            raise InputError(name, "the distance must be positive", line=lineno, field="distance")
        kind = cells[3].lower() if len(cells) > 3 and cells[3] else "3d"
        if kind not in REFERENCE_KINDS:
            raise InputError(name, f"kind must be 3d or horizontal, not {cells[3]!r}", line=lineno, field="kind")
        tol = DEFAULT_TOLERANCE
        if len(cells) > 4 and cells[4]:
            try:
                tol = float(cells[4])
            except ValueError:
                raise InputError(name, f"{cells[4]!r} is not a number", line=lineno, field="tolerance") from None
            if tol <= 0:
                raise InputError(name, "the tolerance must be positive", line=lineno, field="tolerance")
        if cells[0] == cells[1]:
            raise InputError(name, "a span needs two different targets", line=lineno, field="b")
        out.append((cells[0], cells[1], dist, kind, tol))
    if not out:
        raise InputError(name, "holds no reference distances (expected a,b,distance rows)")
    return out
