"""The stages. Each reads its inputs from the store, computes with the algorithm packages, and
writes its outputs in one transaction together with the mark that it finished, so a stage that
was interrupted leaves nothing behind and simply runs again."""

from __future__ import annotations

import shutil
import uuid
from pathlib import Path

import numpy as np

from ..errors import InputError
from ..cloud.build import build_cloud_file
from ..graph import reoptimise
from ..loops.find import find_loops
from ..recording import read_recording
from ..recording.paths import slug
from ..recording.readers import detect_format
from ..recording.folder import write_recording_folder
from ..slam.mapper import run_slam
from ..slam.submaps import build_submaps
from ..store import models as m
from ..store import repo
from ..store.recordings import load_cloud_source_of, load_scan_windows_of
from .context import StageContext
from .preview import MapPreview



def stage_import(ctx: StageContext) -> None:
    """Read the input (any supported format) and keep it as a native recording folder."""
    with ctx.store.session() as s:
        job = repo.get_or_404(s, m.Job, ctx.job_id)
        src, options = job.input_path, dict(job.input_options or {})
    if not src:
        raise InputError("job", "has no input path to import", field="input_path")
    src_path = Path(src) if Path(src).is_absolute() else ctx.store.local(src)
    ctx.store.refuse_database(src_path, src, "input_path")
    if "image_dir" in options:
        raise InputError("job", "the import stage chooses where a bag's images go; image_dir is not an option",
                         field="input_options")
    ctx.progress(0.05, f"reading {src_path.name}")
    # a bag's images are decoded into a folder of the data folder's own, gone after the copy
    scratch = ctx.store.path(f"tmp/import-{ctx.job_id}-{uuid.uuid4().hex[:8]}")
    try:
        if src_path.exists() and detect_format(src_path) == "rosbag":
            options["image_dir"] = str(scratch)
        rec = read_recording(src_path, **options)
        ctx.progress(0.6, f"read {rec.horizontal.num_scans} scans; writing the recording folder")
        rel = f"recordings/{uuid.uuid4().hex[:12]}-{slug(rec.name)}"
        write_recording_folder(rec, ctx.store.path(rel))
        ctx.store.publish(rel)
    finally:
        shutil.rmtree(scratch, ignore_errors=True)
    source = ctx.store.relative(src_path)
    try:
        def commit(s):
            row = m.Recording(project_id=ctx.project_id, name=rec.name[:200], source_path=source,
                              source_format=rec.source_format, folder=rel, summary=rec.summary())
            s.add(row)
            s.flush()
            repo.get_or_404(s, m.Job, ctx.job_id).recording_id = row.id
            ctx.recording_id = row.id
            repo.log_event(s, ctx.actor, "import", "recording", row.id, ctx.project_id, source=source)
            return {"recording_id": row.id, **rec.summary()}

        ctx.finish(commit)
    except BaseException:
        ctx.store.discard(rel)
        raise
    discard_upload(ctx.store, src_path)


def discard_upload(store, path: Path) -> None:
    """An uploaded file (and its unzipped folder) is gone once imported, failed or cancelled:
    the recording folder holds what was kept."""
    uploads = store.path("uploads").resolve()
    p = Path(path).resolve()
    if p.is_relative_to(uploads) and p != uploads:
        store.discard(f"uploads/{p.relative_to(uploads).parts[0]}")


def stage_slam(ctx: StageContext) -> None:
    """2D SLAM (the particle filter): a pose for every scan, nodes, odometry edges, sub-maps."""
    rec = ctx.recording(vertical_scans=False)
    res = run_slam(rec, ctx.config, ctx.seed, progress=lambda f, msg: ctx.progress(0.95 * f, msg),
                   live=MapPreview(ctx, ctx.config.map))
    ctx.progress(0.96, f"{len(res.nodes)} nodes, {len(res.submaps)} sub-maps; saving")

    def commit(s):
        repo.save_slam_result(s, ctx.recording_id, res, ctx.job_id)
        repo.save_submaps(s, ctx.recording_id, res.submaps, res.nodes, version=0)
        return {"method": res.method, "scans": len(res.poses), "nodes": len(res.nodes), "edges": len(res.edges),
                "submaps": len(res.submaps), **res.stats}

    ctx.finish(commit)


def stage_loops(ctx: StageContext) -> None:
    """Loop candidates, verified by scan matching and ICP; the confident ones accepted."""
    with ctx.store.session() as s:
        nodes = repo.load_nodes(s, ctx.recording_id)
        weak = [(w.first_scan, w.last_scan) for w in repo.load_weak_stretches(s, ctx.recording_id)]
    if not nodes:
        raise InputError(f"recording {ctx.recording_id}", "has no nodes: run the slam stage first")
    rec = ctx.recording(vertical_scans=False, held_scans=_node_scans(nodes))  # all it matches
    found = find_loops(rec, nodes, weak, ctx.config, ctx.progress)
    cands = found.candidates

    def commit(s):
        out = repo.save_loop_candidates(s, ctx.recording_id, cands)
        repo.log_event(s, ctx.actor, "loops", "recording", ctx.recording_id, ctx.project_id,
                       candidates=len(cands), auto_accepted=found.accepted)
        return {**out, "lidar": found.lidar, "visual": found.visual, "image_matches": found.image_matches,
                "auto_accepted": found.accepted, "pending": len(cands) - found.accepted,
                "held_inconsistent": found.inconsistent}

    ctx.finish(commit)


def stage_optimise(ctx: StageContext) -> None:
    """The pose graph with the accepted loops and the landmarks, optimised; every scan's pose
    corrected and refined against the new map; the sub-maps re-rendered; a new graph version.
    Only the nodes' scans are held; the refinement reads every scan a window at a time."""
    cfg = ctx.config
    with ctx.store.session() as s:
        nodes, edges, observations, controls = repo.load_graph_inputs(
            s, ctx.recording_id, cfg.graph.click_sigma, cfg.graph.control_sigma)
        traj, timestamps, poses = repo.latest_trajectory(s, ctx.recording_id)
        version = traj.version + 1
        previous = repo.load_submaps(s, ctx.recording_id)  # packed: 33 MiB an hour
    if not nodes:
        raise InputError(f"recording {ctx.recording_id}", "has no nodes: run the slam stage first")
    rec = ctx.recording(vertical_scans=False, held_scans=_node_scans(nodes))
    n_loops = sum(e.kind == "loop" for e in edges)
    ctx.progress(0.05, f"optimising {len(nodes)} nodes, {n_loops} loops, {len(observations)} landmark observations")
    windows = load_scan_windows_of(ctx.store, ctx.recording_id)
    try:
        out = reoptimise(rec.horizontal, nodes, edges, observations, controls, poses, cfg, first=version == 1,
                         progress=ctx.progress, windows=windows, previous=previous)
    finally:
        windows.close()

    def commit(s):
        repo.save_optimisation(s, ctx.recording_id, version, timestamps, out.poses, out.nodes, out.graph, edges,
                               ctx.job_id)
        repo.save_submaps(s, ctx.recording_id, out.submaps, out.nodes, version)
        repo.log_event(s, ctx.actor, "optimise", "recording", ctx.recording_id, ctx.project_id, version=version)
        return {"version": version, "nodes": len(nodes), "loops": n_loops, "landmark_observations": len(observations),
                "control_points": len(controls), **out.stats()}

    ctx.finish(commit)


def stage_render(ctx: StageContext) -> None:
    """(Re-)render the sub-maps from the node scans at the current node poses."""
    with ctx.store.session() as s:
        nodes = repo.load_nodes(s, ctx.recording_id)
        traj, _, _ = repo.latest_trajectory(s, ctx.recording_id)
        version = traj.version
    if not nodes:
        raise InputError(f"recording {ctx.recording_id}", "has no nodes: run the slam stage first")
    rec = ctx.recording(vertical_scans=False, held_scans=_node_scans(nodes))
    for n in nodes:
        n.submap_index = None
    submaps = build_submaps(rec.horizontal, nodes, ctx.config.map,
                            progress=lambda f, msg: ctx.progress(0.9 * f, msg))

    def commit(s):
        repo.save_submaps(s, ctx.recording_id, submaps, nodes, version)
        return {"submaps": len(submaps), "tiles": sum(len(sm.grid.tiles) for sm in submaps)}

    ctx.finish(commit)


def _node_scans(nodes) -> np.ndarray:
    """The scans of the nodes: all that the loops and render stages read, and all that the
    optimise stage holds (a fifth of the scans at walking pace)."""
    return np.unique(np.array([n.scan_index for n in nodes], np.int64))


def stage_cloud(ctx: StageContext) -> None:
    """The 3D cloud: the vertical scans along the latest trajectory, coloured from the panoramas,
    thinned and cleaned as configured, kept as a file the database points to."""
    cfg = ctx.config.cloud
    # the vertical scans read a piece at a time, the horizontal ones not at all: an hour's are
    # 0.44 GiB a LiDAR, and this stage's memory should not grow with the survey
    src = load_cloud_source_of(ctx.store, ctx.recording_id) if cfg.enabled else None
    if src is None or src.vertical is None:
        why = "disabled in the config" if not cfg.enabled else "the recording has no vertical LiDAR"
        ctx.progress(1.0, f"no cloud: {why}")
        ctx.finish(lambda s: {"points": 0, "skipped": why})
        return
    with ctx.store.session() as s:
        traj, t, poses = repo.latest_trajectory(s, ctx.recording_id)
        version = traj.version
    ctx.progress(0.02, f"placing {src.vertical.num_scans} vertical scans along trajectory version {version}")
    rel = f"clouds/recording-{ctx.recording_id}-v{version}-{uuid.uuid4().hex[:8]}.npz"
    path = ctx.store.path(rel)
    path.parent.mkdir(parents=True, exist_ok=True)
    try:
        summary = build_cloud_file(src, t, poses, cfg, path, ctx.progress)
    finally:
        src.vertical.close()
    ctx.store.publish(rel)
    summary.update(graph_version=version, camera=src.cameras[0].name if src.cameras else None)
    stale: list[str] = []

    def commit(s):
        stale.extend(repo.save_cloud(s, ctx.recording_id, rel, summary["points"], version, summary))
        return summary

    try:
        ctx.finish(commit)
    except BaseException:
        ctx.store.discard(rel)
        raise
    for old in stale:
        ctx.store.discard(old)
