"""The viewer following the store: what changed elsewhere (a job that finished, an edit made in
the dashboard) brought into the scene."""

from __future__ import annotations

import cv2
import numpy as np

from ..store import repo
from ..store import models as m
from .base import ViewerParts


class StoreFollower(ViewerParts):
    """A part of MapViewer (viewer/app.py)."""

    def _read_marks(self) -> tuple[int, int]:
        with self.store.session() as s:
            return repo.change_marks(s)

    def _latest_mapped(self, ids: list[int]) -> int:
        """The newest recording whose processing finished (the newest of all if none has)."""
        with self.store.session() as s:
            done = [j.recording_id for j in repo.jobs(s) if j.status == "done" and j.recording_id in ids]
        return done[0] if done else ids[-1]

    def _follow_store(self, period_s: float) -> None:
        while not self._stopped.wait(period_s):
            try:
                self.sync()
                self.follow_preview()
            except Exception as e:  # the next look may succeed; the operator sees why this one did not
                self.status.content = f"could not follow the store: {e}"

    def follow_preview(self) -> str | None:
        """The map a running slam stage has made so far, in a "Processing" folder, renewed as the
        job draws it (every few seconds); hidden when no job is mapping. Returns what it did."""
        with self.store.session() as s:
            row = repo.running_preview(s)
            got = None if row is None else (row.job_id, row.at, row.png, row.scans, row.total, row.phase)
        if got is None:
            if self._preview is not None and self._preview[0].visible:
                self._preview[0].visible = False
                return "no job is mapping: preview hidden"
            return None
        job_id, at, png, scans, total, phase = got
        if self._preview_at == (job_id, at):
            return None
        self._preview_at = (job_id, at)
        bgr = cv2.imdecode(np.frombuffer(png, np.uint8), cv2.IMREAD_COLOR)
        if bgr is None:
            return None
        rgb = np.ascontiguousarray(bgr[:, :, ::-1])
        caption = f"Job {job_id} is mapping ({phase or 'slam'}): scan {scans} of {total}, the path so far in red"
        if self._preview is None:
            folder = self.server.gui.add_folder("Processing")
            with folder:
                text = self.server.gui.add_markdown(caption)
                image = self.server.gui.add_image(rgb, format="png")
            self._preview = (folder, text, image)
        else:
            folder, text, image = self._preview
            folder.visible = True
            text.content = caption
            image.image = rgb
        return f"job {job_id}: the map so far shown"

    def sync(self) -> str | None:
        """Catch up with what changed in the store since the viewer last read it: a job that
        finished brings its recording up (if none, or that one, is shown; a reviewer working on
        another one is not moved), an edit made elsewhere (a decision in the dashboard, a
        landmark) redraws the shown recording with the candidate under review kept. Returns what
        it did, None if nothing had changed (or a landmark is being placed: it waits for that)."""
        marks = self._read_marks()
        if marks == self._marks or self._placing is not None:
            return None
        with self._lock:
            before, self._marks = self._marks, marks
            if marks[1] != before[1]:
                with self.store.session() as s:
                    job = s.get(m.Job, marks[1])
                    rid = job.recording_id if job is not None else None
                self.recording_select.options = tuple(str(i) for i in self.recording_ids())
                if rid is not None and (self.scene is None or self.scene.recording_id == rid):
                    self.show(rid)
                    return f"recording {rid} processed: shown"
                return f"recording {rid} processed"
            if self.scene is None:
                return None
            shown = self.candidate.value
            self.show(self.scene.recording_id)
            if shown.isdigit() and int(shown) in self._queue:
                self.select_candidate(int(shown))
            return f"recording {self.scene.recording_id} changed elsewhere: redrawn"
