"""Paths that come from data (an index.csv row, a camera's name, a bag's file list): each stays
inside its folder or is refused with an InputError naming the file and line that gave it.

A data file is not trusted: a recording folder whose index.csv names `/etc/passwd` or
`../../project.sqlite` must not make the server read (and later serve) that file."""

from __future__ import annotations

import re
from pathlib import Path

from ..errors import InputError

# one path component a recording may name (a camera, a recording): letters, digits, . _ -
SAFE_NAME = re.compile(r"^[A-Za-z0-9][A-Za-z0-9._-]{0,99}$")


def inside(folder: Path, rel: str, source: Path, line: int | None = None, field: str | None = None) -> Path:
    """`folder / rel`, refused unless `rel` is relative and it stays inside `folder` once
    symbolic links are followed."""
    if not isinstance(rel, str) or not rel or "\x00" in rel:
        raise InputError(source, f"path {rel!r} is empty or not text", line=line, field=field)
    if Path(rel).is_absolute() or rel.startswith(("/", "\\")) or re.match(r"^[A-Za-z]:", rel):
        raise InputError(source, f"path {rel!r} is absolute; expected a path inside {folder.name}/",
                         line=line, field=field)
    root = folder.resolve()
    target = (folder / rel).resolve()
    if not target.is_relative_to(root):
        raise InputError(source, f"path {rel!r} leads outside {folder.name}/", line=line, field=field)
    return target


def safe_name(name, source: Path, field: str, line: int | None = None) -> str:
    """A name that becomes one path component: refused unless it is plain (no / \\ .. or
    leading dot)."""
    if not isinstance(name, str) or not SAFE_NAME.match(name) or ".." in name:
        raise InputError(source, f"{field} {name!r} is not a usable name: expected 1-100 letters, digits, "
                                 "'.', '_' or '-', not starting with '.' and without '..'", line=line, field=field)
    return name


def slug(text: str, fallback: str = "recording") -> str:
    """`text` made into a safe path component (for names the program picks itself)."""
    s = re.sub(r"[^A-Za-z0-9._-]+", "_", str(text)).strip("._-")[:80]
    s = s.replace("..", "_")
    return s or fallback
