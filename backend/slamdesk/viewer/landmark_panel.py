"""The viewer's virtual landmarks panel: place (a click in one sub-map, then in another, only the
one being clicked shown), save, survey (a control point), move, delete; the viewer's Undo takes
each back (undo.py)."""

from __future__ import annotations

import numpy as np

from .. import edits
from ..store import models as m
from .base import ViewerParts


class LandmarkPanel(ViewerParts):
    """A part of MapViewer (viewer/app.py): its widgets and their callbacks; the scene, the store
    and the other panels are the viewer's."""

    def _build_landmark_gui(self, gui) -> None:
        with gui.add_folder("Virtual landmarks"):
            self.lm_text = gui.add_markdown("Pick two sub-maps, then place: click the feature in the first "
                                            "(only it is shown), then the same feature in the second.")
            self.lm_submap_a = gui.add_dropdown("First sub-map", ("-",), initial_value="-")
            self.lm_submap_b = gui.add_dropdown("Second sub-map", ("-",), initial_value="-")
            self.lm_submap_a.on_update(lambda _: self._show_placing())
            self.lm_submap_b.on_update(lambda _: self._show_placing())
            place = gui.add_button("Place: click in the first, then the second")
            place.on_click(lambda _: self.start_placing())
            self.lm_name = gui.add_text("Name", initial_value="")
            self.lm_save = gui.add_button("Save landmark", disabled=True)
            self.lm_save.on_click(lambda _: self._guard(self.lm_text, self.save_landmark))
            self.lm_select = gui.add_dropdown("Landmark", ("-",), initial_value="-")
            self.lm_surveyed = gui.add_vector3("Surveyed x, y, z", (0.0, 0.0, 0.0), step=0.001)
            self.lm_select.on_update(lambda _: self._landmark_selected())
            set_surveyed = gui.add_button("Make it a control point (surveyed)")
            set_surveyed.on_click(lambda _: self._guard(self.lm_text, lambda: self.set_surveyed(
                _xyz(self.lm_surveyed.value))))
            clear = gui.add_button("Clear surveyed")
            clear.on_click(lambda _: self._guard(self.lm_text, lambda: self.set_surveyed(None)))
            move = gui.add_button("Move it to the two clicks")
            move.on_click(lambda _: self._guard(self.lm_text, self.move_landmark))
            delete = gui.add_button("Delete it")
            delete.on_click(lambda _: self._guard(self.lm_text, self.delete_landmark))

    def _submap_choice(self, side: str) -> int | None:
        v = (self.lm_submap_a if side == "a" else self.lm_submap_b).value
        return int(v) if v.isdigit() else None

    def start_placing(self) -> None:
        if self._submap_choice("a") is None or self._submap_choice("b") is None:
            raise ValueError("the recording has no sub-maps")
        if self._submap_choice("a") == self._submap_choice("b"):
            raise ValueError("pick two different sub-maps: a landmark ties one to the other")
        self._placing, self._lm_clicks = "a", {"a": None, "b": None}
        self.lm_save.disabled = True
        self._show_placing()
        self.lm_text.content = f"Click the feature in sub-map {self._submap_choice('a')} (the only one shown)."

    def _show_placing(self) -> None:
        """While placing, only the sub-map being clicked is shown, so that its copy of the feature
        is the one under the cursor; otherwise the layer box decides."""
        if self.scene is None:
            return
        only = self._submap_choice(self._placing) if self._placing else None
        for sm, h in zip(self.scene.submaps, self.handles["sub-maps"]):
            h.visible = self.layer_boxes["sub-maps"].value and (only is None or sm.index == only)

    def add_landmark_click(self, xyz) -> None:
        """A click while placing: the first sub-map's point, then the second's."""
        side = self._placing
        if side is None:
            return
        self._lm_clicks[side] = np.asarray(xyz, float)[:2]
        self._click_marks[side] = self.server.scene.add_icosphere(
            f"/landmark_click/{side}", radius=0.07, color=(160, 0, 160), position=(float(xyz[0]), float(xyz[1]), 0.05))
        if side == "a":
            self._placing = "b"
            self.lm_text.content = (f"Now the same feature in sub-map {self._submap_choice('b')} "
                                    f"(the only one shown).")
        else:
            self._placing = None
            self.lm_save.disabled = False
            self.lm_text.content = "Both clicked: save it as a new landmark, or move the selected one there."
        self._show_placing()

    def _observations(self) -> list[edits.Observation]:
        out = []
        for side in ("a", "b"):
            click = self._lm_clicks[side]
            if click is None:
                raise ValueError("click the feature in both sub-maps first (Place)")
            out.append(edits.Observation(submap_index=self._submap_choice(side), x=float(click[0]), y=float(click[1])))
        return out

    def _after_edit(self, message: str) -> None:
        for h in self._click_marks.values():
            h.remove()
        self._click_marks = {}
        self.show(self._shown().recording_id)
        self.lm_text.content = message

    def _landmark_selected(self) -> None:
        """Start the surveyed coordinates from the landmark's (surveyed, else mapped) position."""
        v = self.lm_select.value.split(":")[0]
        if not v.isdigit():
            return
        with self.store.session() as s:
            lm = s.get(m.Landmark, int(v))
            if lm is None:
                return
            xyz = edits.landmark_surveyed(lm) or (lm.x or 0.0, lm.y or 0.0, 0.0)
        self.lm_surveyed.value = tuple(round(float(c), 3) for c in xyz)

    def _selected_landmark(self) -> int:
        v = self.lm_select.value
        if not v.split(":")[0].isdigit():
            raise ValueError("no landmark selected")
        return int(v.split(":")[0])

    def _landmark_call(self, edit, *args, **kwargs) -> dict:
        """One of the landmark edits (edits.py) in a session of its own (committed on return);
        the landmark as the API shows it."""
        with self.store.session() as s:
            return _landmark_dict(edit(s, *args, actor=self._actor(), **kwargs))

    def save_landmark(self) -> dict:
        """The two clicks as a new landmark."""
        lm = self._landmark_call(edits.create_landmark, self._shown().recording_id, self._observations(),
                                 name=self.lm_name.value.strip())
        self.lm_name.value = ""
        self._after_edit(f"saved landmark {lm['name']} (sub-maps {lm['observations'][0]['submap_index']} and "
                         f"{lm['observations'][1]['submap_index']}); it pulls them together at the next re-optimisation")
        self.lm_select.value = next(o for o in self.lm_select.options if o.startswith(f"{lm['id']}:"))
        return lm

    def set_surveyed(self, xyz: tuple[float, float, float] | None) -> dict:
        """Surveyed coordinates make the selected landmark a control point; None makes it virtual."""
        lid = self._selected_landmark()
        if xyz is None:
            lm = self._landmark_call(edits.update_landmark, lid, clear_surveyed=True)
        else:
            lm = self._landmark_call(edits.update_landmark, lid, surveyed=xyz)
        self._after_edit(f"{lm['name']} is now a {lm['kind']} landmark")
        return lm

    def move_landmark(self) -> dict:
        lid = self._selected_landmark()
        lm = self._landmark_call(edits.update_landmark, lid, observations=self._observations())
        self._after_edit(f"moved {lm['name']}")
        return lm

    def delete_landmark(self) -> dict:
        lid = self._selected_landmark()
        lm = self._landmark_call(edits.set_landmark_deleted, lid, True)
        self._after_edit(f"deleted {lm['name']} (Undo brings it back)")
        return lm


def _landmark_dict(lm: m.Landmark) -> dict:
    """A landmark's fields as the API's LandmarkOut gives them (what the viewer's callers read)."""
    return {"id": lm.id, "recording_id": lm.recording_id, "name": lm.name, "kind": lm.kind,
            "surveyed": edits.landmark_surveyed(lm), "x": lm.x, "y": lm.y, "deleted": lm.deleted,
            "created_by": lm.created_by, "created_at": lm.created_at,
            "observations": [{"node_index": o.node_index, "submap_index": o.submap_index, "x_local": o.x_local,
                              "y_local": o.y_local} for o in lm.observations]}


def _xyz(v) -> tuple[float, float, float]:
    return float(v[0]), float(v[1]), float(v[2])
