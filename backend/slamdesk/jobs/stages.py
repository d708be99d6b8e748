"""The stages. Each reads its inputs from the store, computes with the algorithm packages, and
writes its outputs in one transaction together with the mark that it finished, so a stage that
was interrupted leaves nothing behind and simply runs again."""

from __future__ import annotations

import shutil
import uuid
from pathlib import Path
from typing import TYPE_CHECKING

from ..errors import InputError
from ..recording import read_recording
from ..recording.folder import read_recording_folder, write_recording_folder
from ..slam.mapper import run_slam
from ..slam.submaps import build_submaps
from ..store import models as m
from ..store import repo

if TYPE_CHECKING:
    from .pipeline import StageContext


def stage_import(ctx: "StageContext") -> None:
    """Read the input (any supported format) and keep it as a native recording folder."""
    with ctx.store.session() as s:
        job = s.get(m.Job, ctx.job_id)
        src, options = job.input_path, dict(job.input_options or {})
    if not src:
        raise InputError("job", "has no input path to import", field="input_path")
    ctx.progress(0.05, f"reading {Path(src).name}")
    rec = read_recording(src, **options)
    ctx.progress(0.6, f"read {rec.horizontal.num_scans} scans; writing the recording folder")
    rel = f"recordings/{uuid.uuid4().hex[:12]}-{rec.name}"
    folder = write_recording_folder(rec, ctx.store.path(rel))
    try:
        def commit(s):
            row = m.Recording(project_id=ctx.project_id, name=rec.name, source_path=str(src),
                              source_format=rec.source_format, folder=rel, summary=rec.summary())
            s.add(row)
            s.flush()
            s.get(m.Job, ctx.job_id).recording_id = row.id
            ctx.recording_id = row.id
            repo.log_event(s, ctx.actor, "import", "recording", row.id, ctx.project_id, source=str(src))
            return {"recording_id": row.id, **rec.summary()}

        ctx.finish(commit)
    except BaseException:
        shutil.rmtree(folder, ignore_errors=True)
        raise


def stage_slam(ctx: "StageContext") -> None:
    """2D SLAM (the particle filter): a pose for every scan, nodes, odometry edges, sub-maps."""
    rec = ctx.recording()
    res = run_slam(rec, ctx.config, ctx.seed, progress=lambda f, msg: ctx.progress(0.95 * f, msg))
    ctx.progress(0.96, f"{len(res.nodes)} nodes, {len(res.submaps)} sub-maps; saving")

    def commit(s):
        repo.save_slam_result(s, ctx.recording_id, res, ctx.job_id)
        repo.save_submaps(s, ctx.recording_id, res.submaps, res.nodes, version=0)
        return {"method": res.method, "scans": len(res.poses), "nodes": len(res.nodes), "edges": len(res.edges),
                "submaps": len(res.submaps), **res.stats}

    ctx.finish(commit)


def stage_render(ctx: "StageContext") -> None:
    """(Re-)render the sub-maps from the node scans at the current node poses."""
    rec = ctx.recording()
    with ctx.store.session() as s:
        nodes = repo.load_nodes(s, ctx.recording_id)
        traj, _, _ = repo.latest_trajectory(s, ctx.recording_id)
        version = traj.version
    if not nodes:
        raise InputError(f"recording {ctx.recording_id}", "has no nodes: run the slam stage first")
    for n in nodes:
        n.submap_index = None
    submaps = build_submaps(rec.horizontal, nodes, ctx.config.map,
                            progress=lambda f, msg: ctx.progress(0.9 * f, msg))

    def commit(s):
        repo.save_submaps(s, ctx.recording_id, submaps, nodes, version)
        return {"submaps": len(submaps), "tiles": sum(len(sm.grid.tiles) for sm in submaps)}

    ctx.finish(commit)


def load_recording_of(store, recording_id: int):
    with store.session() as s:
        row = repo.get_or_404(s, m.Recording, recording_id)
        folder = store.path(row.folder)
    return read_recording_folder(folder)
