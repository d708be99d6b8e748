"""The tree stays clean under ruff (pyproject.toml [tool.ruff]): no unused import or name, no
undefined one, no syntax error, in the package, the tests and the benchmarks."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def test_ruff_finds_nothing():
    got = subprocess.run([sys.executable, "-m", "ruff", "check", "--no-cache", "backend", "tests", "bench",
                          "frontend/tests", "scripts", "conftest.py"], cwd=ROOT, capture_output=True, text=True)
    assert got.returncode == 0, got.stdout + got.stderr
