"""What grows with a survey's length: peak memory of the whole `slamdesk map` on the paper's rig
(1,081 beams at 30 Hz, 5 Hz panoramas, no odometry) cut to several lengths, with the 3D cloud and
without it, and the growth per minute between the two longest.

    .venv/bin/python bench/memory_growth.py [--lengths 60,120,240,352] [--recordings DIR]
    .venv/bin/python bench/memory_growth.py --world district --blocks 28 --lengths 600,3600 --recordings DIR

`walking-street` (builtin:walking-street, seed 1; its walk revisits streets it has mapped: what
length alone adds); `district` (district_world below: an hour's walk over new ground at
--blocks 28, each street walked once or twice). Each run is `slamdesk map` in a subprocess, its
own peak resident memory (the largest of wait4's and of report.json's peak_mib, each stage's own
and the exports', after one short run that fills the numba cache). The last line is one
JSON object."""

from __future__ import annotations

import argparse
import json
import os
import platform
import subprocess
import sys
import tempfile
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
from slam_benchmark import run_map  # noqa: E402

NO_CLOUD = "[cloud]\nenabled = false\n"


def district_world(blocks: int):
    """A district for a long survey: two rows of `blocks` city blocks (36 x 24 m, a recessed
    doorway every 12 m of front, each block its own look) between three streets 8 m wide and
    cross streets between the blocks, walked east along the middle street, west along the north
    one, east along the south one and back west along the middle one: every street walked once or
    twice, new ground all the way out (what makes the filter's maps grow), loops at both ends."""
    from slamdesk.recording.simulator.world import Appearance, Cylinder, RigPath, SurveyTarget, Wall, World

    W, D, S = 36.0, 24.0, 8.0
    looks = ("posters", "bricks", "shopfront")
    ap = {f"b{k}": Appearance(style=looks[k % 3], seed=100 + k, colour=(60 + 37 * k % 150, 90 + 53 * k % 120,
                                                                       140 - 29 * k % 100), tile_size=(4.0, 3.0))
          for k in range(2 * blocks)}
    ap["edge"] = Appearance(style="posters", seed=7, tile_size=(3.0, 3.0))
    ap["road"] = Appearance(style="noise", seed=8, colour=(90, 90, 95), tile_size=(3.0, 3.0))

    def front(x0, y0, x1, y1, depth):
        """A façade from (x0, y0) to (x1, y1) with a doorway 2 m wide, `depth` deep (to the left
        of the direction of travel when positive), every 12 m."""
        import math
        L = math.hypot(x1 - x0, y1 - y0)
        ux, uy = (x1 - x0) / L, (y1 - y0) / L
        nx, ny = -uy * depth, ux * depth
        pts = [(x0, y0)]
        for c in range(int(L // 12)):
            a, b = 12 * c + 5, 12 * c + 7
            pts += [(x0 + ux * a, y0 + uy * a), (x0 + ux * a + nx, y0 + uy * a + ny),
                    (x0 + ux * b + nx, y0 + uy * b + ny), (x0 + ux * b, y0 + uy * b)]
        return pts + [(x1, y1)]

    walls, cyl = [], []
    for row, y0 in enumerate((0.0, D + S)):
        for k in range(blocks):
            x0 = k * (W + S)
            x1, y1 = x0 + W, y0 + D
            # counter-clockwise around the block: the doorways recess into it (to the left)
            pts = (front(x0, y0, x1, y0, 1.0)[:-1] + front(x1, y0, x1, y1, 1.0)[:-1]
                   + front(x1, y1, x0, y1, 1.0)[:-1] + front(x0, y1, x0, y0, 1.0)[:-1])
            walls.append(Wall(points=pts, closed=True, height=8.0, appearance=f"b{row * blocks + k}"))
        # lamp posts along the street south of the row, staggered
        cyl += [Cylinder(center=(float(x), y0 - 1.2 - 5.6 * ((x // 10) % 2)), radius=0.12, height=4.5)
                for x in range(5, int(blocks * (W + S)), 10)]
    X = blocks * (W + S) - S  # the east end of the blocks
    walls.append(Wall(points=[(-S, -S), (X + S, -S), (X + S, 2 * D + 2 * S), (-S, 2 * D + 2 * S)], closed=True,
                      height=8.0, appearance="edge"))
    mid, north, south = D + S / 2, 2 * D + 1.5 * S, -S / 2
    west, east = -S / 2, X + S / 2
    path = [(west, mid), (east, mid), (east, north), (west, north), (west, south), (east, south), (east, mid),
            (west, mid)]
    targets = [SurveyTarget(id=f"T{k + 1}", x=k * (W + S) + W / 2, y=0.0, z=1.5) for k in range(0, blocks, 3)]
    return World(name=f"district-{blocks}", description="two rows of city blocks, walked street by street",
                 ceiling_height=None, floor_appearance="road", appearances=ap, walls=walls, cylinders=cyl,
                 targets=targets, path=RigPath(waypoints=path, speed=1.4))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--world", choices=("walking-street", "district"), default="walking-street")
    ap.add_argument("--blocks", type=int, default=28, help="district: blocks in each row (28: an hour's walk)")
    ap.add_argument("--lengths", help="seconds of the walk, comma separated (walking-street: 60,120,240,352; "
                    "district: 600,3600)")
    ap.add_argument("--no-bare", action="store_true", help="skip the runs without the cloud")
    ap.add_argument("--recordings", type=Path, help="keep the simulated recordings here and reuse them")
    args = ap.parse_args()
    lengths = [float(x) for x in (args.lengths or ("60,120,240,352" if args.world == "walking-street"
                                                   else "600,3600")).split(",")]
    print(f"machine: {platform.machine()}, {platform.platform()}, python {platform.python_version()}, "
          f"{len(os.sched_getaffinity(0))} cores", flush=True)
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        recs = args.recordings or tmp
        recs.mkdir(parents=True, exist_ok=True)

        world = "builtin:walking-street"
        if args.world == "district":
            world = str(recs / f"district-{args.blocks}.json")
            Path(world).write_text(district_world(args.blocks).model_dump_json(indent=1))

        def recording(seconds: float) -> Path:
            rec = recs / f"{Path(world).stem if args.world == 'district' else args.world}-{seconds:g}s"
            if not rec.exists():
                subprocess.run([sys.executable, "-m", "slamdesk.cli", "simulate", world, "--out",
                                str(rec), "--seed", "1", "--duration", f"{seconds:g}"], check=True,
                               stdout=subprocess.DEVNULL)
            return rec

        run_map(recording(10), tmp / "warm-up")
        for seconds in lengths:
            rec = recording(seconds)
            full = run_map(rec, tmp / f"map-{seconds:g}")
            bare = full if args.no_bare else run_map(rec, tmp / f"map-{seconds:g}-no-cloud", config=NO_CLOUD)
            stages = full["report"]["stages"]
            points = stages.get("cloud", {}).get("points", 0)
            slam = stages.get("slam", {})
            by_stage = full["report"].get("peak_mib") or {}
            rows.append({"seconds": seconds, "peak_mib": round(full["peak_mib"]), "peak_no_cloud_mib":
                         None if args.no_bare else round(bare["peak_mib"]), "cloud_points": points,
                         "wall_s": round(full["wall"], 1), "peak_of_each_stage_mib": by_stage,
                         "filter_peak_tiles_in_memory": slam.get("peak_slots_used"),
                         "filter_peak_tiles_on_disk": slam.get("peak_tiles_on_disk")})
            print(f"{seconds:g} s of walk: peak {full['peak_mib']:.0f} MiB"
                  + ("" if args.no_bare else f" ({bare['peak_mib']:.0f} MiB without the cloud)")
                  + f", {points:,} cloud points, mapped in {full['wall']:.0f} s; each stage's peak {by_stage}; "
                  f"the filter's tiles: {slam.get('peak_slots_used')} at most in memory, "
                  f"{slam.get('peak_tiles_on_disk')} at most on disk", flush=True)
    fits = {}
    if len(rows) >= 2:
        a, b = rows[-2], rows[-1]
        minutes = (b["seconds"] - a["seconds"]) / 60
        for key in ("peak_mib",) + (() if args.no_bare else ("peak_no_cloud_mib",)):
            per_min = (b[key] - a[key]) / minutes
            fits[key] = {"mib_per_minute_between_longest": round(per_min, 1)}
            print(f"{key}: {per_min:+.1f} MiB a minute from {a['seconds']:g} to {b['seconds']:g} s of walk")
    print(json.dumps({"runs": rows, "fit": fits}))


if __name__ == "__main__":
    main()
