"""Compile slamdesk's numba kernels into their on-disk cache (each package's __pycache__), so that
the first job, the demo and the tests start at speed instead of each process compiling the same
kernels for about a minute. It runs the real pipeline on a few seconds of data, because a kernel is
compiled for the argument types that the pipeline passes it: the simulator (ray casting), a
survey with both LiDARs and a panorama (LiDAR odometry, the filter, the refinement, the cloud), and
the searches that only a failed match or a loop candidate reaches.

    .venv/bin/python scripts/compile_kernels.py    (scripts/setup.sh runs it)
"""

from __future__ import annotations

import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def _slamdesk(*args: str) -> subprocess.Popen:
    return subprocess.Popen([sys.executable, "-m", "slamdesk.cli", *args], stdout=subprocess.DEVNULL,
                            stderr=subprocess.PIPE, text=True, cwd=ROOT)


def _wait(p: subprocess.Popen) -> None:
    _, err = p.communicate()
    if p.returncode != 0:
        sys.exit(f"compile_kernels: {' '.join(p.args[2:])} failed:\n{err[-3000:]}")


def _window_searches() -> None:
    """The searches that only a failed match or a loop candidate reaches, called as the pipeline
    calls them, on a scan of a 6 x 4 m room."""
    import math

    import numpy as np

    from slamdesk.slam import kernels
    from slamdesk.slam.matcher import ScanMatcher

    angles = np.linspace(-math.pi, math.pi, 360, endpoint=False)
    # the distance from the room's centre to its walls along each beam
    ranges = np.minimum(3.0 / np.maximum(np.abs(np.cos(angles)), 1e-9),
                        2.0 / np.maximum(np.abs(np.sin(angles)), 1e-9)).astype(np.float32)
    sm = ScanMatcher(angles, np.zeros(3), 30.0)
    sm.add_scan(np.zeros(3), ranges)
    sm.match(ranges, np.array([0.1, 0.0, 0.0]), window_xy=0.3, window_theta_deg=5.0)  # field_search
    pf = sm._pf
    kernels.correlative_search(pf.tile_map(pf.maps.TAB[0]), 0.1, 0.0, 0.0, pf.beam_set(pf.matchable(ranges[pf.match_idx])),
                               pf.likelihood(3), 0.3, 3 * pf.res, math.radians(5.0), math.radians(1.0))
    sm.clear()


def main() -> int:
    t0 = time.time()
    with tempfile.TemporaryDirectory(prefix="slamdesk-compile-") as tmp:
        rec = Path(tmp) / "office-head"
        # the simulator's kernels on one core while the matcher's compile on the other
        simulating = _slamdesk("simulate", "builtin:office-loop", "--seed", "1", "--duration", "3", "--out", str(rec))
        _window_searches()
        _wait(simulating)
        _wait(_slamdesk("map", str(rec), "--out", str(Path(tmp) / "office-map")))
    print(f"compile_kernels: the kernels are compiled and cached ({time.time() - t0:.0f} s)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
