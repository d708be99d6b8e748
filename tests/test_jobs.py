import os
import signal
import subprocess
import sys
import time

import numpy as np
import pytest
from sqlalchemy import func, select

from slamdesk.config import PipelineConfig
from slamdesk.jobs import Worker, create_job, request_cancel, run_job
from slamdesk.jobs.worker import recover_interrupted
from slamdesk.store import Store, unpack_array
from slamdesk.store import models as m
from slamdesk.store import repo


def _project(store, name="p"):
    with store.session() as s:
        p = m.Project(name=name)
        s.add(p)
        s.flush()
        return p.id


def test_pipeline_runs_stages_in_order_with_progress(tmp_path, intel_head):
    store = Store(tmp_path / "data")
    pid = _project(store)
    seen = []
    job_id = create_job(store, pid, input_path=str(intel_head))
    status = run_job(store, job_id, on_progress=lambda st, f, msg: seen.append((st, f)))
    assert status == "done"
    stages = [st for st, _ in seen]
    assert stages.index("import") < stages.index("slam")
    with store.session() as s:
        job = s.get(m.Job, job_id)
        assert job.finished_stages == ["import", "slam", "loops", "optimise", "cloud"]
        assert job.report["slam"]["method"] == "rbpf+odometry+lidar-odometry"
        assert job.report["slam"]["particles"] == 30 and job.report["slam"]["updates"] > 10
        assert all(job.report[st]["seconds"] >= 0 for st in job.stages)
        rec = s.get(m.Recording, job.recording_id)
        trajs = s.scalars(select(m.Trajectory).order_by(m.Trajectory.version)).all()
        assert [(t.kind, t.version) for t in trajs] == [("slam", 0), ("optimised", 1)]
        assert unpack_array(trajs[-1].poses).shape == (rec.summary["horizontal_scans"], 3)
        assert job.report["optimise"]["version"] == 1
        assert s.scalar(select(func.count(m.Node.id))) > 5
        assert s.scalar(select(func.count(m.SubmapTile.id))) > 0
        assert {e.action for e in s.scalars(select(m.Event))} >= {"create", "import", "done"}


def test_failed_import_leaves_the_database_as_it_was(tmp_path, intel_lines):
    store = Store(tmp_path / "data")
    pid = _project(store)
    bad = tmp_path / "bad.clf"
    lines = [line for line in intel_lines[:300] if line.startswith("FLASER")]
    lines[5] = lines[5][:200] + "\n"
    bad.write_text("".join(lines))
    job_id = create_job(store, pid, input_path=str(bad))
    assert run_job(store, job_id) == "failed"
    with store.session() as s:
        job = s.get(m.Job, job_id)
        assert "bad.clf, line 6" in job.error and "truncated" in job.error
        assert s.scalar(select(func.count(m.Recording.id))) == 0
    assert not any((store.data_dir / "recordings").glob("*")) if (store.data_dir / "recordings").exists() else True


def test_odometry_free_log_is_mapped_with_lidar_odometry(tmp_path):
    import bz2

    from datapaths import MIT

    head = tmp_path / "mit-head.clf"
    with bz2.open(MIT, "rt") as f:
        head.write_text("".join(line for _, line in zip(range(300), f)))
    store = Store(tmp_path / "data")
    job_id = create_job(store, _project(store), input_path=str(head))
    assert run_job(store, job_id) == "done"
    with store.session() as s:
        job = s.get(m.Job, job_id)
        assert job.report["slam"]["method"] == "rbpf+lidar-odometry"
        poses = unpack_array(repo.latest_trajectory(s, job.recording_id)[0].poses)
        assert np.abs(poses[-1, :2]).max() > 1.0  # it moved: not stuck at the origin


def test_cancel_queued_and_running(tmp_path, intel_head):
    store = Store(tmp_path / "data")
    pid = _project(store)
    j1 = create_job(store, pid, input_path=str(intel_head))
    assert request_cancel(store, j1) == "cancelled"
    assert run_job(store, j1) == "cancelled"  # not claimed again
    j2 = create_job(store, pid, input_path=str(intel_head))

    def cancel_during_slam(stage, fraction, message):
        if stage == "slam":
            request_cancel(store, j2)

    assert run_job(store, j2, on_progress=cancel_during_slam) == "cancelled"
    with store.session() as s:
        job = s.get(m.Job, j2)
        assert job.finished_stages == ["import"]
        assert s.scalar(select(func.count(m.Trajectory.id))) == 0  # the slam stage wrote nothing


def test_unknown_stage_is_refused(tmp_path, intel_head):
    from slamdesk.errors import InputError

    store = Store(tmp_path / "data")
    with pytest.raises(InputError, match="unknown or not yet available stage 'colour'"):
        create_job(store, _project(store), input_path=str(intel_head), stages_=["import", "colour"])


def test_job_killed_mid_stage_resumes_from_last_finished_stage(tmp_path, intel_lines):
    """A worker process is killed (SIGKILL) during the render stage; a new worker resumes the job
    after `slam` without importing or running SLAM again."""
    log = tmp_path / "intel-big.clf"
    log.write_text("".join(intel_lines[:20000]))  # ~6,800 scans: render takes a few seconds
    data = tmp_path / "data"
    store = Store(data)
    passthrough = PipelineConfig.model_validate({"slam": {"method": "odometry-passthrough"}})
    job_id = create_job(store, _project(store), input_path=str(log), stages_=["import", "slam", "render"],
                        config=passthrough)
    env = {**os.environ, "SLAMDESK_STALE_S": "1"}
    proc = subprocess.Popen([sys.executable, "-m", "slamdesk.cli", "worker", "--data", str(data), "--once"],
                            env=env, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
    deadline = time.time() + 120
    try:
        while time.time() < deadline:
            with store.session() as s:
                job = s.get(m.Job, job_id)
                if job.stage == "render" and job.status == "running":
                    break
                assert job.status in ("queued", "running"), job.error
            time.sleep(0.05)
        else:
            pytest.fail("the worker never reached the render stage")
    finally:
        proc.send_signal(signal.SIGKILL)
        proc.wait()
    with store.session() as s:
        job = s.get(m.Job, job_id)
        assert job.status == "running" and job.finished_stages == ["import", "slam"]
        traj_id = s.scalars(select(m.Trajectory.id)).one()
        rec_id = job.recording_id
    time.sleep(1.2)
    assert recover_interrupted(store, stale_s=1) == [job_id]
    Worker(store).run_pending()
    with store.session() as s:
        job = s.get(m.Job, job_id)
        assert job.status == "done", job.error
        assert job.finished_stages == ["import", "slam", "render"] and job.attempts == 2
        assert s.scalar(select(func.count(m.Recording.id))) == 1 and job.recording_id == rec_id
        assert s.scalars(select(m.Trajectory.id)).one() == traj_id  # slam did not run again
        assert s.scalar(select(func.count(m.Submap.id))) > 0


def test_a_running_slam_stage_shows_the_map_so_far(tmp_path, intel_head, monkeypatch):
    """While the slam stage runs, the job's preview (LiDAR odometry's local map and path, then the
    best particle's map and path) is renewed every few seconds; it goes when the job ends."""
    import cv2

    from apitools import api_client
    from slamdesk.jobs import preview

    monkeypatch.setattr(preview, "PREVIEW_EVERY_S", 0.3)
    store = Store(tmp_path / "data")
    pid = _project(store)
    job_id = create_job(store, pid, input_path=str(intel_head), stages_=["import", "slam"])
    seen: dict[int, bytes] = {}
    phases: list[str] = []

    def look(stage, fraction, message):
        with store.session() as s:
            row = s.get(m.JobPreview, job_id)
            if row is not None:
                assert s.get(m.Job, job_id).preview_at == row.at and row.total > 300
                seen[row.scans] = row.png
                if not phases or phases[-1] != row.phase:
                    phases.append(row.phase)

    assert run_job(store, job_id, on_progress=look) == "done"
    assert len(seen) >= 3, sorted(seen)
    assert phases == ["LiDAR odometry", "particle filter"], phases  # each phase in turn, none back
    first, last = (cv2.imdecode(np.frombuffer(seen[k], np.uint8), cv2.IMREAD_COLOR) for k in (min(seen), max(seen)))
    for img in (first, last):
        red = (img[:, :, 2] > 150) & (img[:, :, 0] < 100)  # the path
        walls = img.max(axis=2) < 60
        assert red.sum() > 20 and walls.sum() > 50
    assert last.shape[0] * last.shape[1] > first.shape[0] * first.shape[1]  # the map grew
    with store.session() as s:
        assert s.get(m.JobPreview, job_id) is None and s.get(m.Job, job_id).preview_at is None
    with api_client(store, worker=False) as c:
        r = c.get(f"/api/jobs/{job_id}/preview.png")
        assert r.status_code == 404 and "it is done" in r.json()["detail"]
