"""Fixtures shared by the Python tests (tests/) and the browser tests (frontend/tests/): the
simulated office loop, and `slamdesk map` on it, made once per session."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent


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


@pytest.fixture
def office_data(office_map, tmp_path) -> Path:
    """A data folder holding a copy of the processed office loop's database; the recording
    folder is shared with the original (read-only), the cloud files are hard links."""
    import shutil

    data = tmp_path / "data"
    data.mkdir()
    shutil.copy(office_map / "project.sqlite", data / "project.sqlite")
    (data / "recordings").symlink_to(office_map / "recordings", target_is_directory=True)
    # the cloud files hard-linked, not the folder shared: a re-optimisation here replaces its cloud
    # and deletes the old file, which must not take the original's away
    (data / "clouds").mkdir()
    for f in (office_map / "clouds").iterdir():
        os.link(f, data / "clouds" / f.name)
    return data
