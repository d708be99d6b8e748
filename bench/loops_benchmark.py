"""Visual loop candidates against ground truth on the simulated walking-street, and the image
query time with 5,000 images in the database.

    .venv/bin/python bench/loops_benchmark.py [--street RECORDING] [--map OUT]

Without --street it simulates builtin:walking-street (seed 1); without --map it runs
`slamdesk map` on it. An image match or candidate is right when the true positions of its two
ends are within 2 m; recall counts the images that have a true revisit (an image older than the
time window within 2 m) and found a right match."""

from __future__ import annotations

import argparse
import math
import platform
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
from sqlalchemy import select

from slamdesk.config import PipelineConfig
from slamdesk.loops.visual import describe_camera, image_matches
from slamdesk.loops.vocabulary import ImageDatabase, Vocabulary
from slamdesk.recording import read_recording
from slamdesk.recording.model import interpolate_poses
from slamdesk import se2
from slamdesk.store import Store, repo
from slamdesk.store import models as m


def run(*args) -> None:
    subprocess.run([sys.executable, "-m", "slamdesk.cli", *map(str, args)], check=True, stdout=subprocess.DEVNULL)


def image_match_numbers(rec, cfg, voc) -> None:
    cam = rec.cameras[0]
    t0 = time.perf_counter()
    vecs = [voc.bow(d) for d in describe_camera(cam, cfg)]
    t_desc = time.perf_counter() - t0
    gt = interpolate_poses(rec.ground_truth.timestamps, rec.ground_truth.poses, cam.timestamps)
    revisit = np.zeros(len(gt), bool)
    for i in range(len(gt)):
        older = cam.timestamps < cam.timestamps[i] - cfg.time_window_s
        revisit[i] = bool(older.any() and np.hypot(*(gt[older, :2] - gt[i, :2]).T).min() < 2.0)
    print(f"{len(vecs)} panoramas, ORB + BoW {1000 * t_desc / len(vecs):.1f} ms per image; "
          f"{int(revisit.sum())} images have a true revisit")
    for thr in (0.5, 0.7, 0.8, 0.85, 0.9, 1.0):
        c = cfg.model_copy(update={"min_normalised_score": thr, "min_gap_images": 1})
        ms = image_matches(vecs, cam.timestamps, voc.num_words, c)
        right = [x for x in ms if np.hypot(*(gt[x.query, :2] - gt[x.match, :2])) < 2.0]
        print(f"  image matches, normalised score >= {thr}{' (default)' if thr == cfg.min_normalised_score else ''}: "
              f"{len(ms)}, precision {len(right) / max(len(ms), 1):.1%}, recall {len(right) / max(revisit.sum(), 1):.1%}")
    return vecs


def query_time(vecs, voc, n: int = 5000) -> None:
    rng = np.random.default_rng(0)
    db = ImageDatabase(voc.num_words)
    while len(db) < n:  # the recording's vectors, again and again, with their words shuffled a little
        ids, w = vecs[int(rng.integers(len(vecs)))]
        if ids.size:
            keep = rng.random(ids.size) > 0.2
            db.add((ids[keep], w[keep] / w[keep].sum()))
    qs = [vecs[int(i)] for i in rng.integers(len(vecs), size=200)]
    db.query(qs[0])
    t0 = time.perf_counter()
    for q in qs:
        db.query(q)
    print(f"image query with {len(db)} images in the database: {1000 * (time.perf_counter() - t0) / len(qs):.2f} ms")


def candidate_numbers(out: Path, rec) -> None:
    store = Store(out, url=f"sqlite:///{(out / 'project.sqlite').as_posix()}")
    truth = se2.compose(se2.inverse(rec.ground_truth.poses[0]), rec.ground_truth.poses)
    with store.session() as s:
        rid = s.scalars(select(m.Recording.id)).one()
        nodes = {n.index: n for n in repo.load_nodes(s, rid)}
        cands = s.scalars(select(m.LoopCandidate)).all()
        for method in ("visual", "lidar"):
            for status in ("accepted", "pending"):
                cs = [c for c in cands if c.method == method and c.status == status]
                right = 0
                errs = []
                for c in cs:
                    a, b = truth[nodes[c.node_a].scan_index], truth[nodes[c.node_b].scan_index]
                    right += np.hypot(*(a[:2] - b[:2])) < 2.0
                    d = se2.between(se2.between(a, b), np.array([c.dx, c.dy, c.dtheta]))
                    errs.append(math.hypot(d[0], d[1]))
                tail = f", relative pose error vs truth median {np.median(errs):.3f} m" if errs and status == "accepted" else ""
                print(f"  {method} candidates {status}: {len(cs)}, of them at the same true place: {right}{tail}")
        _, _, poses = repo.latest_trajectory(s, rid)
    err = np.hypot(*(poses[:, :2] - truth[:, :2]).T)
    print(f"  trajectory after the graph vs ground truth: mean {err.mean():.3f} m, max {err.max():.3f} m")


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--street")
    ap.add_argument("--map")
    args = ap.parse_args()
    print(f"machine: {platform.machine()}, {platform.platform()}, python {platform.python_version()}")
    cfg = PipelineConfig().loops
    voc = Vocabulary.load()
    with tempfile.TemporaryDirectory() as tmp:
        street = Path(args.street) if args.street else Path(tmp) / "street"
        if not args.street:
            run("simulate", "builtin:walking-street", "--out", street, "--seed", 1)
        rec = read_recording(street)
        print("walking-street, visual loop matching against ground truth")
        vecs = image_match_numbers(rec, cfg, voc)
        query_time(vecs, voc)
        out = Path(args.map) if args.map else Path(tmp) / "map"
        if not args.map:
            t0 = time.perf_counter()
            run("map", street, "--out", out)
            print(f"`slamdesk map` on walking-street: {time.perf_counter() - t0:.1f} s")
        print("candidates stored by the loops stage:")
        candidate_numbers(out, rec)


if __name__ == "__main__":
    main()
