"""From a reviewer's decision to the re-optimised map: the optimise stage of the re-optimisation
job that a decision queues, run as the worker runs it, with its refinement limited to the scans
the graph moved (`slam.refinement.rerefine_min_shift`, the default) and of every scan (0), from the same
decision on a copy of the same processed survey each time. Prints each run's stage time and the
trajectory's error against the ground truth, and how far apart the two runs' poses are.

    .venv/bin/python bench/review_latency.py --map DIR [--repeat 3] [--viewer]

With --viewer, the same from the 3D viewer as a reviewer uses it: a decision, then Re-optimise,
timed until the viewer's scene holds the new graph version (its map, graph and trajectory; the
cloud follows when the job's cloud stage has built it) and until the job has ended (the job run
by an embedded worker, as `slamdesk serve` runs it).

DIR: a `slamdesk map REC --out DIR` folder of a simulated survey (with its ground truth), e.g.
builtin:office-loop simulated with seed 1. The decisions: the first accepted loop rejected (a
reviewer taking a loop for wrong), then the same loop approved again (the graph moving back)."""

from __future__ import annotations

import argparse
import os
import shutil
import tempfile
import time
from pathlib import Path

import numpy as np
from sqlalchemy import select

from slamdesk import edits, se2
from slamdesk.jobs import create_job, run_job
from slamdesk.metrics.alignment import rigid_fit_2d
from slamdesk.recording import read_recording
from slamdesk.recording.model import interpolate_poses
from slamdesk.store import Store
from slamdesk.store import models as m
from slamdesk.store import repo


def _copy(map_dir: Path, into: Path) -> Path:
    """A data folder with a copy of the processed survey's database, its recording shared."""
    data = into / "data"
    data.mkdir(parents=True)
    shutil.copy(map_dir / "project.sqlite", data / "project.sqlite")
    (data / "recordings").symlink_to((map_dir / "recordings").resolve(), target_is_directory=True)
    (data / "clouds").mkdir()
    for f in (map_dir / "clouds").iterdir():
        os.link(f, data / "clouds" / f.name)
    return data


def _reoptimise(map_dir: Path, decisions: list[tuple[int, str]], rerefine: bool) -> dict:
    """The decisions taken in order, each followed by its re-optimisation's optimise stage."""
    with tempfile.TemporaryDirectory() as tmp:
        store = Store(_copy(map_dir, Path(tmp)))
        with store.session() as s:
            rec = s.scalars(select(m.Recording)).one()
            rid, pid = rec.id, rec.project_id
            cfg = repo.config_of_recording(s, rid)
        if not rerefine:
            cfg = cfg.updated({"slam.refinement.rerefine_min_shift": 0.0, "slam.refinement.rerefine_min_turn_deg": 0.0})
        runs = []
        for cid, decision in decisions:
            with store.session() as s:
                status = s.get(m.LoopCandidate, cid).status
                edits.decide_loop(s, cid, decision, "bench", status, "benchmark" if decision == "reject" else "")
            with store.session() as s:
                _, _, before = repo.latest_trajectory(s, rid)
            job_id = create_job(store, pid, recording_id=rid, stages_=["optimise"], config=cfg, actor="bench")
            t0 = time.perf_counter()
            assert run_job(store, job_id) == "done"
            wall = time.perf_counter() - t0
            with store.session() as s:
                result = s.get(m.Job, job_id).report["optimise"]
                _, t, poses = repo.latest_trajectory(s, rid)
            runs.append({"wall_s": wall, "stage_s": result["seconds"], "refined": result.get("refined_scans", 0),
                         "t": t, "poses": poses, "moved": np.hypot(*(poses[:, :2] - before[:, :2]).T)})
        store.close()
    return {"runs": runs}


def _in_the_viewer(map_dir: Path, repeat: int) -> None:
    import socket

    from slamdesk.jobs import Worker
    from slamdesk.viewer import MapViewer

    for k in range(repeat):
        with tempfile.TemporaryDirectory() as tmp:
            store = Store(_copy(map_dir, Path(tmp)))
            with store.session() as s:
                rid = s.scalars(select(m.Recording.id)).one()
                cid = s.scalars(select(m.LoopCandidate.id).where(m.LoopCandidate.status == "accepted")
                                .order_by(m.LoopCandidate.id)).first()
            with socket.socket() as so:
                so.bind(("127.0.0.1", 0))
                port = so.getsockname()[1]
            v = MapViewer(store, port=port, follow_s=None)
            worker = Worker(store, poll_s=0.2).start()
            try:
                v.show(rid)
                version = v.scene.graph_version
                t0 = time.perf_counter()
                with store.session() as s:
                    edits.decide_loop(s, cid, "reject", "bench", "accepted", "benchmark")
                job_id = v.reoptimise()
                worker.wake()
                while v.scene.graph_version == version:
                    time.sleep(0.01)
                shown = time.perf_counter() - t0
                while v.optimise_button.disabled:
                    time.sleep(0.01)
                ended = time.perf_counter() - t0
                with store.session() as s:
                    job = s.get(m.Job, job_id)
                    report = job.report
                print(f"viewer, run {k + 1}: decision to graph version {version + 1} in the viewer's scene "
                      f"{shown:.2f} s (optimise stage {report['optimise']['seconds']:.2f} s); to the job's end "
                      f"with the new cloud {ended:.2f} s (cloud stage {report['cloud']['seconds']:.2f} s)")
            finally:
                worker.stop()
                v.stop()
                store.close()


def _ate(rec, t: np.ndarray, poses: np.ndarray) -> float:
    truth = interpolate_poses(rec.ground_truth.timestamps, rec.ground_truth.poses, t)
    R, tr = rigid_fit_2d(poses[:, :2], truth[:, :2])
    return float(np.sqrt(np.mean(np.sum((poses[:, :2] @ R.T + tr - truth[:, :2]) ** 2, axis=1))))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--map", required=True, type=Path, help="a `slamdesk map --out` folder of a simulated survey")
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--viewer", action="store_true", help="the decision and its re-optimisation in the 3D viewer")
    args = ap.parse_args()
    if args.viewer:
        _in_the_viewer(args.map, args.repeat)
        return
    store = Store(args.map, url=f"sqlite:///{(args.map / 'project.sqlite').resolve().as_posix()}")
    with store.session() as s:
        rec_row = s.scalars(select(m.Recording)).one()
        rec = read_recording(args.map / rec_row.folder)
        accepted = s.scalars(select(m.LoopCandidate).where(m.LoopCandidate.status == "accepted")
                             .order_by(m.LoopCandidate.id)).all()
        _, _, poses0 = repo.latest_trajectory(s, rec_row.id)
        cands = [(c.id, c.node_a, c.node_b) for c in accepted]
    store.close()
    print(f"{rec_row.name}: {len(poses0)} scans, {len(cands)} accepted loops")
    cid = cands[0][0]
    decisions = [(cid, "reject"), (cid, "approve")]
    best: dict[bool, dict] = {}
    for k in range(args.repeat):
        for rerefine in (True, False):
            out = _reoptimise(args.map, decisions, rerefine)
            if rerefine not in best or sum(r["wall_s"] for r in out["runs"]) < sum(r["wall_s"] for r in best[rerefine]["runs"]):
                best[rerefine] = out
    for rerefine, label in ((True, "the moved scans refined (default)"), (False, "every scan refined")):
        for (c, decision), r in zip(decisions, best[rerefine]["runs"]):
            print(f"{label:36s} loop {c} {decision:7s}: job {r['wall_s']:.2f} s (stage {r['stage_s']:.2f} s), "
                  f"{r['refined']} scans refined, {int((r['moved'] > 0.005).sum())} moved more than 5 mm, "
                  f"ATE {100 * _ate(rec, r['t'], r['poses']):.2f} cm")
    for k, (c, decision) in enumerate(decisions):
        a, b = best[True]["runs"][k]["poses"], best[False]["runs"][k]["poses"]
        d = se2.between(a, b)
        gap = np.hypot(d[:, 0], d[:, 1])
        print(f"after loop {c} {decision}: the two runs' poses at most {1000 * gap.max():.2f} mm and "
              f"{np.degrees(np.abs(d[:, 2]).max()):.3f} deg apart, {int((gap > 0.005).sum())} scans more than 5 mm "
              f"(median {1000 * np.median(gap):.3f} mm)")


if __name__ == "__main__":
    main()
