"""Speed of the whole pipeline (`slamdesk map`, every stage) with the defaults, and the accuracy
it keeps: Intel (its relation error) and the paper's rig on the built-in worlds office-loop and
walking-street (1,081 beams at 30 Hz, 5 Hz panoramas, no odometry; their spans' error against the
ground truth, located as bench/survey_benchmark.py does).

    .venv/bin/python bench/speed_benchmark.py [--only NAME] [--recordings DIR]

--only: the runs whose name starts with NAME (intel, office-loop, walking-street); --recordings:
keep the simulated recordings in DIR and reuse them (they are simulated with seed 1 otherwise, each
run). Each run is `slamdesk map` in a subprocess, after one on a short recording that fills the
numba cache (a product installed once compiles once). The last line is one JSON object."""

from __future__ import annotations

import argparse
import json
import os
import platform
import subprocess
import sys
import tempfile
from pathlib import Path

import slamdesk
from slam_benchmark import RADISH, relations, run_map
from survey_benchmark import span_report

RUNS = [("intel", RADISH / "intel.clf.bz2"), ("office-loop", "builtin:office-loop"),
        ("walking-street", "builtin:walking-street")]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--only")
    ap.add_argument("--recordings", type=Path)
    args = ap.parse_args()
    # the commit of the slamdesk that runs (PYTHONPATH may point at another checkout)
    commit = subprocess.run(["git", "rev-parse", "--short", "HEAD"], capture_output=True, text=True,
                            cwd=Path(slamdesk.__file__).parent).stdout.strip()
    print(f"machine: {platform.machine()}, {platform.platform()}, python {platform.python_version()}, "
          f"{len(os.sched_getaffinity(0))} cores; commit {commit}")
    results = []
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        recordings = args.recordings or tmp
        recordings.mkdir(parents=True, exist_ok=True)
        warm = recordings / "warm-up"
        if not warm.exists():
            subprocess.run([sys.executable, "-m", "slamdesk.cli", "simulate", "builtin:office-loop", "--out", str(warm),
                            "--seed", "1", "--duration", "10"], check=True, stdout=subprocess.DEVNULL)
        run_map(warm, tmp / "map-warm-up")
        for name, source in RUNS:
            if args.only and not name.startswith(args.only):
                continue
            rec = source
            if isinstance(source, str):
                rec = recordings / name
                if not rec.exists():
                    subprocess.run([sys.executable, "-m", "slamdesk.cli", "simulate", source, "--out", str(rec),
                                    "--seed", "1"], check=True, stdout=subprocess.DEVNULL)
            out = tmp / f"map-{name}"
            r = run_map(Path(rec), out)
            stages = {k: round(v, 1) for k, v in r["report"]["seconds"].items() if k != "total"}
            duration = r["report"]["recording"]["duration_s"]
            row = {"run": name, "data_s": round(duration, 1), "wall_s": round(r["wall"], 1),
                   "x_real_time": round(duration / r["wall"], 2), "stages_s": stages,
                   "peak_mib": round(r["peak_mib"])}
            if name == "intel":
                text = relations(out, RADISH / "intel.relations")
                row["relations"] = text
                accuracy = f"relations: {text}"
            else:
                report, _, _ = span_report(Path(rec), out)
                sm = report["summary"]
                row.update(spans=len(report["spans"]), span_rmse_cm=round(100 * sm["rmse_m"], 2),
                           span_max_cm=round(100 * sm["max_abs_error_m"], 2), within_5cm=sm["passed"])
                accuracy = (f"spans RMSE {row['span_rmse_cm']:.2f} cm, max {row['span_max_cm']:.2f} cm, "
                            f"{sm['passed']} of {sm['with_reference']} within 5 cm")
            print(f"{name}: {duration:.0f} s of data in {r['wall']:.1f} s ({row['x_real_time']:.1f}x real time), "
                  f"stages {stages}, peak RSS {row['peak_mib']} MiB; {accuracy}", flush=True)
            results.append(row)
    print(json.dumps({"commit": commit, "runs": results}))


if __name__ == "__main__":
    main()
