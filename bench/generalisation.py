"""Buildings nobody tuned on: the whole pipeline with its defaults on generated worlds
(`builtin:random`, recording/simulator/generator.py), judged against their ground truth.

    .venv/bin/python bench/generalisation.py [--seeds 1000-1019] [--out out/generalisation] [--resume]
                                             [--keep] [--recordings FOLDER] [--config FILE]

Seeds 1000-1019 are the benchmark's and are never used to choose a default; tune on seeds below
1000 (e.g. --seeds 0-9). Seeds 2000-2019 are a second held-out set: judged on, never looked into. Per world: the rig, the trajectory's error after a rigid fit to the
truth (ATE RMSE / max), whether it diverged (ATE max > 1 m), the spans between every pair of
targets (RMSE, max, how many within 5 cm), whether every span off by more than 5 cm is marked
"not verified by the map" (the product warned), the flagged stretches, and the automatically
accepted loops checked against the true relative pose (right: within 0.3 m). Each world's
result is written to OUT/results.json as it finishes (--resume skips the worlds already there);
the last line is one JSON object with the totals against the issue's bars."""

from __future__ import annotations

import argparse
import json
import shutil
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
from sqlalchemy import select

sys.path.insert(0, str(Path(__file__).resolve().parent))
from survey_benchmark import span_report  # noqa: E402

from slamdesk.metrics.alignment import rigid_fit_2d  # noqa: E402
from slamdesk.recording.model import interpolate_poses  # noqa: E402
from slamdesk.recording.simulator import generate_world  # noqa: E402
from slamdesk import se2  # noqa: E402
from slamdesk.store import Store, repo  # noqa: E402
from slamdesk.store import models as m  # noqa: E402

RIGHT_LOOP_M = 0.3
DIVERGED_M = 1.0


def seeds_of(text: str) -> list[int]:
    out = []
    for part in text.split(","):
        a, _, b = part.partition("-")
        out += list(range(int(a), int(b) + 1)) if b else [int(a)]
    return out


def cli(*args) -> None:
    subprocess.run([sys.executable, "-m", "slamdesk.cli", *map(str, args)], check=True, stdout=subprocess.DEVNULL,
                   stderr=subprocess.DEVNULL)


def judge(rec_dir: Path, map_dir: Path) -> dict:
    report, rec, _ = span_report(rec_dir, map_dir)
    gt = rec.ground_truth
    store = Store(map_dir, url=f"sqlite:///{(map_dir / 'project.sqlite').resolve().as_posix()}")
    with store.session() as s:
        rid = s.scalars(select(m.Recording.id)).one()
        _, t, poses = repo.latest_trajectory(s, rid)
        nodes = {n.index: n.timestamp for n in s.scalars(select(m.Node).where(m.Node.recording_id == rid))}
        cands = s.scalars(select(m.LoopCandidate).where(m.LoopCandidate.recording_id == rid)).all()
        stretches = repo.load_weak_stretches(s, rid)
    store.close()
    truth = interpolate_poses(gt.timestamps, gt.poses, t)
    R, tr = rigid_fit_2d(poses[:, :2], truth[:, :2])
    err = np.linalg.norm(poses[:, :2] @ R.T + tr - truth[:, :2], axis=1)
    auto = [c for c in cands if c.status == "accepted" and c.method != "manual"]
    wrong = []
    for c in auto:
        ta, tb = interpolate_poses(gt.timestamps, gt.poses, np.array([nodes[c.node_a], nodes[c.node_b]]))
        true_delta = se2.between(ta, tb)
        wrong.append(float(np.hypot(*(true_delta[:2] - np.array([c.dx, c.dy])))))
    spans = [sp for sp in report["spans"] if sp.get("error_m") is not None]
    off = [sp for sp in spans if abs(sp["error_m"]) > 0.05]
    sm = report["summary"]
    return {
        "ate_rmse_m": float(np.sqrt(np.mean(err ** 2))), "ate_max_m": float(err.max()),
        "diverged": bool(err.max() > DIVERGED_M),
        "spans": len(spans), "span_rmse_m": sm["rmse_m"], "span_max_m": sm["max_abs_error_m"],
        "spans_within_5cm": sm["passed"], "spans_off": len(off),
        "spans_off_warned": sum(1 for sp in off if sp.get("verified_by_map") is False),
        "spans_not_verified": sm.get("not_verified_by_map", 0),
        "stretches": len(stretches), "stretch_m": float(sum(r.length_m for r in stretches)),
        "loops_auto": len(auto), "loops_auto_wrong": sum(1 for e in wrong if e > RIGHT_LOOP_M),
        "loop_worst_m": max(wrong, default=0.0),
        "loops_held": sum(1 for c in cands if c.status == "pending"),
    }


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--seeds", default="1000-1019", help="e.g. 1000-1019 (the benchmark's) or 0-9 (for tuning)")
    ap.add_argument("--out", type=Path, default=Path("out/generalisation"))
    ap.add_argument("--resume", action="store_true", help="keep the worlds already in OUT/results.json")
    ap.add_argument("--keep", action="store_true", help="keep each world's recording and map under OUT")
    ap.add_argument("--config", help="a pipeline config for `slamdesk map` (default: the defaults)")
    ap.add_argument("--recordings", type=Path, help="a folder an earlier --keep run wrote: a world whose "
                    "FOLDER/random-N/recording exists is mapped from it instead of simulated again")
    args = ap.parse_args()
    args.out.mkdir(parents=True, exist_ok=True)
    path = args.out / "results.json"
    results = json.loads(path.read_text()) if args.resume and path.exists() else {}
    for seed in seeds_of(args.seeds):
        if str(seed) in results:
            continue
        world = generate_world(seed)
        work = args.out / f"random-{seed}"
        shutil.rmtree(work, ignore_errors=True)
        t0 = time.perf_counter()
        rec = args.recordings / f"random-{seed}" / "recording" if args.recordings else None
        if rec is None or not (rec / "recording.json").exists():
            rec = work / "recording"
            cli("simulate", "builtin:random", "--seed", seed, "--out", rec)
        t1 = time.perf_counter()
        cli("map", rec, "--out", work / "map", "--seed", 0, *(["--config", args.config] if args.config else []))
        t2 = time.perf_counter()
        r = judge(rec, work / "map")
        r.update(seed=seed, description=world.description, walk_s=round(float(json.loads(
            (rec / "recording.json").read_text()).get("metadata", {}).get("duration_s", 0.0)), 1),
            simulate_s=round(t1 - t0, 1), map_s=round(t2 - t1, 1))
        results[str(seed)] = r
        path.write_text(json.dumps(results, indent=2))
        if not args.keep:
            shutil.rmtree(work, ignore_errors=True)
        print(f"{seed}: ATE {100 * r['ate_rmse_m']:.1f} / {100 * r['ate_max_m']:.1f} cm"
              f"{' DIVERGED' if r['diverged'] else ''}; spans RMSE {100 * r['span_rmse_m']:.2f} max "
              f"{100 * r['span_max_m']:.2f} cm, {r['spans_within_5cm']}/{r['spans']} within 5 cm, "
              f"{r['spans_off_warned']}/{r['spans_off']} off ones warned; {r['stretches']} stretches "
              f"{r['stretch_m']:.1f} m; loops {r['loops_auto']} auto ({r['loops_auto_wrong']} wrong, worst "
              f"{r['loop_worst_m']:.2f} m) / {r['loops_held']} held; map {r['map_s']:.0f} s for {r['walk_s']:.0f} s "
              f"walked", flush=True)
    rows = [results[str(s)] for s in seeds_of(args.seeds) if str(s) in results]
    print(f"\n{'seed':>5} {'rig':<34}{'ATE cm':>8}{'span RMSE':>10}{'max cm':>8}{'in 5cm':>8}{'warned':>8}"
          f"{'weak m':>8}{'loops':>9}{'map/walk s':>12}")
    for r in rows:
        rig = r["description"].split("rig: ")[-1].split(",")[0] + (" +odo" if "with wheel" in r["description"] else "")
        print(f"{r['seed']:>5} {rig:<34}{100 * r['ate_rmse_m']:>8.1f}{100 * r['span_rmse_m']:>10.2f}"
              f"{100 * r['span_max_m']:>8.2f}{r['spans_within_5cm']:>5}/{r['spans']:<3}{r['spans_off_warned']:>4}/"
              f"{r['spans_off']:<3}{r['stretch_m']:>8.1f}{r['loops_auto']:>5}/{r['loops_auto_wrong']:<3}"
              f"{r['map_s']:>7.0f}/{r['walk_s']:<4.0f}")
    if not rows:
        return
    all_ok = [r for r in rows if r["spans_off"] == 0]
    warned = [r for r in rows if r["spans_off"] and r["spans_off_warned"] == r["spans_off"]]
    total = {
        "worlds": len(rows), "diverged": sum(r["diverged"] for r in rows),
        "worlds_every_span_within_5cm": len(all_ok),
        "median_span_rmse_m": float(np.median([r["span_rmse_m"] for r in rows])),
        "worlds_with_an_off_span": len(rows) - len(all_ok),
        "of_them_warned": len(warned),
        "loops_auto": sum(r["loops_auto"] for r in rows), "loops_auto_wrong": sum(r["loops_auto_wrong"] for r in rows),
        "median_ate_rmse_m": float(np.median([r["ate_rmse_m"] for r in rows])),
        "map_s": round(sum(r["map_s"] for r in rows), 1), "walk_s": round(sum(r["walk_s"] for r in rows), 1),
    }
    print(f"\nbars: no divergence ({total['diverged']} diverged); every span within 5 cm on >= 19 of 20 "
          f"({total['worlds_every_span_within_5cm']} of {len(rows)}); median span RMSE <= 2 cm "
          f"({100 * total['median_span_rmse_m']:.2f}); worlds with a span off > 5 cm warned "
          f"({len(warned)} of {total['worlds_with_an_off_span']}); auto loops right "
          f"({total['loops_auto'] - total['loops_auto_wrong']} of {total['loops_auto']})")
    print(json.dumps(total))


if __name__ == "__main__":
    main()
