"""Re-optimising a large pose graph: 10,000 nodes on a grid-like walk, 500 loop edges (10% of
them wrong, behind the Cauchy kernel), the way a re-optimisation after a review runs.

    .venv/bin/python bench/graph_benchmark.py"""

from __future__ import annotations

import math
import platform
import time

import numpy as np

from slamdesk.config import PipelineConfig
from slamdesk.graph import GraphEdge, GraphOptions, optimise
from slamdesk import se2


def main(n: int = 10_000, loops: int = 500, wrong: float = 0.1, seed: int = 0) -> None:
    rng = np.random.default_rng(seed)
    # a walk of 0.25 m steps around a 10 x 10 m block, lap after lap (160 nodes a lap)
    lap = 160
    truth = [np.zeros(3)]
    for k in range(1, n):
        turn = math.pi / 2 if k % (lap // 4) == 0 else 0.0
        truth.append(se2.compose(truth[-1], np.array([0.25, 0.0, turn])))
    truth = np.array(truth)
    info_odo = np.diag([1 / 0.02 ** 2, 1 / 0.02 ** 2, 1 / math.radians(0.5) ** 2])
    edges, est = [], [truth[0]]
    for i in range(n - 1):
        d = se2.between(truth[i], truth[i + 1])
        noisy = d + rng.normal(0, [0.01, 0.01, math.radians(0.2)])
        edges.append(GraphEdge(i, i + 1, noisy, info_odo))
        est.append(se2.compose(est[-1], noisy))
    initial = {i: p for i, p in enumerate(est)}
    # loops: the same place on two laps
    info_loop = np.diag([1 / 0.03 ** 2, 1 / 0.03 ** 2, 1 / math.radians(1.0) ** 2])
    made = 0
    while made < loops:
        a = int(rng.integers(0, n - lap))
        b = a + lap * int(rng.integers(1, (n - 1 - a) // lap + 1))
        d = se2.between(truth[a], truth[b])
        if rng.random() < wrong:
            d = d + np.array([rng.uniform(-3, 3), rng.uniform(-3, 3), rng.uniform(-0.5, 0.5)])
        edges.append(GraphEdge(a, b, d + rng.normal(0, [0.01, 0.01, 0.005]), info_loop, "loop", ref=made))
        made += 1
    print(f"machine: {platform.machine()}, {platform.platform()}, python {platform.python_version()}")
    graduated = PipelineConfig().graph.graduated_from
    # the first optimisation of a recording is graduated (the kernel widened, then narrowed);
    # the plain kernel from dead reckoning is the comparison
    for label, opts in ((f"graduated Cauchy (from {graduated}x)", GraphOptions(robust_kernel="cauchy",
                                                                                graduated_from=graduated)),
                        ("plain Cauchy", GraphOptions(robust_kernel="cauchy"))):
        t0 = time.perf_counter()
        res = optimise(initial, edges, opts=opts)
        wall = time.perf_counter() - t0
        est = np.stack([res.poses[i] for i in range(n)])
        err = np.hypot(*(est[:, :2] - truth[:, :2]).T)
        down = sum(r.weight < 0.1 for r in res.residuals if r.kind == "loop")
        print(f"pose graph: {n} nodes, {n - 1} odometry + {loops} loop edges ({int(wrong * 100)}% wrong), from dead "
              f"reckoning, {label}: optimised in {wall:.3f} s ({res.iterations} LM iterations, GTSAM); node error "
              f"vs truth mean {err.mean():.3f} m, max {err.max():.3f} m; {down} loop edges down-weighted below 0.1")
    res = optimise(initial, edges, opts=GraphOptions(robust_kernel="cauchy", graduated_from=graduated))
    # the interactive case: a reviewer rejects the five worst loops, re-optimise from where the
    # graph is now
    worst = sorted((r for r in res.residuals if r.kind == "loop"), key=lambda r: r.weight)[:5]
    drop = {r.index for r in worst}
    kept = [e for k, e in enumerate(edges) if k not in drop]
    t0 = time.perf_counter()
    # a re-optimisation starts at the last optimum: no graduation (as the optimise stage does)
    cfg = PipelineConfig().graph
    res2 = optimise(res.poses, kept, opts=GraphOptions(robust_kernel="cauchy",
                                                       relative_tolerance=cfg.reoptimise_tolerance))
    wall2 = time.perf_counter() - t0
    strict = optimise(res.poses, kept, opts=GraphOptions(robust_kernel="cauchy",
                                                         relative_tolerance=cfg.relative_tolerance))
    moved = max(float(np.hypot(*(res2.poses[i][:2] - strict.poses[i][:2]))) for i in range(n))
    print(f"re-optimisation after a review (5 loops rejected), from the current estimate: {wall2:.3f} s "
          f"({res2.iterations} LM iterations, relative tolerance {cfg.reoptimise_tolerance:g}); with the first "
          f"optimisation's {cfg.relative_tolerance:g}: {strict.seconds:.3f} s ({strict.iterations} iterations), "
          f"the poses at most {1000 * moved:.2f} mm apart")


if __name__ == "__main__":
    main()
