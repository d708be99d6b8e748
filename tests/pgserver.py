"""A private PostgreSQL server for the tests and benchmarks that need a real one: its own cluster
in a temporary folder, on a loopback port with a password, stopped and removed at the end. The
server comes from Debian's postgresql package (scripts/setup.sh installs it). Also the cluster's
slamdesk processes on it (`serve`, `worker --cluster`), as the tests and bench/cluster_load.py
start them."""

from __future__ import annotations

import os
import secrets
import shutil
import socket
import subprocess
import sys
import tempfile
import time
import urllib.request
import uuid
from contextlib import contextmanager
from pathlib import Path
from typing import Iterator

ROOT = Path(__file__).resolve().parents[1]


def server_bin() -> Path | None:
    """The newest PostgreSQL server's programs (initdb, pg_ctl) on this machine."""
    found = sorted(Path("/usr/lib/postgresql").glob("*/bin/initdb"), key=lambda p: int(p.parts[-3]))
    if found:
        return found[-1].parent
    initdb = shutil.which("initdb")
    return Path(initdb).parent if initdb else None


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


class Server:
    def __init__(self, port: int, password: str):
        self.port, self.password = port, password

    def url(self, database: str = "postgres") -> str:
        return f"postgresql+psycopg://slamdesk:{self.password}@127.0.0.1:{self.port}/{database}"

    def new_database(self) -> str:
        """A new, empty database on the server; its SQLAlchemy URL."""
        import psycopg

        name = f"t_{uuid.uuid4().hex[:12]}"
        with psycopg.connect(self.url().replace("+psycopg", ""), autocommit=True) as c:
            c.execute(f'CREATE DATABASE "{name}"')
        return self.url(name)


@contextmanager
def postgres_server() -> Iterator[Server]:
    bin_dir = server_bin()
    if bin_dir is None:
        raise RuntimeError("PostgreSQL's server is not installed: install Debian's postgresql package "
                           "(bash scripts/setup.sh does)")
    # initdb refuses to run as root: as root, the cluster belongs to the postgres user, and lives
    # outside pytest's folders (private to root)
    as_root = os.geteuid() == 0
    prefix = ["runuser", "-u", "postgres", "--"] if as_root else []
    root = Path(tempfile.mkdtemp(prefix="slamdesk-pg-"))
    password = secrets.token_hex(16)
    (root / "pw").write_text(password)
    if as_root:
        shutil.chown(root, "postgres")
        shutil.chown(root / "pw", "postgres")

    def run(*cmd: str) -> None:
        r = subprocess.run([*prefix, *cmd], capture_output=True, text=True)
        if r.returncode != 0:
            raise RuntimeError(f"{Path(cmd[0]).name} failed: {r.stdout}{r.stderr}")

    port = _free_port()
    db = root / "db"
    try:
        run(str(bin_dir / "initdb"), "-D", str(db), "-U", "slamdesk", f"--pwfile={root / 'pw'}", "-E", "UTF8",
            "--auth-host=scram-sha-256", "--auth-local=scram-sha-256", "--no-sync")
        # a test server: no durability needed (fsync off), its socket in its own folder
        run(str(bin_dir / "pg_ctl"), "-D", str(db), "-w", "-t", "60", "-l", str(root / "log"), "-o",
            f"-p {port} -k {root} -c listen_addresses=127.0.0.1 -c fsync=off -c synchronous_commit=off "
            "-c full_page_writes=off -c max_connections=200", "start")
        yield Server(port, password)
    finally:
        if (db / "postmaster.pid").exists():
            subprocess.run([*prefix, str(bin_dir / "pg_ctl"), "-D", str(db), "-m", "immediate", "-w", "stop"],
                           capture_output=True)
        shutil.rmtree(root, ignore_errors=True)


def serve(data: Path, url: str, log: Path, mode: str = "--no-worker",
          env: dict | None = None) -> tuple[subprocess.Popen, str]:
    """`slamdesk serve` on the database at `url`, started and answering; (process, base URL)."""
    port = _free_port()
    proc = subprocess.Popen([sys.executable, "-m", "slamdesk.cli", "serve", "--data", str(data), "--port", str(port),
                             "--no-viewer", mode], stdout=open(log, "w"), stderr=subprocess.STDOUT, cwd=ROOT,
                            env={**os.environ, **(env or {}), "SLAMDESK_DATABASE_URL": url})
    base = f"http://127.0.0.1:{port}"
    deadline = time.time() + 60
    while True:
        try:
            urllib.request.urlopen(base + "/api/health", timeout=1)
            return proc, base
        except OSError:
            if proc.poll() is not None or time.time() > deadline:
                proc.kill()
                raise RuntimeError(log.read_text())
            time.sleep(0.2)


def cluster_worker(name: str, data: Path, log: Path, env: dict) -> subprocess.Popen:
    """`slamdesk worker --cluster` named `name` with its own data folder."""
    return subprocess.Popen([sys.executable, "-m", "slamdesk.cli", "worker", "--cluster", "--name", name,
                             "--data", str(data)], stdout=open(log, "w"), stderr=subprocess.STDOUT, cwd=ROOT,
                            env={**os.environ, **env})


def wait_alive(base: str, names, timeout: float = 120) -> None:
    """Until GET /api/workers lists every worker named as alive (started, heartbeat written)."""
    import httpx

    deadline = time.time() + timeout
    while {w["name"] for w in httpx.get(base + "/api/workers", headers={"X-Requested-With": "slamdesk"},
                                        timeout=30).json() if w["alive"]} < set(names):
        if time.time() > deadline:
            raise RuntimeError(f"workers {sorted(names)} not all alive after {timeout:.0f} s")
        time.sleep(0.3)


def stop(*procs: subprocess.Popen) -> None:
    """Ask each to stop, then kill what has not after 20 s."""
    for p in procs:
        p.terminate()
    for p in procs:
        try:
            p.wait(20)
        except subprocess.TimeoutExpired:
            p.kill()
            p.wait()
