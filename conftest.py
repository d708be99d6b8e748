"""Fixtures shared by the Python tests (tests/) and the browser tests (frontend/tests/): the
simulated office loop, and `slamdesk map` on it, made once per test run."""

from __future__ import annotations

import fcntl
import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent

# pyproject's addopts run the tests in two pytest-xdist workers, one per core on CI. Each keeps numba
# (and the `slamdesk` processes it starts) to one thread: OpenMP's waiting threads spin, and two
# workers' spinning threads on two cores made the parallel SLAM tests several times slower than one
# thread each. The test of the parallel climb runs itself again with two threads.
if os.environ.get("PYTEST_XDIST_WORKER"):
    os.environ.setdefault("NUMBA_NUM_THREADS", "1")


def _made_once(tmp_path_factory, name: str, *command: str) -> Path:
    """`slamdesk COMMAND... --out OUT`, run once for the whole test run. Under pytest-xdist each
    worker is its own session, so the folder lives in the run's temporary root that the workers
    share: the first worker to ask makes it under a lock, the others wait for it and read it."""
    root = tmp_path_factory.getbasetemp()
    if os.environ.get("PYTEST_XDIST_WORKER"):
        root = root.parent
    out = root / name
    with open(root / f"{name}.lock", "w") as lock:
        fcntl.flock(lock, fcntl.LOCK_EX)
        if not out.is_dir():
            part = root / f"{name}.part"
            shutil.rmtree(part, ignore_errors=True)
            r = subprocess.run([sys.executable, "-m", "slamdesk.cli", *command, "--out", str(part)],
                               capture_output=True, text=True, cwd=ROOT)
            assert r.returncode == 0, r.stderr
            part.rename(out)  # whole or not at all: a failed run leaves nothing a waiting worker would read
    return out


@pytest.fixture(scope="session")
def office(tmp_path_factory) -> Path:
    """The built-in office-loop world simulated (seed 1): a recording folder with ground truth."""
    return _made_once(tmp_path_factory, "office", "simulate", "builtin:office-loop", "--seed", "1")


@pytest.fixture(scope="session")
def office_map(office, tmp_path_factory) -> Path:
    """`slamdesk map` on the simulated office loop: the products and the project database."""
    return _made_once(tmp_path_factory, "office-map", "map", str(office))


@pytest.fixture
def office_data(office_map, tmp_path) -> Path:
    """A data folder holding a copy of the processed office loop's database; the recording
    folder is shared with the original (read-only), the cloud files are hard links."""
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
