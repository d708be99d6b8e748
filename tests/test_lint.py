"""The tree stays clean under ruff (pyproject.toml [tool.ruff]): no unused import or name, no
undefined one, no syntax error, in the package, the tests and the benchmarks; and the backend's
annotations hold under mypy ([tool.mypy]: a None not handled, an argument of the wrong type)."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def test_ruff_finds_nothing():
    got = subprocess.run([sys.executable, "-m", "ruff", "check", "--no-cache", "backend", "tests", "bench",
                          "frontend/tests", "scripts", "conftest.py"], cwd=ROOT, capture_output=True, text=True)
    assert got.returncode == 0, got.stdout + got.stderr


def test_mypy_finds_nothing_in_the_backend():
    got = subprocess.run([sys.executable, "-m", "mypy", "--no-incremental"], cwd=ROOT, capture_output=True, text=True)
    assert got.returncode == 0, got.stdout + got.stderr
