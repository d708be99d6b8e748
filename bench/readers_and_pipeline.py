"""Reader throughput, and the pipeline with the odometry pass-through (a check of the reader
and the metric: it must give the published raw-odometry 7.37 m), with peak memory.

    .venv/bin/python bench/readers_and_pipeline.py
"""

from __future__ import annotations

import platform
import resource
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
RADISH = ROOT.parent / "shared" / "data" / "radish"


def main() -> None:
    from slamdesk.recording import read_recording

    print(f"machine: {platform.processor() or platform.machine()}, {platform.platform()}, python {platform.python_version()}")
    for name in ("intel.clf.bz2", "mit-csail.clf.bz2"):
        t0 = time.perf_counter()
        rec = read_recording(RADISH / name)
        dt = time.perf_counter() - t0
        n = rec.horizontal.num_scans
        print(f"read {name}: {n} scans x {rec.horizontal.num_beams} beams in {dt:.2f} s ({n / dt:,.0f} scans/s)")
    print(f"reader peak RSS: {resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024:.0f} MiB")
    with tempfile.TemporaryDirectory() as out:
        cfg = Path(out) / "passthrough.toml"
        cfg.write_text('[slam]\nmethod = "odometry-passthrough"\n')
        t0 = time.perf_counter()
        subprocess.run([sys.executable, "-m", "slamdesk.cli", "map", str(RADISH / "intel.clf.bz2"), "--out", out,
                        "--config", str(cfg)], check=True)
        print(f"slamdesk map intel (odometry pass-through): {time.perf_counter() - t0:.1f} s wall clock")
        peak = resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss / 1024
        print(f"slamdesk map peak RSS: {peak:.0f} MiB")
        r = subprocess.run([sys.executable, "-m", "slamdesk.cli", "eval", "relations", f"{out}/trajectory.tum",
                            str(RADISH / "intel.relations")], check=True, capture_output=True, text=True)
        print("relations:", r.stdout.strip())


if __name__ == "__main__":
    main()
