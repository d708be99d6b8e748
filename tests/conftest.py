from __future__ import annotations

import bz2
import subprocess
import sys
from pathlib import Path

import pytest

from datapaths import INTEL, ROOT


@pytest.fixture(scope="session")
def intel_lines() -> list[str]:
    with bz2.open(INTEL, "rt") as f:
        return f.readlines()


@pytest.fixture
def intel_head(tmp_path, intel_lines) -> Path:
    """The first ~1,000 lines of the Intel log (about 330 scans with odometry), as a plain file."""
    p = tmp_path / "intel-head.clf"
    p.write_text("".join(intel_lines[:1000]))
    return p


@pytest.fixture(scope="session")
def office(tmp_path_factory) -> Path:
    """The built-in office-loop world simulated (seed 1): a recording folder with ground truth."""
    out = tmp_path_factory.mktemp("sim") / "office"
    r = subprocess.run([sys.executable, "-m", "slamdesk.cli", "simulate", "builtin:office-loop", "--out", str(out),
                        "--seed", "1"], capture_output=True, text=True, cwd=ROOT)
    assert r.returncode == 0, r.stderr
    return out


@pytest.fixture(scope="session")
def office_map(office, tmp_path_factory) -> Path:
    """`slamdesk map` on the simulated office loop: the products and the project database."""
    out = tmp_path_factory.mktemp("sim") / "office-map"
    r = subprocess.run([sys.executable, "-m", "slamdesk.cli", "map", str(office), "--out", str(out)],
                       capture_output=True, text=True, cwd=ROOT)
    assert r.returncode == 0, r.stderr
    return out
