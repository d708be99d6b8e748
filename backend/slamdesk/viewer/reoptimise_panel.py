"""The viewer's re-optimisation panel: queue the job, follow its progress, then show the new map
with the trajectory before it and how far it moved."""

from __future__ import annotations

import threading
import time
from typing import Any

from .. import edits
from ..graph import trajectory_change
from ..store import models as m
from ..store import repo
from .base import ViewerParts


class ReoptimisePanel(ViewerParts):
    """A part of MapViewer (viewer/app.py): its widgets and their callbacks; the scene, the store
    and the other panels are the viewer's."""

    job_text: Any  # the job's line (markdown), made below its button
    change_shown: str = ""  # how far the optimisation moved the trajectory, while its cloud is built

    def _build_reoptimise_gui(self, gui) -> None:
        with gui.add_folder("Re-optimise"):
            self.optimise_button = gui.add_button("Re-optimise the graph")
            self.optimise_button.on_click(lambda _: self._guard(self.job_text, self.reoptimise))
            self.progress = gui.add_progress_bar(0.0, visible=False)
            self.job_text = gui.add_markdown("")

    def reoptimise(self) -> int:
        """Queue the re-optimisation job (the API's), follow its progress, and when it is done
        show the new map with the trajectory before it and how far it moved."""
        if self.scene is None:
            raise ValueError("no recording shown")
        rid = self.scene.recording_id
        job_id = edits.queue_reoptimisation(self.store, rid, self._actor())
        self.optimise_button.disabled = True
        self.progress.visible, self.progress.value = True, 0.0
        self.job_text.content = f"job {job_id} queued"
        threading.Thread(target=self._follow, args=(job_id, rid), daemon=True).start()
        return job_id

    def _follow(self, job_id: int, recording_id: int, poll_s: float = 0.5) -> None:
        """Until the job ends: its progress; the new map, graph and trajectory as soon as the optimise
        stage has committed them (the cloud shown is the last one until the cloud stage has built
        the new one along them), and everything again at the end."""
        shown_version = None
        while True:
            with self.store.session() as s:
                job = repo.get_or_404(s, m.Job, job_id)
                status_, stage, fraction, message = job.status, job.stage, job.fraction or 0.0, job.message
                finished = list(job.finished_stages)
                done, total, error = len(finished), max(len(job.stages), 1), job.error
            if status_ in ("done", "failed", "cancelled"):
                break
            if "optimise" in finished and shown_version is None:
                self.show(recording_id)
                shown_version = self.scene.graph_version if self.scene is not None else None
                self.change_shown = self.change_text()
            self.progress.value = float(100 * min((done + fraction) / total, 1.0))
            line = f"job {job_id}: {stage or status_} ({done + 1}/{total}) {message or ''}"
            if shown_version is not None:
                line = (f"{self.change_shown}\n\nGraph version {shown_version} shown; the cloud is the last "
                        f"one until this job has built it along the new trajectory ({line}).")
            self.job_text.content = line
            time.sleep(poll_s)
        self.progress.value = 100.0
        try:
            if status_ != "done":
                self.job_text.content = f"**job {job_id} {status_}**: {error or message}"
                if shown_version is not None:  # the optimise stage's map stays: its commit stands
                    self.job_text.content += f" (graph version {shown_version} shown, with the last cloud)"
                return
            self.show(recording_id)  # the new map, cloud and graph, the old trajectory beside them
            self.job_text.content = self.change_text()
        finally:
            self.progress.visible = False
            self.optimise_button.disabled = False

    def change_text(self) -> str:
        """How far the last optimisation moved the trajectory (the graph's versions in the store,
        as GET .../graph/change gives them)."""
        if self.scene is None or self.scene.previous is None:
            return ""
        version, t_prev, p_prev = self.scene.previous
        sm = trajectory_change(t_prev, p_prev, self.scene.timestamps, self.scene.trajectory).summary()
        if not sm["scans"]:
            return ""
        return (f"Graph version {version} -> {self.scene.graph_version}: the trajectory moved {100 * sm['mean_m']:.1f} cm on average, "
                f"{100 * sm['p95_m']:.1f} cm at the 95th percentile, at most **{100 * sm['max_m']:.1f} cm** at "
                f"({sm['max_at'][0]:.2f}, {sm['max_at'][1]:.2f}); rotation at most {sm['max_rotation_deg']:.2f} "
                f"degrees. Orange: the trajectory before.")
