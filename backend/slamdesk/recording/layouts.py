"""Scans whose layouts change within one stream: each scan with its own start angle, increment and
count (the Freiburg hospital log interleaves four: start -90, -89.75, -89.5, -89.25 degrees, 180
or 181 readings of 1 degree).

They are laid on one angular grid fine enough for all of them (0.25 degrees there): a scan's beams
fill the slots of its layout, every other slot is NaN (no reading). Every consumer sees one array
of ranges and one set of angles; only the choice of beams to match per scan needs to know the
layouts (`ScanStream.match_beams`), so that every scan keeps its share of the matched beams.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

# the finest grid tried: the increment divided by this (0.25 degrees from 1 degree needs 4)
MAX_SUBDIVISION = 16
# slots of the merged grid at most (the densest 2D LiDARs have a few thousand beams)
MAX_SLOTS = 100_000


@dataclass
class Layout:
    angle_min: float  # radians
    angle_increment: float
    count: int


class LayoutError(ValueError):
    """Layouts that share no angular grid; `index` is the first scan that does not fit."""

    def __init__(self, index: int, message: str):
        super().__init__(message)
        self.index = index


def merge_layouts(layouts: list[Layout], ranges: list[np.ndarray]) -> tuple[np.ndarray, float, float, np.ndarray | None,
                                                                         np.ndarray | None]:
    """One scan per entry. Returns (ranges [N, B] float32, angle_min, angle_increment, layout table
    [L, 3] int64 (first slot, slot step, count) or None, each scan's layout [N] or None); None
    where every scan has the first one's layout."""
    first = layouts[0]
    same = all(_same(lay, first) for lay in layouts)
    if same:
        return np.stack(ranges).astype(np.float32), first.angle_min, first.angle_increment, None, None
    distinct: list[Layout] = []
    which = np.empty(len(layouts), np.int64)
    for k, lay in enumerate(layouts):
        for i, d in enumerate(distinct):
            if _same(lay, d):
                which[k] = i
                break
        else:
            if lay.angle_increment == 0 or lay.count < 1:
                raise LayoutError(k, f"a scan layout with increment {lay.angle_increment} and {lay.count} readings")
            distinct.append(lay)
            which[k] = len(distinct) - 1
    sign = math.copysign(1.0, first.angle_increment)
    if any(math.copysign(1.0, d.angle_increment) != sign for d in distinct):
        k = int(np.flatnonzero([math.copysign(1.0, layouts[j].angle_increment) != sign
                                for j in range(len(layouts))])[0])
        raise LayoutError(k, "the scans sweep in opposite directions")
    start = min(d.angle_min for d in distinct) if sign > 0 else max(d.angle_min for d in distinct)
    finest = min(abs(d.angle_increment) for d in distinct)
    for m in range(1, MAX_SUBDIVISION + 1):
        g = sign * finest / m
        firsts = [(d.angle_min - start) / g for d in distinct]
        steps = [d.angle_increment / g for d in distinct]
        if all(abs(v - round(v)) < 1e-3 for v in firsts + steps):
            break
    else:
        bad = next(i for i, d in enumerate(distinct) if i > 0)
        k = int(np.flatnonzero(which == bad)[0])
        lay = distinct[bad]
        raise LayoutError(k, f"a scan layout (start {math.degrees(lay.angle_min):.4f} deg, increment "
                             f"{math.degrees(lay.angle_increment):.4f} deg) shares no angular grid of up to "
                             f"1/{MAX_SUBDIVISION} of the increment with the first "
                             f"(start {math.degrees(first.angle_min):.4f} deg)")
    table = np.array([[round(f), round(s), d.count] for f, s, d in zip(firsts, steps, distinct)], np.int64)
    slots = int((table[:, 0] + table[:, 1] * (table[:, 2] - 1)).max()) + 1
    if slots > MAX_SLOTS:
        raise LayoutError(0, f"the scan layouts need {slots} slots of {math.degrees(abs(g)):.4f} deg; at most "
                             f"{MAX_SLOTS}")
    out = np.full((len(ranges), slots), np.nan, np.float32)
    for k, r in enumerate(ranges):
        f, s, n = table[which[k]]
        out[k, f: f + s * n: s] = r
    return out, start, g, table, which


def _same(a: Layout, b: Layout) -> bool:
    return a.count == b.count and abs(a.angle_min - b.angle_min) < 1e-9 and abs(a.angle_increment - b.angle_increment) < 1e-12
