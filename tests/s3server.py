"""An S3-compatible server on loopback for the object store's tests and bench/cluster_load.py:
SeaweedFS (a real object store, `weed server` with its S3 gateway and an access key) where
scripts/seaweedfs.sh has built it or SLAMDESK_WEED names a `weed`; moto's S3 server (a test double
that speaks S3's HTTP protocol, from the test dependencies) otherwise. `kind` says which ran."""

from __future__ import annotations

import os
import secrets
import shutil
import socket
import subprocess
import sys
import tempfile
import time
from contextlib import contextmanager
from pathlib import Path
from typing import Iterator

ROOT = Path(__file__).resolve().parents[1]
BUCKET = "slamdesk"


def weed_binary() -> Path | None:
    for candidate in (os.environ.get("SLAMDESK_WEED"), ROOT / ".cache" / "seaweedfs" / "weed", shutil.which("weed")):
        if candidate and Path(candidate).is_file():
            return Path(candidate)
    return None


def _free(port: int) -> bool:
    with socket.socket() as s:
        try:
            s.bind(("127.0.0.1", port))
            return True
        except OSError:
            return False


def _ports(n: int) -> list[int]:
    """n ports free on loopback, each with port + 10000 free too (SeaweedFS's gRPC beside each)."""
    rng = secrets.SystemRandom()
    out: list[int] = []
    while len(out) < n:
        p = rng.randrange(20000, 30000)
        if p not in out and _free(p) and _free(p + 10000):
            out.append(p)
    return out


class S3:
    def __init__(self, kind: str, endpoint: str, key: str, secret: str):
        self.kind, self.endpoint, self.key, self.secret = kind, endpoint, key, secret

    def env(self, prefix: str) -> dict[str, str]:
        """The environment a slamdesk process needs to keep its files under s3://slamdesk/prefix."""
        return {"SLAMDESK_OBJECTS": f"s3://{BUCKET}/{prefix}", "AWS_ENDPOINT_URL": self.endpoint,
                "AWS_ACCESS_KEY_ID": self.key, "AWS_SECRET_ACCESS_KEY": self.secret, "AWS_DEFAULT_REGION": "us-east-1",
                "NO_PROXY": "127.0.0.1", "no_proxy": "127.0.0.1"}

    def filesystem(self):
        import s3fs

        return s3fs.S3FileSystem(key=self.key, secret=self.secret, endpoint_url=self.endpoint,
                                 skip_instance_cache=True, use_listings_cache=False)


def _wait(proc: subprocess.Popen, s3: S3, log: Path) -> None:
    deadline = time.time() + 60
    while True:
        try:
            fs = s3.filesystem()
            if not fs.exists(BUCKET):
                fs.mkdir(BUCKET)
            # SeaweedFS makes its first volume on the first write (8 s here): before the clock of any test
            fs.pipe_file(f"{BUCKET}/.ready", b"1")
            return
        except Exception:
            if proc.poll() is not None or time.time() > deadline:
                proc.kill()
                raise RuntimeError(f"the S3 server ({s3.kind}) did not start: {log.read_text()[-3000:]}")
            time.sleep(0.5)


@contextmanager
def s3_server() -> Iterator[S3]:
    root = Path(tempfile.mkdtemp(prefix="slamdesk-s3-"))
    key, secret = "slamdesk", secrets.token_hex(16)
    weed = weed_binary()
    log = root / "server.log"
    if weed is not None:
        master, volume, filer, s3port = _ports(4)
        (root / "data").mkdir()
        (root / "s3.json").write_text(
            '{"identities": [{"name": "slamdesk", "credentials": [{"accessKey": "%s", "secretKey": "%s"}], '
            '"actions": ["Admin", "Read", "Write", "List", "Tagging"]}]}' % (key, secret))
        cmd = [str(weed), "server", f"-dir={root / 'data'}", "-ip=127.0.0.1", "-ip.bind=127.0.0.1",
               f"-master.port={master}", f"-volume.port={volume}", "-filer", f"-filer.port={filer}", "-s3",
               f"-s3.port={s3port}", f"-s3.config={root / 's3.json'}", "-master.volumeSizeLimitMB=64", "-volume.max=8"]
        kind = "seaweedfs"
    else:
        (s3port,) = _ports(1)
        cmd = [sys.executable, "-m", "moto.server", "-H", "127.0.0.1", "-p", str(s3port)]
        kind = "moto"
    proc = subprocess.Popen(cmd, stdout=open(log, "w"), stderr=subprocess.STDOUT, cwd=root)
    s3 = S3(kind, f"http://127.0.0.1:{s3port}", key, secret)
    try:
        _wait(proc, s3, log)
        yield s3
    finally:
        proc.terminate()  # its data is thrown away: no need to wait for a clean stop
        try:
            proc.wait(3)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait()
        shutil.rmtree(root, ignore_errors=True)
