"""The viewer's loop review panel: the queue of candidates under a filter, each with its scores,
both scans before and after the match and both camera images; approve, reject (with a reason),
skip, through the edit service."""

from __future__ import annotations

import cv2
import numpy as np

from .. import edits
from ..loops.overlay import end_image, overlay_image, relative, scan_in_base
from ..store import repo
from ..store import models as m
from ..store.recordings import cached_recording
from .base import ViewerParts


class ReviewPanel(ViewerParts):
    """A part of MapViewer (viewer/app.py): its widgets and their callbacks; the scene, the store
    and the other panels are the viewer's."""

    def _build_review_gui(self, gui) -> None:
        with gui.add_folder("Loop review"):
            self.reviewer = gui.add_text("Reviewer", initial_value="")
            self.reviewer.on_update(lambda _: self._show_undo())  # the undo is the reviewer's own
            self.queue_filter = gui.add_dropdown("Show", ("pending", "all", "accepted", "rejected"),
                                                 initial_value="pending")
            self.queue_filter.on_update(lambda _: self.load_queue())
            self.candidate = gui.add_dropdown("Candidate", ("-",), initial_value="-")
            self.candidate.on_update(lambda _: self.select_candidate())
            self.candidate_text = gui.add_markdown("")
            self.candidate_image = gui.add_image(np.full((40, 120, 3), 255, np.uint8), label="scans: before / after")
            self.camera_images = gui.add_image(np.full((40, 120, 3), 255, np.uint8), label="camera images: a / b")
            self.reason = gui.add_text("Reason (to reject)", initial_value="")
            approve = gui.add_button("Approve")
            approve.on_click(lambda _: self._decide("approve"))
            reject = gui.add_button("Reject")
            reject.on_click(lambda _: self._decide("reject"))
            skip = gui.add_button("Skip")
            skip.on_click(lambda _: self.next_candidate())

    def load_queue(self) -> list[int]:
        """The candidates of the current recording under the filter (by id), the first shown."""
        if self.scene is None:
            return []
        shown = None if self.queue_filter.value == "all" else self.queue_filter.value
        with self.store.session() as s:  # id -> the status shown
            self._queue = {c.id: c.status for c in repo.loop_candidates(s, self.scene.recording_id, shown)}
        ids = [str(i) for i in self._queue] or ["-"]
        self.candidate.options = tuple(ids)
        self.candidate.value = ids[0]
        self.select_candidate()
        return list(self._queue)

    def select_candidate(self, candidate_id: int | None = None) -> None:
        """Show a candidate: its scores, both scans before and after the match, both camera
        images, its edge on the map."""
        if candidate_id is not None:
            self.candidate.value = str(candidate_id)
        v = self.candidate.value
        if not v.isdigit() or self.scene is None or int(v) not in self._queue:
            self.candidate_text.content = "No candidate to review here."
            return
        with self.store.session() as s:
            c = repo.get_or_404(s, m.LoopCandidate, int(v))
            nodes = {n.index: n for n in repo.load_nodes(s, c.recording_id)}

            def r(x, d):
                return "-" if x is None else round(x, d)

            self.candidate_text.content = (
                f"**{c.id}** ({c.method}, {c.status}{' by ' + c.decided_by if c.decided_by else ''}"
                f"{': ' + c.reason if c.reason else ''}): nodes {c.node_a} -> {c.node_b}; image {r(c.image_score, 2)}, "
                f"matched {r(c.evidence.get('matched_fraction'), 2)}, ICP fit {r(c.icp_fitness, 2)}, "
                f"RMSE {r(c.icp_rmse, 3)} m")
            delta, evidence, a, b = np.array([c.dx, c.dy, c.dtheta]), dict(c.evidence), c.node_a, c.node_b
        if a not in nodes or b not in nodes:
            return
        na, nb = nodes[a], nodes[b]
        rec = cached_recording(self.store, self.scene.recording_id)
        h = rec.horizontal
        self.candidate_image.image = overlay_image(scan_in_base(h, na.scan_index), scan_in_base(h, nb.scan_index),
                                                   relative(na.pose, nb.pose), delta, size=260)[..., ::-1]
        self.server.scene.add_line_segments("/review/edge", np.array([[[*na.pose[:2], 0.3], [*nb.pose[:2], 0.3]]]),
                                            (230, 0, 230), thickness=0.12)
        if rec.cameras and rec.cameras[0].image_paths:
            cam, width, shown = rec.cameras[0], 260, []
            for side, n in (("a", na), ("b", nb)):
                img = cv2.imread(str(cam.image_paths[end_image(cam, evidence, side, n.timestamp)]),
                                 cv2.IMREAD_REDUCED_COLOR_4)
                if img is None:
                    return
                shown.append(cv2.resize(img, (width, round(width * img.shape[0] / img.shape[1])),
                                        interpolation=cv2.INTER_AREA)[..., ::-1])
            self.camera_images.image = np.vstack([shown[0], np.full((4, width, 3), 255, np.uint8), shown[1]])

    def next_candidate(self) -> None:
        ids = list(self._queue)
        v = self.candidate.value
        if ids and v.isdigit() and int(v) in ids:
            self.select_candidate(ids[(ids.index(int(v)) + 1) % len(ids)])

    def _decide(self, decision: str) -> None:
        self._guard(self.candidate_text, lambda: self.decide(decision, self.reason.value))

    def decide(self, decision: str, reason: str = "") -> dict:
        """Approve or reject the shown candidate through the API's function (the status shown is
        the one expected: a candidate decided meanwhile by someone else is a conflict)."""
        cid = int(self.candidate.value)
        expected = self._queue[cid]
        with self.store.session() as s:
            out = edits.decide_loop(s, cid, decision, self._actor(), expected, reason)
            result = {"id": out.id, "status": out.status, "decided_by": out.decided_by}
        self._marks = self._read_marks()  # its own decision is no change from elsewhere
        self.reason.value = ""
        self._show_undo()
        queue = self.load_queue()
        later = [i for i in queue if i > cid]
        if later:  # the next one after it comes up, not the top of the queue
            self.select_candidate(later[0])
        return result
