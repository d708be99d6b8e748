"""Where the workers on other machines find the files. With SLAMDESK_OBJECTS set to an fsspec
URL (file:///mnt/slamdesk for a shared folder; s3://bucket/prefix for S3 or an S3-compatible
server, through s3fs, with the credentials and endpoint given the AWS way: AWS_ACCESS_KEY_ID,
AWS_SECRET_ACCESS_KEY, AWS_ENDPOINT_URL or ~/.aws) each machine's data folder is its own cache: a
file or folder written on one (an import's input, a recording folder, a cloud) is published
there, and fetched on another when it is first read. Without it, every process reads the one
data folder."""

from __future__ import annotations

import os
import shutil
import uuid
from pathlib import Path

import fsspec

# written after the last byte of a publication: a reader never fetches half of one
WHOLE = ".whole"


class Objects:
    def __init__(self, url: str):
        self.url = url
        # no cached listings: another machine publishes and removes files while this one runs
        self.fs, self.root = fsspec.core.url_to_fs(url, use_listings_cache=False)
        self.root = self.root.rstrip("/")

    def _remote(self, rel: str) -> str:
        if rel.startswith("/") or ".." in Path(rel).parts:
            raise ValueError(f"{rel!r} is not a path inside the data folder")
        return f"{self.root}/{rel}"

    def publish(self, local: Path, rel: str) -> None:
        """Copy a file or a folder (its files, recursively) to the object store under `rel`."""
        remote = self._remote(rel)
        files = [local] if local.is_file() else sorted(p for p in local.rglob("*") if p.is_file())
        for f in files:
            target = remote if f == local else f"{remote}/{f.relative_to(local).as_posix()}"
            self.fs.makedirs(target.rsplit("/", 1)[0], exist_ok=True)
            self.fs.put_file(str(f), target)
        with self.fs.open(remote + WHOLE, "wb") as marker:
            marker.write(b"folder" if local.is_dir() else b"file")

    def fetch(self, rel: str, local: Path) -> bool:
        """Copy `rel` from the object store to `local` (which must not exist); False if it was
        never published whole. Written beside it first and renamed: another request of the
        same process may be reading at once."""
        remote = self._remote(rel)
        if not self.fs.exists(remote + WHOLE):
            return False
        kind = self.fs.cat_file(remote + WHOLE)
        part = local.with_name(f"{local.name}.part-{uuid.uuid4().hex[:8]}")
        local.parent.mkdir(parents=True, exist_ok=True)
        try:
            if kind == b"folder":
                part.mkdir()
                for path in self.fs.find(remote):
                    sub = path[len(remote) + 1:]
                    (part / sub).parent.mkdir(parents=True, exist_ok=True)
                    self.fs.get_file(path, str(part / sub))
            else:
                self.fs.get_file(remote, str(part))
            try:
                os.rename(part, local)
            except OSError:  # fetched meanwhile by another thread: keep theirs
                pass
        finally:
            shutil.rmtree(part, ignore_errors=True) if part.is_dir() else part.unlink(missing_ok=True)
        return True


    def remove(self, rel: str) -> None:
        """Take `rel` out of the object store: its marker first, so no machine starts fetching a
        publication that is going."""
        remote = self._remote(rel)
        for path in (remote + WHOLE, remote):
            if self.fs.exists(path):
                self.fs.rm(path, recursive=True)


def objects_from_env() -> Objects | None:
    url = os.environ.get("SLAMDESK_OBJECTS")
    return Objects(url) if url else None
