"""The viewer's level of detail on a large cloud: how long tiling takes, how long sharing the
point budget takes when the camera moves, and how much the browser is sent.

    .venv/bin/python bench/viewer_benchmark.py --cloud DATA/clouds/recording-1-v1-....npz [--copies 4]

--cloud is a cloud file the cloud stage wrote (a `slamdesk map` output folder has one under
clouds/); --copies lays that many copies of it side by side (a bigger building). Prints the
timings and, for an eye at the start, the middle and the end of the cloud, the points shown, the
share of the points in the eye's tile and in the farthest tile, and the bytes sent (float32 xyz
+ RGB: 15 bytes a point)."""

from __future__ import annotations

import argparse
import platform
import time
from pathlib import Path

import numpy as np

from slamdesk.cloud import Cloud
from slamdesk.viewer import allocate_points, tile_cloud


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--cloud", required=True, type=Path)
    ap.add_argument("--copies", type=int, default=1)
    ap.add_argument("--budget", type=int, default=200_000)
    args = ap.parse_args()
    c = Cloud.load(args.cloud)
    if args.copies > 1:
        w = float(np.ptp(c.xyz[:, 0])) + 2.0
        c = Cloud(np.vstack([c.xyz + [k * w, 0, 0] for k in range(args.copies)]), np.tile(c.rgb, (args.copies, 1)),
                  np.tile(c.coloured, args.copies), np.tile(c.scan_index, args.copies),
                  np.tile(c.image_index, args.copies))
    print(f"{platform.node()} {platform.processor() or platform.machine()}; cloud {len(c):,} points, "
          f"{np.ptp(c.xyz[:, 0]):.0f} x {np.ptp(c.xyz[:, 1]):.0f} m; budget {args.budget:,}")
    t0 = time.perf_counter()
    tiles = tile_cloud(c)
    t1 = time.perf_counter()
    print(f"tile_cloud: {t1 - t0:.2f} s, {len(tiles.points)} tiles of {tiles.size:.0f} m "
          f"({len(c) / (t1 - t0) / 1e6:.1f} M points/s)")
    lo, hi = c.xyz.min(axis=0), c.xyz.max(axis=0)
    for name, eye in (("start", [lo[0], (lo[1] + hi[1]) / 2, 1.7]), ("middle", (lo + hi) / 2 + [0, 0, 1.7]),
                      ("end", [hi[0], (lo[1] + hi[1]) / 2, 1.7])):
        t0 = time.perf_counter()
        for _ in range(20):
            n = allocate_points(tiles.counts, tiles.centres, eye, args.budget, near=tiles.size)
        dt = (time.perf_counter() - t0) / 20
        d = np.linalg.norm(tiles.centres - np.asarray(eye), axis=1)
        near, far = int(np.argmin(d)), int(np.argmax(d))
        print(f"eye at the {name:6s}: allocation {1000 * dt:.2f} ms; {n.sum():,} points shown "
              f"({15 * n.sum() / 1e6:.1f} MB); nearest tile {n[near] / tiles.counts[near]:.0%} of its points, "
              f"farthest ({d[far]:.0f} m) {n[far] / tiles.counts[far]:.1%}")


if __name__ == "__main__":
    main()
