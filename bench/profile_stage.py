"""Where a stage's time goes: one stage's algorithm on a recording under cProfile, its functions by
own time (a numba kernel counts as one function: its time is its own).

    .venv/bin/python bench/profile_stage.py RECORDING [--stage slam|loops|optimise|cloud] [--top 15]

RECORDING: a log or a `slamdesk simulate` folder. The slam stage runs first for the others, not
profiled: the cloud is built along its trajectory, the optimise stage has its odometry edges only
(no loops: the graph is the small part of it). With a cold numba cache the kernels' compilation
counts: run it twice."""

from __future__ import annotations

import argparse
import cProfile
import pstats
import time

from slamdesk.cloud.build import build_cloud
from slamdesk.config import PipelineConfig
from slamdesk.loops.find import find_loops
from slamdesk.graph import GraphEdge
from slamdesk.graph.reoptimise import reoptimise
from slamdesk.recording import read_recording
from slamdesk.slam.mapper import run_slam


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("recording")
    ap.add_argument("--stage", choices=["slam", "loops", "optimise", "cloud"], default="slam")
    ap.add_argument("--top", type=int, default=15)
    args = ap.parse_args()
    rec = read_recording(args.recording)
    cfg = PipelineConfig()
    prof = cProfile.Profile()
    if args.stage == "slam":
        t0 = time.perf_counter()
        prof.enable()
        run_slam(rec, cfg)
        prof.disable()
    else:
        res = run_slam(rec, cfg)
        weak = [(w.first_scan, w.last_scan) for w in res.weak_stretches]
        t0 = time.perf_counter()
        prof.enable()
        if args.stage == "loops":
            find_loops(rec, res.nodes, weak, cfg)
        elif args.stage == "cloud":
            build_cloud(rec, res.timestamps, res.poses, cfg.cloud)
        else:
            edges = [GraphEdge(e.node_from, e.node_to, e.delta, e.information) for e in res.edges]
            reoptimise(rec.horizontal, res.nodes, edges, [], [], res.poses, cfg)
        prof.disable()
    wall = time.perf_counter() - t0
    stats = pstats.Stats(prof)
    rows = sorted(((v[2], k) for k, v in stats.stats.items()), reverse=True)[: args.top]  # type: ignore[attr-defined]
    print(f"{args.stage} stage on {rec.name}: {wall:.1f} s")
    print(f"{'own s':>8} {'share':>6} {'calls':>8}  function")
    for own, (path, line, name) in rows:
        calls = stats.stats[(path, line, name)][1]  # type: ignore[attr-defined]
        where = path.split("slamdesk/")[-1] if "slamdesk/" in path else path.split("/")[-1]
        print(f"{own:8.2f} {100 * own / wall:5.1f}% {calls:8d}  {name} ({where}:{line})")


if __name__ == "__main__":
    main()
