"""`slamdesk ...`: the command line. Every processing command goes through the same job
pipeline as the server (slamdesk.jobs)."""

from __future__ import annotations

import argparse
import json
import platform
import sys
import time
from pathlib import Path
from typing import Any

from . import __version__
from .errors import InputError, SlamdeskError

DEMO_PROJECT = "demo"


def _store(data: str | None):
    from .store import Store

    return Store(data)


def _project_id(store, name: str, actor: str = "cli") -> int:
    from sqlalchemy import select

    from .store import models as m
    from .store import repo

    with store.session() as s:
        p = s.scalars(select(m.Project).where(m.Project.name == name)).first()
        if p is None:
            p = m.Project(name=name)
            s.add(p)
            s.flush()
            repo.log_event(s, actor, "create", "project", p.id, p.id, name=name)
        return p.id


class _Bar:
    """One tqdm bar per stage, on a terminal; plain lines otherwise."""

    def __init__(self, enabled: bool):
        self.enabled = enabled
        self.bar: Any = None  # a tqdm bar while a stage runs
        self.stage: str | None = None

    def __call__(self, stage: str, fraction: float, message: str) -> None:
        if not self.enabled:
            return
        from tqdm import tqdm

        if stage != self.stage:
            self.close()
            self.stage = stage
            self.bar = tqdm(total=100, desc=f"{stage:>8}", bar_format="{desc} {bar} {percentage:3.0f}% {postfix}",
                            leave=True, file=sys.stderr)
        self.bar.n = int(round(100 * min(max(fraction, 0.0), 1.0)))
        self.bar.set_postfix_str(message[:60], refresh=True)

    def close(self):
        if self.bar is not None:
            self.bar.close()
            self.bar = None


def _run_inline(store, job_id: int) -> str:
    from .jobs import run_job

    bar = _Bar(sys.stderr.isatty())
    try:
        return run_job(store, job_id, worker="cli", on_progress=bar)
    finally:
        bar.close()


def _job_error(store, job_id: int) -> str:
    from .store import models as m

    with store.session() as s:
        j = s.get(m.Job, job_id)
        return j.error or j.message


def cmd_import(args) -> int:
    from .jobs import create_job

    store = _store(args.data)
    pid = _project_id(store, args.project)
    path = str(Path(args.path).resolve())
    stages = ["import"] if args.no_process else None
    job_id = create_job(store, pid, input_path=path, stages_=stages, actor="cli")
    if args.queue:
        print(f"queued job {job_id}: a running `slamdesk serve` or `slamdesk worker` on {store.data_dir} will run it")
        return 0
    status = _run_inline(store, job_id)
    if status != "done":
        raise SlamdeskError(f"job {job_id} {status}: {_job_error(store, job_id)}")
    from .store import models as m

    with store.session() as s:
        j = s.get(m.Job, job_id)
        print(f"imported {path} as recording {j.recording_id} (job {job_id}, {', '.join(j.stages)})")
    return 0


def cmd_jobs(args) -> int:
    from sqlalchemy import select

    from .store import models as m

    store = _store(args.data)
    with store.session() as s:
        rows = s.scalars(select(m.Job).order_by(m.Job.id)).all()
        if args.json:
            print(json.dumps([{"id": j.id, "project_id": j.project_id, "recording_id": j.recording_id,
                               "status": j.status, "stage": j.stage, "fraction": j.fraction, "message": j.message,
                               "stages": j.stages, "finished_stages": j.finished_stages, "error": j.error}
                              for j in rows], indent=2))
            return 0
        if not rows:
            print(f"no jobs in {store.data_dir}")
            return 0
        print(f"{'id':>4}  {'status':<10} {'stage':<9} {'done':>5}  message")
        for j in rows:
            print(f"{j.id:>4}  {j.status:<10} {j.stage or '-':<9} {100 * j.fraction:>4.0f}%  {j.message}")
    return 0


def cmd_cancel(args) -> int:
    from .jobs import request_cancel

    status = request_cancel(_store(args.data), args.job)
    print(f"job {args.job}: {status}")
    return 0


def cmd_worker(args) -> int:
    import os

    if args.config:
        from .config import load_worker_config

        cfg = load_worker_config(args.config)
        for key, value in cfg.environment().items():  # before the job modules read them
            os.environ.setdefault(key, value)
        args.name = args.name or cfg.name
    from .jobs import Worker

    if args.cluster:
        from .jobs.cluster import run_cluster_worker

        store = _store(args.data)
        print(f"cluster worker {args.name or ''} taking jobs from {store.engine.url.render_as_string(hide_password=True)}"
              " (Ctrl-C stops)", flush=True)
        run_cluster_worker(store, args.name, wait=not args.once)
        return 0
    w = Worker(_store(args.data), name=args.name, kind="standalone")
    if args.once:
        print(f"ran {w.run_pending()} job(s)")
        return 0
    print(f"worker {w.name} waiting for jobs in {w.store.data_dir} (Ctrl-C stops)")
    w.loop()
    return 0


def cmd_serve(args) -> int:
    from .server import serve

    serve(args.data, args.host, args.port, worker=not args.no_worker,
          viewer_port=None if getattr(args, "no_viewer", False) else getattr(args, "viewer_port", 8080),
          viewer_points=getattr(args, "viewer_points", 200_000), allowed_hosts=getattr(args, "allowed_host", None),
          cluster=getattr(args, "cluster", False))
    return 0


def _read_password(args) -> str | None:
    """--password-stdin: the first line of stdin; on a terminal: asked twice; else none."""
    import getpass

    if args.password_stdin:
        return sys.stdin.readline().rstrip("\n") or None
    if not sys.stdin.isatty():
        return None
    first = getpass.getpass(f"password for {args.name} (empty: API token only): ")
    if first and getpass.getpass("again: ") != first:
        raise SlamdeskError("the two passwords differ")
    return first or None


def cmd_users(args) -> int:
    """Users and roles: add one (prints its API token once), list, remove, set a password, a new token."""
    from .store import repo, users

    store = _store(args.data)
    with store.session() as s:
        if args.action == "list":
            for u in users.list_users(s):
                print(f"{u.name}\t{u.role}\t{'password' if u.password_hash else 'token only'}")
            return 0
        if args.action == "add":
            user, token = users.create_user(s, args.name, args.role, _read_password(args))
            repo.log_event(s, "cli", "create", "user", user.id, name=user.name, role=user.role)
            print(f"added {user.name} ({user.role}). API token, shown only now:\n{token}")
            return 0
        user = users.get_user(s, args.name)
        if args.action == "remove":
            repo.log_event(s, "cli", "delete", "user", user.id, name=user.name)
            users.delete_user(s, user)
            print(f"removed {args.name}")
        elif args.action == "passwd":
            password = _read_password(args)
            if not password:
                raise SlamdeskError("no password given (type it at the prompt, or pipe it with --password-stdin)")
            users.set_password(s, user, password)
            print(f"password of {args.name} set; their browser sessions are signed out")
        elif args.action == "token":
            if args.revoke:
                print(f"revoked {users.revoke_tokens(s, user)} token(s) of {args.name}")
            token = users.new_token(s, user, "cli")
            print(f"new API token of {args.name}, shown only now:\n{token}")
        elif args.action == "role":
            users.set_role(s, user, args.role)
            print(f"{args.name} is now a {args.role}")
    return 0


def cmd_db_copy(args) -> int:
    """The data folder's database copied into another (empty) one, e.g. the cluster's PostgreSQL."""
    from .store.copy import copy_database
    from .store.db import make_engine

    store = _store(args.data)
    target = make_engine(args.to)
    try:
        copied = copy_database(store.engine, target, shown=target.url.render_as_string(hide_password=True))
    finally:
        target.dispose()
    print(f"copied {sum(copied.values())} rows in {len(copied)} tables; point SLAMDESK_DATABASE_URL at the new "
          f"database (the files stay in {store.data_dir})")
    return 0


def cmd_demo(args) -> int:
    """The built-in demo: simulate the office-loop survey (once), process it, serve it."""
    from sqlalchemy import select

    from .jobs import create_job
    from .recording.simulator import load_world, write_simulation
    from .store import models as m

    store = _store(args.data)
    if args.input:
        src = Path(args.input).resolve()
        if not src.exists():
            raise SlamdeskError(f"{src}: the demo recording does not exist")
    else:
        src = store.data_dir / "demo" / "office-loop"
        if not (src / "recording.json").is_file():
            world, base = load_world("builtin:office-loop")
            bar = _Bar(sys.stderr.isatty())
            print(f"simulating the demo survey ({world.name}) into {src}")
            try:
                write_simulation(world, src, seed=0, base_dir=base, progress=lambda f, msg: bar("simulate", f, msg))
            finally:
                bar.close()
    pid = _project_id(store, DEMO_PROJECT)
    with store.session() as s:
        have = s.scalars(select(m.Job).where(m.Job.project_id == pid, m.Job.status.in_(["queued", "running", "done"]))).first()
    if have is None:
        create_job(store, pid, input_path=str(src), actor="demo")
        print(f"queued the demo job for {src}: follow it in the dashboard")
    store.close()
    return cmd_serve(args)


def cmd_map(args) -> int:
    from .config import load_config
    from .jobs import create_job
    from .jobs.pipeline import peak_memory, reset_stage_peak
    from .jobs.products import export_products
    from .store import Store, repo
    from .store import models as m

    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    cfg = load_config(args.config)
    db = out / "project.sqlite"
    store = Store(out, url=f"sqlite:///{db.resolve().as_posix()}")
    pid = _project_id(store, "map")
    src = str(Path(args.input).resolve())
    t0 = time.perf_counter()
    options = {"line_odometry": True} if args.line_odometry else None
    job_id = create_job(store, pid, input_path=src, config=cfg, seed=args.seed, actor="cli", input_options=options)
    status = _run_inline(store, job_id)
    if status != "done":
        raise SlamdeskError(f"{src}: job {job_id} {status}: {_job_error(store, job_id)}")
    with store.session() as s:
        job = repo.get_or_404(s, m.Job, job_id)
        if job.recording_id is None:
            raise SlamdeskError(f"{src}: job {job_id} made no recording")
        rec_id, stage_report = job.recording_id, job.report
        summary = repo.get_or_404(s, m.Recording, rec_id).summary
    t1 = time.perf_counter()
    reset_stage_peak()
    files = export_products(store, rec_id, out, cfg)
    export_peak = peak_memory().get("stage_peak_mib")
    report = {
        "slamdesk_version": __version__,
        "input": src,
        "seed": args.seed,
        "recording": summary,
        "stages": stage_report,
        "seconds": {**{k: v.get("seconds") for k, v in stage_report.items()},
                    "export": round(time.perf_counter() - t1, 3), "total": round(time.perf_counter() - t0, 3)},
        # each stage's own peak resident memory (Linux), the exports' too
        "peak_mib": {**{k: v.get("stage_peak_mib") for k, v in stage_report.items()}, "export": export_peak},
        "files": files,
        "machine": {"python": platform.python_version(), "platform": platform.platform()},
        "config": cfg.model_dump(),
    }
    (out / "report.json").write_text(json.dumps(report, indent=2))
    print(f"wrote {', '.join(sorted(files.values()))}, report.json to {out}")
    print(f"slam method: {stage_report['slam']['method']}; {report['seconds']['total']:.1f} s in all")
    return 0


def cmd_simulate(args) -> int:
    from .recording.simulator import load_world, write_simulation

    world, base = load_world(args.world, seed=args.seed)
    bar = _Bar(sys.stderr.isatty())
    t0 = time.perf_counter()
    try:
        out = write_simulation(world, Path(args.out), args.seed, base, args.duration,
                               progress=lambda f, m: bar("simulate", f, m))
    finally:
        bar.close()
    print(f"simulated {world.name} (seed {args.seed}) into {out} in {time.perf_counter() - t0:.1f} s")
    return 0


def cmd_generate_world(args) -> int:
    from .recording.simulator import generate_world

    world = generate_world(args.seed)
    out = Path(args.out)
    if out.exists() and not args.force:
        raise SlamdeskError(f"{out}: exists; choose a new file or pass --force")
    out.write_text(world.model_dump_json(indent=2))
    print(f"wrote {world.name} to {out}: {world.description}")
    return 0


def cmd_simulate_calibration(args) -> int:
    from .recording.captures import write_captures
    from .recording.simulator.calibration import simulate_captures

    out = Path(args.out)
    if out.exists() and any(out.iterdir()):
        raise SlamdeskError(f"{out}: exists and is not empty; choose a new folder")
    t0 = time.perf_counter()
    write_captures(simulate_captures(args.captures, args.seed), out)
    print(f"simulated {args.captures} checkerboard captures (seed {args.seed}) into {out} in "
          f"{time.perf_counter() - t0:.1f} s; the true extrinsic is in {out / 'ground_truth' / 'extrinsic.json'}")
    return 0


def cmd_calibrate(args) -> int:
    """The LiDAR-camera extrinsic from a folder of checkerboard captures."""
    import cv2

    from .cloud.calibration import CalibrationError, calibrate, check_image, transform_error
    from .recording.captures import read_captures

    folder = Path(args.captures)
    caps = read_captures(folder)
    try:
        res, views = calibrate(caps)
    except CalibrationError as e:
        raise SlamdeskError(f"{folder}: {e}") from None
    out = Path(args.out) if args.out else folder / "extrinsic.json"
    report = res.to_dict()
    if caps.true_T_base_camera is not None:
        dt, dr = transform_error(res.T_base_camera, caps.true_T_base_camera)
        report["error_vs_truth"] = {"translation_m": dt, "rotation_deg": dr}
    out.write_text(json.dumps(report, indent=2))
    check = Path(args.check) if args.check else out.with_name("calibration-check.png")
    cv2.imwrite(str(check), check_image(caps, res.T_camera_lidar, views))
    print(f"{len(res.boards_used)} of {len(caps.images)} captures used; point-to-plane RMS "
          f"{100 * res.rms_m:.2f} cm, corner reprojection {res.reprojection_px:.2f} px; 1-sigma "
          f"{res.sigma_rotation_deg:.3f} deg, {1000 * res.sigma_translation_m:.1f} mm")
    if "error_vs_truth" in report:
        truth = report["error_vs_truth"]
        print(f"against the simulated truth: {1000 * truth['translation_m']:.1f} mm, {truth['rotation_deg']:.3f} deg")
    print(f"wrote {out} (T_base_camera for the recording) and the check image {check}")
    return 0


def cmd_vocabulary(args) -> int:
    """Train a vocabulary from recordings' camera images and from folders of images."""
    import cv2

    from .config import LoopConfig
    from .loops.vocabulary import Vocabulary, orb_features
    from .loops.visual import describe_camera
    from .recording import read_recording

    cfg = LoopConfig()
    descs = []
    for src in args.sources:
        p = Path(src)
        images = sorted(q for q in p.iterdir() if q.suffix.lower() in (".png", ".jpg", ".jpeg")) if p.is_dir() else []
        if images:
            for q in images[:: args.every]:
                img = cv2.imread(str(q), cv2.IMREAD_GRAYSCALE)
                if img is None:
                    raise InputError(q, "is not an image OpenCV can read")
                descs.append(orb_features(img, cfg.orb_features))
            continue
        rec = read_recording(p)
        if not rec.cameras:
            raise InputError(p, "has no camera images and is not a folder of images")
        cam = rec.cameras[0]
        cam.image_paths = cam.image_paths[:: args.every]
        descs += describe_camera(cam, cfg)
    if not descs:
        raise InputError(args.sources[0], "gave no images to train on")
    t0 = time.perf_counter()
    voc = Vocabulary.train(descs, k=args.k, levels=args.levels, seed=args.seed)
    voc.save(args.out)
    print(f"trained a vocabulary of {voc.num_words} words (k={args.k}, L={args.levels}) on "
          f"{sum(len(d) for d in descs)} ORB descriptors of {len(descs)} images in {time.perf_counter() - t0:.1f} s; "
          f"wrote {args.out}")
    return 0


def cmd_eval_relations(args) -> int:
    from .metrics.relations import evaluate_relations, read_relations
    from .recording.tum import read_tum

    t, poses = read_tum(Path(args.trajectory))
    res = evaluate_relations(t, poses, read_relations(args.relations))
    if args.json:
        print(json.dumps(res.as_dict(), indent=2))
    else:
        print(res.summary())
    return 0


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="slamdesk", description="Mobile-mapping survey editor: 2D LiDAR SLAM, "
                                "loop review, 3D cloud and survey report.")
    p.add_argument("--version", action="version", version=f"slamdesk {__version__}")
    sub = p.add_subparsers(dest="command", required=True, metavar="COMMAND")

    def data_arg(sp):
        sp.add_argument("--data", default=None, help="data folder (database + recordings); "
                        "default $SLAMDESK_DATA or ./data")

    sp = sub.add_parser("import", help="import a recording (CARMEN log, ROS bag, recording folder) and process it")
    sp.add_argument("path")
    data_arg(sp)
    sp.add_argument("--project", default="default", help="project name (created if new)")
    sp.add_argument("--no-process", action="store_true", help="only import, do not run the pipeline")
    sp.add_argument("--queue", action="store_true", help="queue the job for a running server/worker instead")
    sp.set_defaults(func=cmd_import)

    sp = sub.add_parser("jobs", help="list jobs and their progress")
    data_arg(sp)
    sp.add_argument("--json", action="store_true")
    sp.set_defaults(func=cmd_jobs)

    sp = sub.add_parser("cancel", help="cancel a job")
    sp.add_argument("job", type=int)
    data_arg(sp)
    sp.set_defaults(func=cmd_cancel)

    sp = sub.add_parser("serve", help="serve the dashboard and API, with a job worker")
    data_arg(sp)
    sp.add_argument("--host", default="127.0.0.1")
    sp.add_argument("--port", type=int, default=8000)
    sp.add_argument("--no-worker", action="store_true", help="do not run jobs in this process")
    sp.add_argument("--cluster", action="store_true", help="hand queued jobs to the cluster's workers (`slamdesk "
                    "worker --cluster`) through the task queue in SLAMDESK_DATABASE_URL's PostgreSQL; no worker here")
    sp.add_argument("--viewer-port", type=int, default=8080, help="the 3D viewer's port (viser; the next free one "
                    "if taken)")
    sp.add_argument("--no-viewer", action="store_true", help="do not start the 3D viewer")
    sp.add_argument("--viewer-points", type=int, default=200_000, help="cloud points sent to the browser (an "
                    "even sample; picking and exports use all)")
    sp.add_argument("--allowed-host", action="append", default=[], metavar="NAME", help="a host name clients reach "
                    "this server by (besides loopback, --host and this machine's names); repeatable")
    sp.set_defaults(func=cmd_serve)

    sp = sub.add_parser("users", help="users and roles (viewer, reviewer, admin) and their API tokens")
    usub = sp.add_subparsers(dest="action", required=True, metavar="ACTION")
    for action, text in (("add", "add a user; prints their API token once"), ("list", "list the users"),
                         ("remove", "remove a user"), ("passwd", "set a user's password (the dashboard's login)"),
                         ("token", "a new API token for a user"), ("role", "change a user's role")):
        up = usub.add_parser(action, help=text)
        data_arg(up)
        if action != "list":
            up.add_argument("name")
        if action in ("add", "role"):
            up.add_argument("--role", required=True, choices=["viewer", "reviewer", "admin"])
        if action in ("add", "passwd"):
            up.add_argument("--password-stdin", action="store_true", help="read the password from stdin")
        if action == "token":
            up.add_argument("--revoke", action="store_true", help="revoke their other tokens first")
        up.set_defaults(func=cmd_users)

    sp = sub.add_parser("db", help="the project database")
    dsub = sp.add_subparsers(dest="action", required=True, metavar="ACTION")
    dp = dsub.add_parser("copy", help="copy the data folder's database into an empty one (SQLite into "
                         "PostgreSQL for the cluster); a failed copy leaves the target empty")
    data_arg(dp)
    dp.add_argument("--to", required=True, metavar="URL", help="the target's SQLAlchemy URL, e.g. "
                    "postgresql+psycopg://slamdesk@db/slamdesk (its password in ~/.pgpass, not on the command line)")
    dp.set_defaults(func=cmd_db_copy)

    sp = sub.add_parser("worker", help="run queued jobs (a worker outside the server)")
    data_arg(sp)
    sp.add_argument("--once", action="store_true", help="run what is queued, then exit")
    sp.add_argument("--cluster", action="store_true", help="a worker of the cluster: take jobs from the task queue "
                    "(procrastinate) in SLAMDESK_DATABASE_URL's PostgreSQL, on any machine")
    sp.add_argument("--name", default=None, help="the worker's name in the jobs' records (default host:pid)")
    sp.add_argument("--config", metavar="FILE", help="a TOML or JSON file whose [worker] table sets name, data, "
                    "database_url, objects, stale_s (the environment and the options above win over it)")
    sp.set_defaults(func=cmd_worker)

    sp = sub.add_parser("demo", help="process the built-in demo and serve it in the browser")
    data_arg(sp)
    sp.add_argument("--input", default=None, help="a recording to use instead of the simulated office-loop survey")
    sp.add_argument("--host", default="127.0.0.1")
    sp.add_argument("--port", type=int, default=8000)
    sp.add_argument("--viewer-port", type=int, default=8080)
    sp.set_defaults(func=cmd_demo, no_worker=False, no_viewer=False)

    sp = sub.add_parser("map", help="the whole pipeline, headless, then the exports")
    sp.add_argument("input", help="recording: CARMEN log, ROS bag or recording folder")
    sp.add_argument("--out", required=True, help="output folder (project.sqlite, trajectory.tum, map.pgm/yaml, "
                    "graph.g2o, report.json)")
    sp.add_argument("--config", help="pipeline config, JSON or TOML")
    sp.add_argument("--seed", type=int, default=0)
    sp.add_argument("--line-odometry", action="store_true", help="a CARMEN log without ODOM lines: take the robot "
                    "pose of each laser line as odometry")
    sp.set_defaults(func=cmd_map)

    sp = sub.add_parser("simulate", help="simulate a survey of a world (builtin:office-loop, builtin:walking-street, "
                        "builtin:random, or a world JSON file) into a recording folder with ground truth")
    sp.add_argument("world", help="builtin:NAME, builtin:random (a building generated from --seed) or a world file "
                    "(docs/world-format.md)")
    sp.add_argument("--out", required=True, help="the recording folder to write (must not exist)")
    sp.add_argument("--seed", type=int, default=0, help="the sensors' noise, and for builtin:random the building")
    sp.add_argument("--duration", type=float, default=None, help="stop after this many seconds of the path")
    sp.set_defaults(func=cmd_simulate)

    sp = sub.add_parser("generate-world", help="write the building builtin:random draws from a seed as a world "
                        "file, to look at or edit")
    sp.add_argument("--seed", type=int, required=True, help="seeds below 1000 are for tuning; 1000-1019 are "
                    "bench/generalisation.py's")
    sp.add_argument("--out", required=True, help="the world JSON file to write")
    sp.add_argument("--force", action="store_true", help="overwrite --out")
    sp.set_defaults(func=cmd_generate_world)

    sp = sub.add_parser("simulate-calibration", help="simulate checkerboard captures for the LiDAR-camera "
                        "calibration, with a known extrinsic")
    sp.add_argument("--out", required=True, help="the capture folder to write")
    sp.add_argument("--captures", type=int, default=24)
    sp.add_argument("--seed", type=int, default=0)
    sp.set_defaults(func=cmd_simulate_calibration)

    sp = sub.add_parser("calibrate", help="estimate the LiDAR-camera extrinsic from checkerboard captures")
    sp.add_argument("captures", help="a capture folder (calibration.json, capture_NN.png, scans.npz)")
    sp.add_argument("--out", help="the result JSON (default: CAPTURES/extrinsic.json)")
    sp.add_argument("--check", help="the back-projection check image (default: next to the result)")
    sp.set_defaults(func=cmd_calibrate)

    sp = sub.add_parser("vocabulary", help="train the image vocabulary (ORB words) for visual loop candidates")
    sp.add_argument("sources", nargs="+", help="recordings with camera images, or folders of images")
    sp.add_argument("--out", required=True, help="the vocabulary file to write (.npz)")
    sp.add_argument("-k", type=int, default=10, help="branches per node")
    sp.add_argument("--levels", type=int, default=4, help="depth of the tree")
    sp.add_argument("--every", type=int, default=1, help="use every n-th image")
    sp.add_argument("--seed", type=int, default=0)
    sp.set_defaults(func=cmd_vocabulary)

    sp = sub.add_parser("eval", help="accuracy metrics")
    esub = sp.add_subparsers(dest="metric", required=True, metavar="METRIC")
    ep = esub.add_parser("relations", help="Kümmerle et al. relation error of a TUM trajectory")
    ep.add_argument("trajectory", help="TUM file (timestamps as in the log)")
    ep.add_argument("relations", help="relations file: t1 t2 x y z roll pitch yaw")
    ep.add_argument("--json", action="store_true")
    ep.set_defaults(func=cmd_eval_relations)
    return p


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    try:
        return args.func(args)
    except SlamdeskError as e:
        print(f"slamdesk: error: {e}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("slamdesk: interrupted", file=sys.stderr)
        return 130
    except OSError as e:
        print(f"slamdesk: error: {e}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
