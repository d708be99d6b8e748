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


def _shared_root(tmp_path_factory) -> Path:
    """The run's temporary root: under pytest-xdist each worker is its own session with its own
    folder in it, and this root is the one they share (the controller's own folder)."""
    root = tmp_path_factory.getbasetemp()
    return root.parent if os.environ.get("PYTEST_XDIST_WORKER") else root


def _made_once(root: Path, name: str, *command: str) -> Path:
    """`slamdesk COMMAND... --out ROOT/NAME`, run once for the whole test run: whoever asks first
    (a worker, or the controller's head start below) makes it under a lock, the others wait for
    it and read it."""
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


def _office(root: Path) -> Path:
    return _made_once(root, "office", "simulate", "builtin:office-loop", "--seed", "1")


def _office_map(root: Path) -> Path:
    return _made_once(root, "office-map", "map", str(_office(root)))


# The test files that take longest, longest first (seconds of one worker, 2026-12-22, 2 cores;
# the rest follow in their usual order). pytest-xdist hands each worker the next file when it
# runs out, so the long ones started first leave no worker idle at the end waiting for one
# that started late (the end-to-end browser test, collected last, ran alone for its last 90 s).
# `--no-loadscope-reorder` in pyproject keeps xdist from putting the files with most tests first.
SLOWEST_FIRST = (
    "tests/test_slam.py",  # 175 s
    "frontend/tests/test_browser_end_to_end.py",  # 90 s, its own office-loop pipeline in the server
    "tests/test_postgres.py",  # 84 s
    "tests/test_security.py",  # 86 s, 55 of them waiting for the office loop's map: after postgres, it is made by then
    "frontend/tests/test_review.py",  # 58 s
    "tests/test_lint.py",  # 31 s
    "tests/test_jobs.py",  # 31 s
    "frontend/tests/test_browser_viewer.py",  # 25 s
    "tests/test_cli.py",  # 25 s
    "tests/test_calibration.py",  # 23 s
    "frontend/tests/test_sign_in.py",  # 21 s
    "frontend/tests/test_dashboard.py",  # 20 s
    "tests/test_viewer.py",  # 20 s
)


def pytest_collection_modifyitems(config, items):
    """The files of SLOWEST_FIRST first, in its order; each file's tests in their own order."""
    rank = {f: i for i, f in enumerate(SLOWEST_FIRST)}
    items.sort(key=lambda item: rank.get(item.nodeid.split("::")[0], len(rank)))


_head_start: subprocess.Popen | None = None


def pytest_sessionstart(session):
    """For the whole suite, the xdist controller starts making the office loop's map at once, in
    the background: else one worker makes it when a test first needs it while the other waits."""
    global _head_start
    if os.environ.get("PYTEST_XDIST_WORKER") or not getattr(session.config.option, "numprocesses", None) \
            or session.config.args_source != pytest.Config.ArgsSource.TESTPATHS:
        return
    root = session.config._tmp_path_factory.getbasetemp()
    _head_start = subprocess.Popen([sys.executable, __file__, str(root)], cwd=ROOT, stdout=subprocess.DEVNULL,
                                   stderr=subprocess.DEVNULL, env={**os.environ, "NUMBA_NUM_THREADS": "1"})


def pytest_sessionfinish(session):
    if _head_start is not None and _head_start.poll() is None:
        _head_start.kill()


@pytest.fixture(scope="session")
def office(tmp_path_factory) -> Path:
    """The built-in office-loop world simulated (seed 1): a recording folder with ground truth."""
    return _office(_shared_root(tmp_path_factory))


@pytest.fixture(scope="session")
def office_map(office, tmp_path_factory) -> Path:
    """`slamdesk map` on the simulated office loop: the products and the project database."""
    return _office_map(_shared_root(tmp_path_factory))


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


if __name__ == "__main__":  # the controller's head start: python conftest.py ROOT
    _office_map(Path(sys.argv[1]))
