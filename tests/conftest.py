from __future__ import annotations

import bz2
from pathlib import Path

import pytest

from datapaths import INTEL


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
