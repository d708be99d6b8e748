"""Reading a stored recording's folder: once per stage (`load_recording_of`), or through a
small cache for the readers that ask again and again (`cached_recording`)."""

from __future__ import annotations

import threading

from ..recording.folder import read_cloud_source, read_recording_folder, read_scan_windows
from . import models as m
from . import repo


def load_recording_of(store, recording_id: int, vertical_scans: bool = True, held_scans=None):
    return read_recording_folder(_folder(store, recording_id), vertical_scans, held_scans)


def load_scan_windows_of(store, recording_id: int):
    """The recording's horizontal scans, read a window at a time (recording.folder.read_scan_windows)."""
    return read_scan_windows(_folder(store, recording_id))


def _folder(store, recording_id: int):
    with store.session() as s:
        return store.local(repo.get_or_404(s, m.Recording, recording_id).folder)


def load_cloud_source_of(store, recording_id: int):
    """What the cloud stage reads of the recording (recording.folder.read_cloud_source)."""
    return read_cloud_source(_folder(store, recording_id))


_recordings: dict[tuple[str, float], object] = {}
_recordings_lock = threading.Lock()


def cached_recording(store, recording_id: int):
    """A recording read once and kept (the last two), for the readers that ask again and again:
    the review endpoints (once per image or overlay) and the viewer. Reading a large recording
    folder takes seconds. Keyed by the folder and its recording.json's mtime, so a re-imported
    folder is read again. The stages read their own (`load_recording_of`)."""
    with store.session() as s:
        folder = store.local(repo.get_or_404(s, m.Recording, recording_id).folder)
    meta = folder / "recording.json"
    key = (str(folder), meta.stat().st_mtime if meta.exists() else 0.0)
    with _recordings_lock:  # requests run in a thread pool: one reads, the others wait for it
        rec = _recordings.get(key)
        if rec is None:
            rec = read_recording_folder(folder)
            while len(_recordings) >= 2:
                _recordings.pop(next(iter(_recordings)))
            _recordings[key] = rec
    return rec
