"""A private PostgreSQL server for the tests and benchmarks that need a real one: its own cluster
in a temporary folder, on a loopback port with a password, stopped and removed at the end. The
server comes from Debian's postgresql package (scripts/setup.sh installs it)."""

from __future__ import annotations

import os
import secrets
import shutil
import socket
import subprocess
import tempfile
import uuid
from contextlib import contextmanager
from pathlib import Path
from typing import Iterator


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
