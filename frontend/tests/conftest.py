"""Browser tests: Playwright (Python) driving Debian's chromium against a real `slamdesk serve`."""

from __future__ import annotations

import os
import socket
import subprocess
import sys
import time
import urllib.request
from pathlib import Path

import pytest
from playwright.sync_api import expect

# CI's machine is a shared 2-core one: a state the page reaches in 0.2 s here can take seconds there
expect.set_options(timeout=15_000)

ROOT = Path(__file__).resolve().parents[2]
CHROMIUM = os.environ.get("SLAMDESK_CHROMIUM", "/usr/bin/chromium")
# Flags for a closed network and a root user (see ../.library env notes): no background traffic.
CHROMIUM_ARGS = ["--headless=new", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
                 "--disable-background-networking", "--disable-component-update", "--disable-sync"]


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _serve(tmp_path, data: Path, viewer: bool = False):
    if not (ROOT / "backend" / "slamdesk" / "static" / "index.html").is_file():
        pytest.fail("the dashboard is not built: run `npm ci && npm run build` first")
    port = _free_port()
    log = open(tmp_path / "server.log", "w")
    extra = ["--viewer-port", str(_free_port()), "--viewer-points", "50000"] if viewer else ["--no-viewer"]
    # the map so far drawn often, so that a short test recording shows it while its slam stage runs
    proc = subprocess.Popen([sys.executable, "-m", "slamdesk.cli", "serve", "--data", str(data), "--port", str(port),
                             *extra], stdout=log, stderr=subprocess.STDOUT, cwd=ROOT,
                            env={**os.environ, "SLAMDESK_PREVIEW_S": "0.3"})
    url = f"http://127.0.0.1:{port}"
    deadline = time.time() + 30
    while time.time() < deadline:
        try:
            urllib.request.urlopen(url + "/api/health", timeout=1)
            break
        except OSError:
            if proc.poll() is not None:
                raise RuntimeError((tmp_path / "server.log").read_text())
            time.sleep(0.2)
    return proc, log, url


@pytest.fixture
def server(tmp_path, request):
    data = tmp_path / "data"
    data.mkdir()
    yield from _serving(tmp_path, data, request)


@pytest.fixture
def office_server(tmp_path, office_data, request):
    """A server on a copy of the processed office loop."""
    yield from _serving(tmp_path, office_data, request)


@pytest.fixture
def office_server_with_users(tmp_path, office_data, request):
    """A server on a copy of the processed office loop with two users: rita (reviewer) and vic
    (viewer), both with the password "a long password"."""
    for name, role in (("rita", "reviewer"), ("vic", "viewer")):
        r = subprocess.run([sys.executable, "-m", "slamdesk.cli", "users", "add", name, "--role", role, "--data",
                            str(office_data), "--password-stdin"], input="a long password\n", capture_output=True,
                           text=True, cwd=ROOT)
        assert r.returncode == 0, r.stderr
    yield from _serving(tmp_path, office_data, request)


@pytest.fixture
def office_viewer_server(tmp_path, office_data, request):
    """A server with the 3D viewer on a copy of the processed office loop."""
    yield from _serving(tmp_path, office_data, request, viewer=True)


@pytest.hookimpl(wrapper=True, tryfirst=True)
def pytest_runtest_makereport(item, call):
    report = yield
    setattr(item, f"report_{report.when}", report)
    return report


def _serving(tmp_path, data: Path, request, viewer: bool = False):
    proc, log, url = _serve(tmp_path, data, viewer)
    yield {"url": url, "data": data}
    proc.terminate()
    proc.wait(10)
    log.close()
    failed = getattr(request.node, "report_call", None)
    if failed is not None and failed.failed:  # what the server did, for a failure on a machine we cannot see
        print("--- the server's log, last 80 lines ---")
        print("\n".join((tmp_path / "server.log").read_text().splitlines()[-80:]))


@pytest.fixture
def page():
    from playwright.sync_api import sync_playwright

    if not Path(CHROMIUM).exists():
        pytest.fail(f"{CHROMIUM} is missing: install Debian's chromium (apt-get install chromium)")
    with sync_playwright() as p:
        browser = p.chromium.launch(executable_path=CHROMIUM, args=CHROMIUM_ARGS)
        pg = browser.new_page()
        yield pg
        browser.close()


@pytest.fixture
def intel_head_in(server):
    import bz2

    src = ROOT.parent / "shared" / "data" / "radish" / "intel.clf.bz2"
    dst = server["data"] / "incoming" / "intel-head.clf"
    dst.parent.mkdir(exist_ok=True)
    with bz2.open(src, "rt") as f:
        dst.write_text("".join(line for _, line in zip(range(1000), f)))
    return dst


@pytest.fixture
def viewer_server(tmp_path, request):
    """An empty data folder served with the 3D viewer."""
    data = tmp_path / "data"
    data.mkdir()
    yield from _serving(tmp_path, data, request, viewer=True)
