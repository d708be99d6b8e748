"""The viewer's measure panel: two clicks on the cloud or the floor, their 3D and horizontal
distance, saved as two targets and a span between them."""

from __future__ import annotations

import numpy as np

from .. import edits
from ..store import repo
from ..store.models import utcnow
from .base import ViewerParts


class MeasurePanel(ViewerParts):
    """A part of MapViewer (viewer/app.py): its widgets and their callbacks; the scene, the store
    and the other panels are the viewer's."""

    def _build_measure_gui(self, gui) -> None:
        with gui.add_folder("Measure"):
            self.measure_on = gui.add_checkbox("Click two points", initial_value=False)
            self.measure_text = gui.add_markdown("Tick the box, then click two points on the cloud or the floor.")
            self.span_name = gui.add_text("Span name", initial_value="")
            self.save_span = gui.add_button("Save as span", disabled=True)
            self.save_span.on_click(lambda ev: self._save_span(ev.client))

    def add_measure_point(self, xyz, where: str = "ground") -> dict | None:
        """One end of a measurement; with two, the distance. Returns the measurement when complete."""
        pts = self.measure_points
        if len(pts) >= 2:
            pts.clear()
        pts.append(np.asarray(xyz, np.float64))
        sc = self.server.scene
        sc.add_icosphere(f"/measure/{len(pts)}", radius=0.06, color=(230, 30, 30),
                         position=(float(xyz[0]), float(xyz[1]), float(xyz[2])))
        if len(pts) == 1:
            self.measure_text.content = f"first point on the {where}: ({xyz[0]:.3f}, {xyz[1]:.3f}, {xyz[2]:.3f})"
            self.save_span.disabled = True
            return None
        d = pts[1] - pts[0]
        result = {"distance_3d_m": float(np.linalg.norm(d)), "horizontal_m": float(np.hypot(d[0], d[1]))}
        sc.add_line_segments("/measure/line", np.array([[pts[0], pts[1]]]), (230, 30, 30), thickness=0.03)
        self.measure_text.content = (f"**{result['distance_3d_m']:.3f} m** 3D, {result['horizontal_m']:.3f} m "
                                     f"horizontal")
        self.save_span.disabled = False
        return result

    def _save_span(self, client=None) -> None:
        try:
            span = self.save_measurement(self.span_name.value.strip(), actor=self._actor())
            self.measure_text.content = f"saved span {span['name']}: {span['distance_3d_m']:.3f} m"
            self._show_undo()
            self.save_span.disabled = True
        except Exception as e:  # shown to the operator, not swallowed
            self.measure_text.content = f"could not save: {e}"

    def save_measurement(self, name: str, actor: str = "viewer") -> dict:
        """The two measured points as targets (clicked) and a span between them, through the same
        functions as the API."""
        if self.scene is None or len(self.measure_points) != 2:
            raise ValueError("measure two points first")
        rid = self.scene.recording_id
        base = name or f"span {utcnow():%Y-%m-%d %H:%M:%S}"
        with self.store.session() as s:
            ends = [edits.create_target(s, rid, f"{base} {end}", actor, "clicked", float(p[0]), float(p[1]), float(p[2]))
                    for end, p in zip("AB", self.measure_points)]
            span = edits.create_span(s, rid, ends[0].name, ends[1].name, actor, name=base)
            s.flush()
            result = next(r for row, r, _ in repo.span_results(s, rid) if row.id == span.id)
            return {"id": span.id, **result.to_dict()}
