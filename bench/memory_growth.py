"""What grows with a survey's length: peak memory of the whole `slamdesk map` on the paper's rig
(builtin:walking-street, 1,081 beams at 30 Hz, 5 Hz panoramas, no odometry) cut to several lengths,
with the 3D cloud and without it, and the growth per minute between the two longest (where the
walk revisits streets it has mapped: what length alone adds).

    .venv/bin/python bench/memory_growth.py [--lengths 60,120,240,352] [--recordings DIR]

Each run is `slamdesk map` in a subprocess, its own peak resident memory from wait4 (after one
short run that fills the numba cache). The last line is one JSON object."""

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


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--lengths", default="60,120,240,352", help="seconds of the walk, comma separated")
    ap.add_argument("--recordings", type=Path, help="keep the simulated recordings here and reuse them")
    args = ap.parse_args()
    lengths = [float(x) for x in args.lengths.split(",")]
    print(f"machine: {platform.machine()}, {platform.platform()}, python {platform.python_version()}, "
          f"{len(os.sched_getaffinity(0))} cores", flush=True)
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        recs = args.recordings or tmp
        recs.mkdir(parents=True, exist_ok=True)

        def recording(seconds: float) -> Path:
            rec = recs / f"walking-street-{seconds:g}s"
            if not rec.exists():
                subprocess.run([sys.executable, "-m", "slamdesk.cli", "simulate", "builtin:walking-street", "--out",
                                str(rec), "--seed", "1", "--duration", f"{seconds:g}"], check=True,
                               stdout=subprocess.DEVNULL)
            return rec

        run_map(recording(10), tmp / "warm-up")
        for seconds in lengths:
            rec = recording(seconds)
            full = run_map(rec, tmp / f"map-{seconds:g}")
            bare = run_map(rec, tmp / f"map-{seconds:g}-no-cloud", config=NO_CLOUD)
            points = full["report"]["stages"].get("cloud", {}).get("points", 0)
            rows.append({"seconds": seconds, "peak_mib": round(full["peak_mib"]), "peak_no_cloud_mib":
                         round(bare["peak_mib"]), "cloud_points": points, "wall_s": round(full["wall"], 1)})
            print(f"{seconds:g} s of walk: peak {full['peak_mib']:.0f} MiB ({bare['peak_mib']:.0f} MiB without the "
                  f"cloud), {points:,} cloud points, mapped in {full['wall']:.0f} s", flush=True)
    fits = {}
    if len(rows) >= 2:
        a, b = rows[-2], rows[-1]
        minutes = (b["seconds"] - a["seconds"]) / 60
        for key in ("peak_mib", "peak_no_cloud_mib"):
            per_min = (b[key] - a[key]) / minutes
            fits[key] = {"mib_per_minute_between_longest": round(per_min, 1)}
            print(f"{key}: {per_min:+.1f} MiB a minute from {a['seconds']:g} to {b['seconds']:g} s of walk")
    print(json.dumps({"runs": rows, "fit": fits}))


if __name__ == "__main__":
    main()
