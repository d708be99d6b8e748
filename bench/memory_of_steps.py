"""The peak memory of each step that reads a whole mapped survey back, one process a step: the
map export, the survey report, the render stage, the first optimisation (its refinement of every
scan), the loops stage and the cloud stage, on the data folder of a `slamdesk map --out FOLDER` run.

    .venv/bin/python bench/memory_of_steps.py FOLDER [--steps export,report,render,optimise,loops,cloud]

FOLDER is not changed: each step runs on a copy of its project.sqlite in a scratch folder that
links to FOLDER's recordings. Each step's peak is the kernel's high-water mark of its process
(reset after the imports: `start_mib` is what the imports alone hold). The last line is one JSON
object."""

from __future__ import annotations

import argparse
import json
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

STEPS = ("export", "report", "render", "optimise", "loops", "cloud")


def run_step(folder: Path, step: str) -> dict:
    """One step in this process, on the data folder `folder` (a scratch copy)."""
    from slamdesk.config import PipelineConfig
    from slamdesk.jobs.pipeline import peak_memory, reset_stage_peak
    from slamdesk.store import Store, repo
    from slamdesk.store import models as m

    store = Store(folder, url=f"sqlite:///{(folder / 'project.sqlite').as_posix()}")
    cfg = PipelineConfig()
    with store.session() as s:
        rec = s.query(m.Recording).order_by(m.Recording.id).first()
        if rec is None:
            raise SystemExit(f"{folder}: no recording in its project.sqlite")
        rid, pid, rel = rec.id, rec.project_id, rec.folder
    t0 = time.perf_counter()
    reset_stage_peak()
    start = peak_memory()["stage_peak_mib"]
    if step in ("render", "loops", "cloud"):
        from slamdesk.jobs import create_job
        from slamdesk.jobs.pipeline import run_job
        status = run_job(store, create_job(store, pid, recording_id=rid, stages_=[step], config=cfg))
        if status != "done":
            raise SystemExit(f"{step}: the job {status}")
    elif step == "optimise":  # the first optimisation: every scan refined, read as the stage reads them
        import numpy as np

        from slamdesk.graph import reoptimise
        from slamdesk.recording.folder import read_recording_folder, read_scan_windows
        with store.session() as s:
            nodes, edges, obs, controls = repo.load_graph_inputs(s, rid, cfg.graph.click_sigma,
                                                                 cfg.graph.control_sigma)
            _, _, poses = repo.latest_trajectory(s, rid)
        held = np.unique([n.scan_index for n in nodes])
        rec = read_recording_folder(store.path(rel), vertical_scans=False, held_scans=held)
        windows = read_scan_windows(store.path(rel))
        try:
            reoptimise(rec.horizontal, nodes, edges, obs, controls, poses, cfg, first=True, windows=windows)
        finally:
            windows.close()
    elif step == "export":
        from slamdesk.jobs.products import export_products
        export_products(store, rid, folder / "export", cfg, only=("trajectory", "graph", "map"))
    elif step == "report":
        from slamdesk.jobs.products import survey_report
        survey_report(store, rid, cfg)
    return {"step": step, "peak_mib": peak_memory()["stage_peak_mib"], "start_mib": start,
            "seconds": round(time.perf_counter() - t0, 1)}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("folder", type=Path)
    ap.add_argument("--steps", default=",".join(STEPS))
    ap.add_argument("--one", help=argparse.SUPPRESS)  # a step in this process (the child's side)
    args = ap.parse_args()
    if args.one:
        print(json.dumps(run_step(args.folder, args.one)))
        return
    rows = []
    for step in args.steps.split(","):
        if step not in STEPS:
            raise SystemExit(f"--steps: {step!r} is not one of {', '.join(STEPS)}")
        with tempfile.TemporaryDirectory(prefix="slamdesk-steps-") as tmp:
            scratch = Path(tmp)
            shutil.copy(args.folder / "project.sqlite", scratch / "project.sqlite")
            (scratch / "recordings").symlink_to((args.folder / "recordings").resolve())
            out = subprocess.run([sys.executable, __file__, str(scratch), "--one", step], check=True,
                                 capture_output=True, text=True).stdout
        row = json.loads(out.strip().splitlines()[-1])
        rows.append(row)
        print(f"{step}: peak {row['peak_mib']:,} MiB (the imports {row['start_mib']:,}), {row['seconds']} s", flush=True)
    print(json.dumps(rows))


if __name__ == "__main__":
    main()
