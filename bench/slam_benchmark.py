"""The whole pipeline (slam, loops, optimise) on the real logs: relation error on Intel (with its
odometry, and without) and on FR079, wall clock of the stages and peak memory, and the map
images of Intel, MIT CSAIL and the hospital log (in out/bench/, or in docs/ with --docs-figures,
to refresh the figures docs/benchmarks.md shows).

    .venv/bin/python bench/slam_benchmark.py [--quick] [--only NAME] [--docs-figures]

--quick: Intel with its odometry only; --only: the runs whose name starts with NAME (intel,
fr079, mit, fr-clinic); --default-only: only the runs with the default config.

Each run is `slamdesk map` in a subprocess, so the numbers are those of the product."""

from __future__ import annotations

import json
import os
import platform
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import cv2

ROOT = Path(__file__).resolve().parent.parent
RADISH = ROOT.parent / "shared" / "data" / "radish"


def run_map(log: Path, out: Path, config: str | None = None, extra: tuple[str, ...] = ()) -> dict:
    cmd = [sys.executable, "-m", "slamdesk.cli", "map", str(log), "--out", str(out), *extra]
    if config:
        cfg = out.parent / f"{out.name}.toml"
        cfg.write_text(config)
        cmd += ["--config", str(cfg)]
    t0 = time.perf_counter()
    child = subprocess.Popen(cmd, stdout=subprocess.DEVNULL)
    # this run's own peak: wait4 gives the child's rusage (RUSAGE_CHILDREN would be the largest
    # of all the runs so far)
    _, code, usage = os.wait4(child.pid, 0)
    child.returncode = os.waitstatus_to_exitcode(code)
    if child.returncode != 0:
        raise subprocess.CalledProcessError(child.returncode, cmd)
    wall = time.perf_counter() - t0
    report = json.loads((out / "report.json").read_text())
    # the map resets the kernel's high-water mark before each stage (which ru_maxrss forgets
    # too): the stages' own peaks hold the rest
    stages = [v for v in (report.get("peak_mib") or {}).values() if v is not None]
    return {"wall": wall, "slam_s": report["seconds"]["slam"], "loops_s": report["seconds"].get("loops", 0.0),
            "optimise_s": report["seconds"].get("optimise", 0.0), "report": report,
            "peak_mib": max([usage.ru_maxrss / 1024, *stages])}


def relations(out: Path, rel: Path) -> str:
    r = subprocess.run([sys.executable, "-m", "slamdesk.cli", "eval", "relations", str(out / "trajectory.tum"),
                        str(rel)], check=True, capture_output=True, text=True)
    return r.stdout.strip()


def docs_image(pgm: Path, png: Path, scale: int = 2) -> None:
    """The map for docs/: min-pooled by `scale` so that one-cell walls stay visible."""
    img = cv2.imread(str(pgm), cv2.IMREAD_UNCHANGED)
    scale = max(scale, -(-max(img.shape) // 1600))  # a big building's map stays a readable file
    h, w = (img.shape[0] // scale) * scale, (img.shape[1] // scale) * scale
    small = img[:h, :w].reshape(h // scale, scale, w // scale, scale).min(axis=(1, 3))
    cv2.imwrite(str(png), small)


def main() -> None:
    quick = "--quick" in sys.argv
    figures = ROOT / "docs" if "--docs-figures" in sys.argv else ROOT / "out" / "bench"
    figures.mkdir(parents=True, exist_ok=True)
    print(f"machine: {platform.machine()}, {platform.platform()}, python {platform.python_version()}, "
          f"{len(__import__('os').sched_getaffinity(0))} cores")
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        intel_rel, fr079_rel = RADISH / "intel.relations", RADISH / "fr079.relations"
        runs = [("Intel, wheel odometry checked against LiDAR odometry", RADISH / "intel.clf.bz2", None, intel_rel)]
        if not quick:
            runs += [("Intel, no odometry (LiDAR odometry)", RADISH / "intel.clf.bz2", '[slam]\nmotion = "lidar"\n',
                      intel_rel),
                     ("FR079, wheel odometry checked against LiDAR odometry", RADISH / "fr079.clf.bz2", None, fr079_rel),
                     ("FR079, wheel odometry alone", RADISH / "fr079.clf.bz2", '[slam]\nmotion = "odometry"\n', fr079_rel),
                     ("MIT CSAIL (no odometry)", RADISH / "mit-csail.clf.bz2", None, None),
                     ("FR-clinic hospital (four scan layouts, LiDAR odometry alone)", RADISH / "fr-clinic_robotlaser.clf.bz2",
                      None, None),
                     ("FR-clinic hospital (its laser lines' odometry checked against LiDAR odometry)",
                      RADISH / "fr-clinic_robotlaser.clf.bz2", "--line-odometry", None)]
        only = sys.argv[sys.argv.index("--only") + 1].lower() if "--only" in sys.argv else None
        runs = [r for r in runs if only is None or r[1].name.lower().startswith(only)]
        if "--default-only" in sys.argv:
            runs = [r for r in runs if r[2] is None]
        for name, log, config, rel in runs:
            flag = config if config and config.startswith("--") else None
            config = None if flag else config
            out = tmp / (log.name.split(".")[0] + ("-" + config.split('"')[1] if config else "") + (flag or ""))
            r = run_map(log, out, config, (flag,) if flag else ())
            s = r["report"]["stages"]["slam"]
            print(f"{name}: slam stage {r['slam_s']:.1f} s for {r['report']['recording']['duration_s']:.0f} s of log "
                  f"({r['report']['recording']['duration_s'] / r['slam_s']:.0f}x real time), whole `slamdesk map` "
                  f"{r['wall']:.1f} s, peak RSS {r['peak_mib']:.0f} MiB; {s['method']}, {s['particles']} particles, "
                  f"{s['updates']} updates, {s['resamples']} resamples, {s['match_failures']} match failures, "
                  f"{s['nodes']} nodes, {s['submaps']} sub-maps; {s.get('weak_stretches', 0)} weak stretches "
                  f"({s.get('weak_length_m', 0):.1f} m)")
            lo, op = r["report"]["stages"].get("loops", {}), r["report"]["stages"].get("optimise", {})
            print(f"   loops stage {r['loops_s']:.1f} s: {lo.get('lidar', 0)} LiDAR + {lo.get('visual', 0)} visual "
                  f"candidates, {lo.get('auto_accepted', 0)} accepted automatically, {lo.get('pending', 0)} for review; "
                  f"optimise stage "
                  f"{r['optimise_s']:.1f} s: graph {op.get('graph_seconds', 0):.2f} s, {op.get('loops_down_weighted', 0)} "
                  f"loops down-weighted, {op.get('refined_scans', 0)} scans refined")
            if rel:
                print("   relations:", relations(out, rel))
            for stem in ("mit-csail", "fr-clinic", "fr079"):
                if log.name.startswith(stem) and not config and (flag is not None) == (stem == "fr-clinic"):
                    docs_image(out / "map.pgm", figures / f"{stem}-map.png")
                    print(f"   wrote {figures / f'{stem}-map.png'}")
            if log.name.startswith("intel") and not config:
                docs_image(out / "map.pgm", figures / "intel-map.png")
                print(f"   wrote {figures / 'intel-map.png'}")


if __name__ == "__main__":
    main()
