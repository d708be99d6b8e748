"""The viser viewer: the map, the graph, the targets and the coloured cloud of a recording, with
layers to toggle, a top-down view, the cloud's level of detail following the camera, loop
review, virtual landmarks (a click in one sub-map, a click in another; surveyed coordinates make
a control point; move, delete, undo), re-optimisation with its progress and what it changed, and
a measure tool (two clicks on the cloud or the ground, saved as a span between two targets). It
reads the same store as the API and writes through the same edit service (edits.py) and jobs; it
computes no SLAM. Each panel (review_panel, landmark_panel, reoptimise_panel, measure_panel) keeps
its widgets and callbacks together; follow.py brings in what changed in the store elsewhere."""

from __future__ import annotations

import threading
from typing import Any, Callable

import numpy as np

from ..errors import NotFound
from ..store import repo
from ..undo import Undoable, last_undoable, undo_last
from ..store import Store
from ..store import models as m
from .follow import StoreFollower
from .landmark_panel import LandmarkPanel
from .measure_panel import MeasurePanel
from .reoptimise_panel import ReoptimisePanel
from .review_panel import ReviewPanel
from .scene import EDGE_COLOURS, SceneData, allocate_points, load_scene, pick

LAYERS = ("sub-maps", "trajectory", "previous trajectory", "nodes", "odometry", "accepted loops", "pending loops",
          "rejected loops", "weak stretches", "landmarks", "targets", "cameras", "cloud")
WEAK_COLOURS = {"open": (255, 150, 0), "checked": (150, 150, 150)}
BEFORE_COLOUR = (255, 140, 0)


class MapViewer(ReviewPanel, LandmarkPanel, ReoptimisePanel, MeasurePanel, StoreFollower):
    def __init__(self, store: Store, host: str = "127.0.0.1", port: int = 8080, max_cloud_points: int = 200_000,
                 follow_s: float | None = 2.0):
        """`follow_s`: how often the viewer looks for what changed in the store elsewhere (sync);
        None: only when sync() is called."""
        import viser

        from . import guard

        guard.install()  # before viser starts its server: only its own page on loopback may connect
        self.store = store
        self.max_cloud_points = max_cloud_points
        self.server = viser.ViserServer(host=host, port=port, label="slamdesk viewer", verbose=False)
        self.scene: SceneData | None = None
        self.handles: dict[str, list] = {k: [] for k in LAYERS}
        self.measure_points: list[np.ndarray] = []
        self._queue: dict[int, str] = {}  # the review queue: candidate id -> the status shown
        self._lock = threading.RLock()
        self._tiles_shown: dict[int, tuple[int, Any]] = {}  # tile -> (points shown, handle)
        self._eye: np.ndarray | None = None
        self._detail_timer: threading.Timer | None = None
        self._placing: str | None = None  # "a" or "b": the sub-map the next click places a landmark in
        self._lm_clicks: dict[str, np.ndarray | None] = {"a": None, "b": None}
        self._click_marks: dict[str, object] = {}
        self._undo_shown: Undoable | None = None  # what the Undo button says it will undo
        self._focus: tuple[float, float] | None = None
        self._marks = (0, 0)  # repo.change_marks when the viewer last read the store
        self._preview = None
        self._preview_at = None
        self._stopped = threading.Event()
        self._build_gui()
        self.server.scene.on_click()(self._on_click)
        self.server.on_client_connect(self._client_connected)
        ids = self.recording_ids()
        if ids:
            self.show(self._latest_mapped(ids))
        if follow_s is not None:
            threading.Thread(target=self._follow_store, args=(follow_s,), daemon=True).start()

    @property
    def port(self) -> int:
        return self.server.get_port()  # the truth: viser takes the next port if the one asked for is busy

    def recording_ids(self) -> list[int]:
        with self.store.session() as s:
            return repo.recording_ids(s)

    # -- the GUI --------------------------------------------------------------------------------------
    def _build_gui(self) -> None:
        gui = self.server.gui
        ids = [str(i) for i in self.recording_ids()] or ["-"]
        self.recording_select = gui.add_dropdown("Recording", tuple(ids), initial_value=ids[-1])
        self.recording_select.on_update(lambda _: self._select())
        self.refresh_button = gui.add_button("Refresh (after a re-optimisation)")
        self.refresh_button.on_click(lambda _: self.refresh())
        self.status = gui.add_markdown("")
        # one history per person and recording, shared with the dashboard (undo.py)
        self.undo_button = gui.add_button("Undo", disabled=True)
        self.undo_button.on_click(lambda _: self._guard(self.status, self.undo))
        with gui.add_folder("Layers"):
            self.layer_boxes = {k: gui.add_checkbox(k, initial_value=k != "cameras") for k in LAYERS}
            self.submap_colours = gui.add_checkbox("one colour per sub-map (else occupancy grey)", initial_value=True)
            self.submap_colours.on_update(lambda _: self._select())
        for k, box in self.layer_boxes.items():
            box.on_update(lambda _, k=k: self._set_visible(k))
        top = gui.add_button("Top-down view")
        top.on_click(lambda ev: self.top_down(ev.client))
        self._build_review_gui(gui)
        self._build_landmark_gui(gui)
        self._build_reoptimise_gui(gui)
        self._build_measure_gui(gui)

    def _select(self) -> None:
        v = self.recording_select.value
        if v.isdigit():
            self.show(int(v))

    def refresh(self) -> None:
        """Re-read the recordings (one may have been imported since) and rebuild the scene."""
        ids = [str(i) for i in self.recording_ids()]
        if not ids:
            self.status.content = "No recordings yet: import one in the dashboard."
            return
        current = self.recording_select.value
        self.recording_select.options = tuple(ids)
        self.recording_select.value = current if current in ids else ids[-1]
        self._select()

    def _set_visible(self, layer: str) -> None:
        for h in self.handles[layer]:
            h.visible = self.layer_boxes[layer].value

    def top_down(self, client=None) -> None:
        """Look straight down on the map's centre from far enough to see all of it."""
        if self.scene is None:
            return
        xy = self.scene.trajectory[:, :2]
        c = xy.mean(axis=0) if len(xy) else np.zeros(2)
        extent = float(np.ptp(xy, axis=0).max()) if len(xy) else 10.0
        for cl in [client] if client is not None else self.server.get_clients().values():
            cl.camera.up_direction = (0.0, 1.0, 0.0)  # up first: viser has no orthographic camera
            cl.camera.position = (float(c[0]), float(c[1]), 1.2 * extent + 5.0)
            cl.camera.look_at = (float(c[0]), float(c[1]), 0.0)

    def _look_at(self, client, xy, height: float = 15.0) -> None:
        client.camera.up_direction = (0.0, 0.0, 1.0)
        client.camera.position = (float(xy[0]) - 0.3 * height, float(xy[1]) - 0.3 * height, height)
        client.camera.look_at = (float(xy[0]), float(xy[1]), 0.0)

    def focus(self, recording_id: int, candidate_id: int | None = None, landmark_id: int | None = None) -> dict:
        """Open the viewer on an item the dashboard selected: a recording, a loop candidate (its
        review comes up, the cameras look at its edge) or a landmark."""
        if self.scene is None or self.scene.recording_id != recording_id:
            if str(recording_id) not in self.recording_select.options:
                self.refresh()  # imported since the viewer started
            if self.recording_select.value != str(recording_id):
                self.recording_select.value = str(recording_id)  # its callback shows it
            else:
                self.show(recording_id)
        if self.scene is None:
            raise NotFound(f"recording {recording_id} has no map yet")
        where = None
        if candidate_id is not None:
            with self.store.session() as s:
                c = s.get(m.LoopCandidate, candidate_id)
                if c is None or c.recording_id != recording_id:
                    raise NotFound(f"loop candidate {candidate_id} not found in recording {recording_id}")
                poses = {n.index: n.pose for n in repo.load_nodes(s, recording_id)}
                where = (poses[c.node_a][:2] + poses[c.node_b][:2]) / 2
            if candidate_id not in self._queue:
                if self.queue_filter.value != "all":
                    self.queue_filter.value = "all"  # its callback reloads the queue
                else:
                    self.load_queue()
            self.select_candidate(candidate_id)
        elif landmark_id is not None:
            hit = [xyz for lid, _, _, xyz in self.scene.landmarks if lid == landmark_id]
            if not hit:
                raise NotFound(f"landmark {landmark_id} not found in recording {recording_id}")
            where = hit[0][:2]
            self.lm_select.value = next(o for o in self.lm_select.options if o.startswith(f"{landmark_id}:"))
        if where is not None:
            self._focus = (float(where[0]), float(where[1]))
            for cl in self.server.get_clients().values():
                self._look_at(cl, self._focus)
        return {"recording_id": recording_id, "candidate_id": candidate_id, "landmark_id": landmark_id,
                "at": None if where is None else [float(where[0]), float(where[1])]}

    # -- the scene --------------------------------------------------------------------------------------
    def show(self, recording_id: int) -> None:
        """(Re)build the scene of a recording from the store as it is now (a recording still in
        its first job has no map yet: the status line says so)."""
        self._marks = self._read_marks()
        try:
            self._show(recording_id)
        except NotFound as e:
            self.status.content = f"{e}: it comes up when its job has finished."
            return
        finally:
            self._show_undo()
        self.load_queue()

    def _show_undo(self) -> None:
        todo = None
        if self.scene is not None:
            with self.store.session() as s:
                todo = last_undoable(s, self.scene.recording_id, self._actor())
        self._undo_shown = todo
        self.undo_button.disabled = todo is None
        self.undo_button.label = f"Undo {todo.label}" if todo else "Undo"

    def undo(self) -> str:
        """Take back the reviewer's newest edit on this recording (made here or in the dashboard):
        the one the button names; one made elsewhere since is a conflict, so the button is redrawn."""
        if self.scene is None or self._undo_shown is None:
            raise ValueError("nothing to undo")
        rid = self.scene.recording_id
        try:
            with self.store.session() as s:
                done = undo_last(s, rid, self._actor(), expected_event_id=self._undo_shown.event_id)
        finally:
            self._show_undo()
        self.show(rid)
        self.status.content = f"undone: {done.label}"
        return done.label

    def _show(self, recording_id: int) -> None:
        with self._lock:
            sc = self.server.scene
            for hs in self.handles.values():
                for h in hs:
                    h.remove()
            self.handles = {k: [] for k in LAYERS}
            scene = load_scene(self.store, recording_id, coloured_submaps=self.submap_colours.value)
            self.scene = scene
            self._tiles_shown = {}
            sc.set_up_direction("+z")
            for sm in scene.submaps:
                self.handles["sub-maps"].append(sc.add_image(
                    f"/submaps/{sm.index}", sm.rgba, sm.size[0], sm.size[1], format="png",
                    position=(float(sm.centre[0]), float(sm.centre[1]), -0.01 - 0.001 * sm.index)))
            if len(scene.trajectory) > 1:
                tr = np.c_[scene.trajectory[:, :2], np.full(len(scene.trajectory), 0.02)]
                self.handles["trajectory"].append(sc.add_line_segments(
                    "/trajectory", np.stack([tr[:-1], tr[1:]], axis=1), (20, 90, 220), thickness=0.03))
            if len(scene.nodes):
                self.handles["nodes"].append(sc.add_point_cloud(
                    "/nodes", np.c_[scene.nodes[:, :2], np.full(len(scene.nodes), 0.03)].astype(np.float32),
                    (20, 90, 220), point_size=0.08, precision="float32"))
            for kind, layer in (("odometry", "odometry"), ("accepted", "accepted loops"), ("pending", "pending loops"),
                                ("rejected", "rejected loops")):
                seg = scene.edges[kind]
                if len(seg):
                    self.handles[layer].append(sc.add_line_segments(
                        f"/edges/{kind}", seg + np.array([0, 0, 0.05]), EDGE_COLOURS[kind],
                        thickness=0.02 if kind == "odometry" else 0.04))
            for wid, status, path in scene.weak:  # under the trajectory's line, wider: a band along it
                if len(path) > 1:
                    tr = np.c_[path, np.full(len(path), 0.015)]
                    self.handles["weak stretches"].append(sc.add_line_segments(
                        f"/weak/{wid}", np.stack([tr[:-1], tr[1:]], axis=1), WEAK_COLOURS.get(status, (255, 150, 0)),
                        thickness=0.12 if status == "open" else 0.06))
            for lid, name, kind, xyz in scene.landmarks:
                self._marker("landmarks", f"/landmarks/{lid}", xyz, (200, 30, 30) if kind == "control" else (160, 0, 160),
                             name)
            if scene.previous is not None and len(scene.previous[2]) > 1:
                prev = scene.previous[2]
                tr = np.c_[prev[:, :2], np.full(len(prev), 0.025)]
                self.handles["previous trajectory"].append(sc.add_line_segments(
                    "/previous_trajectory", np.stack([tr[:-1], tr[1:]], axis=1), BEFORE_COLOUR, thickness=0.03))
            for name, role, xyz in scene.targets:
                colour = {"control": (200, 30, 30), "check": (240, 120, 0)}.get(role, (30, 30, 200))
                self._marker("targets", f"/targets/{name}", xyz, colour, name)
            if len(scene.cameras):
                self.handles["cameras"].append(sc.add_point_cloud(
                    "/cameras", scene.cameras.astype(np.float32), (250, 200, 0), point_size=0.06, precision="float32"))
            self.update_detail(self._eye)
            for k in LAYERS:
                self._set_visible(k)
            self.server.scene.add_line_segments("/review/edge", np.zeros((0, 2, 3)), (230, 0, 230))
            subs = tuple(str(sm.index) for sm in scene.submaps) or ("-",)
            for dd, initial in ((self.lm_submap_a, subs[0]), (self.lm_submap_b, subs[-1])):
                value = dd.value
                dd.options = subs
                dd.value = value if value in subs else initial
            names = tuple(f"{lid}: {name} ({kind})" for lid, name, kind, _ in scene.landmarks) or ("-",)
            value = self.lm_select.value
            self.lm_select.options = names
            self.lm_select.value = value if value in names else names[-1]
            self._placing, self._lm_clicks = None, {"a": None, "b": None}
            self.lm_save.disabled = True
            self._update_status()

    def _update_status(self) -> None:
        scene = self.scene
        if scene is None:
            return
        shown = sum(n for n, _ in self._tiles_shown.values())
        self.status.content = (f"Recording {scene.recording_id}, graph version {scene.graph_version}: "
                               f"{len(scene.submaps)} sub-maps, {len(scene.nodes)} nodes, "
                               f"{sum(len(v) for k, v in scene.edges.items() if k != 'odometry')} loops, "
                               f"cloud {shown:,} of {scene.cloud_total:,} points shown")

    # -- the cloud's level of detail ------------------------------------------------------------------
    def _client_connected(self, client) -> None:
        client.camera.on_update(lambda cam: self._camera_moved(cam.position))
        if self._focus is not None:
            self._look_at(client, self._focus)

    def _camera_moved(self, position) -> None:
        """Debounced: the detail follows the camera once it has stopped for a moment."""
        self._eye = np.asarray(position, float)
        if self._detail_timer is not None:
            self._detail_timer.cancel()
        self._detail_timer = threading.Timer(0.4, lambda: self.update_detail(self._eye))
        self._detail_timer.daemon = True
        self._detail_timer.start()

    def update_detail(self, eye=None) -> dict[int, int]:
        """Share the point budget between the cloud's tiles by their distance from the eye, and
        re-send the tiles now over their share or more than a fifth under it (so the total stays
        within the budget). Returns tile -> points shown."""
        with self._lock:
            scene = self.scene
            if scene is None or scene.cloud_tiles is None:
                return {}
            tiles = scene.cloud_tiles
            want = allocate_points(tiles.counts, tiles.centres, eye, self.max_cloud_points, near=tiles.size)
            sc = self.server.scene
            for k, n in enumerate(want):
                n = int(n)
                old, handle = self._tiles_shown.get(k, (0, None))
                if handle is not None and 0.8 * n <= old <= n:  # a little short of its share: keep (never over)
                    continue
                if handle is not None:
                    handle.remove()
                    self.handles["cloud"] = [h for h in self.handles["cloud"] if h is not handle]  # not ==: arrays
                if n == 0:
                    self._tiles_shown.pop(k, None)
                    continue
                handle = sc.add_point_cloud(f"/cloud/{k}", tiles.points[k][:n], tiles.colours[k][:n], point_size=0.02,
                                            precision="float32", position=_xyz(tiles.origin),
                                            visible=self.layer_boxes["cloud"].value)
                self.handles["cloud"].append(handle)
                self._tiles_shown[k] = (n, handle)
            self._update_status()
            return {k: n for k, (n, _) in self._tiles_shown.items()}

    def _marker(self, layer: str, name: str, xyz, colour, label: str) -> None:
        sc = self.server.scene
        p = _xyz(xyz)
        self.handles[layer].append(sc.add_icosphere(name, radius=0.08, color=colour, position=p))
        # a sibling, not a child: removing the marker would remove a child label with it
        self.handles[layer].append(sc.add_label(name + "_label", label, position=(p[0], p[1], p[2] + 0.15)))

    @staticmethod
    def _guard(text, action: Callable[[], object]) -> None:
        try:
            action()
        except Exception as e:  # the operator sees why; the API functions changed nothing
            text.content = f"**could not do that:** {e}"

    def _actor(self) -> str:
        return self.reviewer.value.strip() or "viewer"

    # -- measuring --------------------------------------------------------------------------------------
    def _on_click(self, event) -> None:
        if self.scene is None:
            return
        if self._placing is not None:  # a landmark lies on the 2D map: the floor, not the cloud
            try:
                xyz, _ = pick(event.ray_origin, event.ray_direction, None)
            except ValueError:
                return
            self.add_landmark_click(xyz)
            return
        if not self.measure_on.value:
            return
        try:
            xyz, where = pick(event.ray_origin, event.ray_direction, self.scene.cloud_full)
        except ValueError:
            return
        self.add_measure_point(xyz, where)

    def stop(self) -> None:
        self._stopped.set()
        self.server.stop()


def _xyz(v) -> tuple[float, float, float]:
    return float(v[0]), float(v[1]), float(v[2])
