"""The viser viewer: the map, the graph, the targets and the coloured cloud of a recording, with
layers to toggle, a top-down view, the cloud's level of detail following the camera, loop
review, virtual landmarks (a click in one sub-map, a click in another; surveyed coordinates make
a control point; move, delete, undo), re-optimisation with its progress and what it changed, and
a measure tool (two clicks on the cloud or the ground, saved as a span between two targets). It
reads the same store as the API and writes through the same API functions and jobs; it computes
no SLAM."""

from __future__ import annotations

import threading
import time
from typing import Callable

import numpy as np

from .. import edits
from ..errors import NotFound
from ..store import repo
from ..store.recordings import cached_recording
from ..store import Store
from ..store import models as m
from ..store.models import utcnow
from .scene import EDGE_COLOURS, SceneData, allocate_points, load_scene, pick

LAYERS = ("sub-maps", "trajectory", "previous trajectory", "nodes", "odometry", "accepted loops", "pending loops",
          "rejected loops", "weak stretches", "landmarks", "targets", "cameras", "cloud")
WEAK_COLOURS = {"open": (255, 150, 0), "checked": (150, 150, 150)}
BEFORE_COLOUR = (255, 140, 0)


class MapViewer:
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
        self._tiles_shown: dict[int, tuple[int, object]] = {}  # tile -> (points shown, handle)
        self._eye: np.ndarray | None = None
        self._detail_timer: threading.Timer | None = None
        self._placing: str | None = None  # "a" or "b": the sub-map the next click places a landmark in
        self._lm_clicks: dict[str, np.ndarray | None] = {"a": None, "b": None}
        self._click_marks: dict[str, object] = {}
        self.undo_steps: list[tuple[str, Callable[[], object]]] = []
        self._focus: tuple[float, float] | None = None
        self._marks = (0, 0)  # repo.change_marks when the viewer last read the store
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
        with gui.add_folder("Layers"):
            self.layer_boxes = {k: gui.add_checkbox(k, initial_value=k != "cameras") for k in LAYERS}
            self.submap_colours = gui.add_checkbox("one colour per sub-map (else occupancy grey)", initial_value=True)
            self.submap_colours.on_update(lambda _: self._select())
        for k, box in self.layer_boxes.items():
            box.on_update(lambda _, k=k: self._set_visible(k))
        top = gui.add_button("Top-down view")
        top.on_click(lambda ev: self.top_down(ev.client))
        with gui.add_folder("Loop review"):
            self.reviewer = gui.add_text("Reviewer", initial_value="")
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
                tuple(float(v) for v in self.lm_surveyed.value))))
            clear = gui.add_button("Clear surveyed")
            clear.on_click(lambda _: self._guard(self.lm_text, lambda: self.set_surveyed(None)))
            move = gui.add_button("Move it to the two clicks")
            move.on_click(lambda _: self._guard(self.lm_text, self.move_landmark))
            delete = gui.add_button("Delete it")
            delete.on_click(lambda _: self._guard(self.lm_text, self.delete_landmark))
            self.undo_button = gui.add_button("Undo", disabled=True)
            self.undo_button.on_click(lambda _: self._guard(self.lm_text, self.undo))
        with gui.add_folder("Re-optimise"):
            self.optimise_button = gui.add_button("Re-optimise the graph")
            self.optimise_button.on_click(lambda _: self._guard(self.job_text, self.reoptimise))
            self.progress = gui.add_progress_bar(0.0, visible=False)
            self.job_text = gui.add_markdown("")
        with gui.add_folder("Measure"):
            self.measure_on = gui.add_checkbox("Click two points", initial_value=False)
            self.measure_text = gui.add_markdown("Tick the box, then click two points on the cloud or the floor.")
            self.span_name = gui.add_text("Span name", initial_value="")
            self.save_span = gui.add_button("Save as span", disabled=True)
            self.save_span.on_click(lambda ev: self._save_span(ev.client))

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
        self.load_queue()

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
                                            precision="float32", position=tuple(float(v) for v in tiles.origin),
                                            visible=self.layer_boxes["cloud"].value)
                self.handles["cloud"].append(handle)
                self._tiles_shown[k] = (n, handle)
            self._update_status()
            return {k: n for k, (n, _) in self._tiles_shown.items()}

    def _marker(self, layer: str, name: str, xyz, colour, label: str) -> None:
        sc = self.server.scene
        p = tuple(float(v) for v in xyz)
        self.handles[layer].append(sc.add_icosphere(name, radius=0.08, color=colour, position=p))
        # a sibling, not a child: removing the marker would remove a child label with it
        self.handles[layer].append(sc.add_label(name + "_label", label, position=(p[0], p[1], p[2] + 0.15)))

    # -- loop review ------------------------------------------------------------------------------------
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
        from ..loops.overlay import end_image, overlay_image, relative, scan_in_base

        if candidate_id is not None:
            self.candidate.value = str(candidate_id)
        v = self.candidate.value
        if not v.isdigit() or self.scene is None or int(v) not in self._queue:
            self.candidate_text.content = "No candidate to review here."
            return
        with self.store.session() as s:
            c = s.get(m.LoopCandidate, int(v))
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
            import cv2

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
        queue = self.load_queue()
        later = [i for i in queue if i > cid]
        if later:  # the next one after it comes up, not the top of the queue
            self.select_candidate(later[0])
        return result

    # -- virtual landmarks ------------------------------------------------------------------------------
    @staticmethod
    def _guard(text, action: Callable[[], object]) -> None:
        try:
            action()
        except Exception as e:  # the operator sees why; the API functions changed nothing
            text.content = f"**could not do that:** {e}"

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
        if self._lm_clicks["a"] is None or self._lm_clicks["b"] is None:
            raise ValueError("click the feature in both sub-maps first (Place)")
        return [edits.Observation(submap_index=self._submap_choice(side), x=float(self._lm_clicks[side][0]),
                                  y=float(self._lm_clicks[side][1])) for side in ("a", "b")]

    def _actor(self) -> str:
        return self.reviewer.value.strip() or "viewer"

    def _after_edit(self, label: str, undo: Callable[[], object] | None, message: str) -> None:
        if undo is not None:
            self.undo_steps.append((label, undo))
        self.undo_button.disabled = not self.undo_steps
        self.undo_button.label = f"Undo {self.undo_steps[-1][0]}" if self.undo_steps else "Undo"
        for h in self._click_marks.values():
            h.remove()
        self._click_marks = {}
        self.show(self.scene.recording_id)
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
            xyz = ((lm.surveyed_x, lm.surveyed_y, lm.surveyed_z or 0.0) if lm.surveyed_x is not None
                   else (lm.x or 0.0, lm.y or 0.0, 0.0))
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

    def _landmark(self, landmark_id: int) -> dict:
        with self.store.session() as s:
            lm = s.get(m.Landmark, landmark_id)
            if lm is None:
                raise NotFound(f"landmark {landmark_id} not found")
            return _landmark_dict(lm)

    def save_landmark(self) -> dict:
        """The two clicks as a new landmark."""
        lm = self._landmark_call(edits.create_landmark, self.scene.recording_id, self._observations(),
                                 name=self.lm_name.value.strip())
        self.lm_name.value = ""
        self._after_edit(f"new {lm['name']}", lambda: self._landmark_call(edits.set_landmark_deleted, lm["id"], True),
                         f"saved landmark {lm['name']} (sub-maps {lm['observations'][0]['submap_index']} and "
                         f"{lm['observations'][1]['submap_index']}); it pulls them together at the next re-optimisation")
        self.lm_select.value = next(o for o in self.lm_select.options if o.startswith(f"{lm['id']}:"))
        return lm

    def set_surveyed(self, xyz: tuple[float, float, float] | None) -> dict:
        """Surveyed coordinates make the selected landmark a control point; None makes it virtual."""
        lid = self._selected_landmark()
        was = self._landmark(lid)["surveyed"]

        def survey(point):
            if point is None:
                return self._landmark_call(edits.update_landmark, lid, clear_surveyed=True)
            return self._landmark_call(edits.update_landmark, lid, surveyed=point)

        lm = survey(xyz)
        self._after_edit(f"surveyed {lm['name']}", lambda: survey(was), f"{lm['name']} is now a {lm['kind']} landmark")
        return lm

    def move_landmark(self) -> dict:
        lid = self._selected_landmark()
        obs = self._observations()
        back = [edits.Observation(node_index=o["node_index"], x_local=o["x_local"], y_local=o["y_local"])
                for o in self._landmark(lid)["observations"]]
        lm = self._landmark_call(edits.update_landmark, lid, observations=obs)
        self._after_edit(f"move of {lm['name']}",
                         lambda: self._landmark_call(edits.update_landmark, lid, observations=back),
                         f"moved {lm['name']}")
        return lm

    def delete_landmark(self) -> dict:
        lid = self._selected_landmark()
        lm = self._landmark_call(edits.set_landmark_deleted, lid, True)
        self._after_edit(f"delete of {lm['name']}", lambda: self._landmark_call(edits.set_landmark_deleted, lid, False),
                         f"deleted {lm['name']} (Undo brings it back)")
        return lm

    def undo(self) -> str:
        if not self.undo_steps:
            raise ValueError("nothing to undo")
        label, step = self.undo_steps.pop()
        step()
        self._after_edit(label, None, f"undone: {label}")
        return label

    # -- re-optimisation ---------------------------------------------------------------------------------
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
        while True:
            with self.store.session() as s:
                job = s.get(m.Job, job_id)
                status_, stage, fraction, message = job.status, job.stage, job.fraction or 0.0, job.message
                done, total, error = len(job.finished_stages), max(len(job.stages), 1), job.error
            if status_ in ("done", "failed", "cancelled"):
                break
            self.progress.value = float(100 * min((done + fraction) / total, 1.0))
            self.job_text.content = f"job {job_id}: {stage or status_} ({done + 1}/{total}) {message or ''}"
            time.sleep(poll_s)
        self.progress.value = 100.0
        try:
            if status_ != "done":
                self.job_text.content = f"**job {job_id} {status_}**: {error or message}"
                return
            self.show(recording_id)  # the new map, cloud and graph, the old trajectory beside them
            self.job_text.content = self.change_text()
        finally:
            self.progress.visible = False
            self.optimise_button.disabled = False

    def change_text(self) -> str:
        """How far the last optimisation moved the trajectory (the graph's versions in the store,
        as GET .../graph/change gives them)."""
        from ..graph import trajectory_change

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

    def add_measure_point(self, xyz, where: str = "ground") -> dict | None:
        """One end of a measurement; with two, the distance. Returns the measurement when complete."""
        pts = self.measure_points
        if len(pts) >= 2:
            pts.clear()
        pts.append(np.asarray(xyz, np.float64))
        sc = self.server.scene
        sc.add_icosphere(f"/measure/{len(pts)}", radius=0.06, color=(230, 30, 30),
                         position=tuple(float(v) for v in xyz))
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
            span = self.save_measurement(self.span_name.value.strip(), actor="viewer")
            self.measure_text.content = f"saved span {span['name']}: {span['distance_3d_m']:.3f} m"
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

    def stop(self) -> None:
        self._stopped.set()
        self.server.stop()

    # -- following the store --------------------------------------------------------------------------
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
            except Exception as e:  # the next look may succeed; the operator sees why this one did not
                self.status.content = f"could not follow the store: {e}"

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
                if rid is not None and (self.scene is None or self.scene.recording_id == rid):
                    self.recording_select.options = tuple(str(i) for i in self.recording_ids())
                    self.show(rid)
                    return f"recording {rid} processed: shown"
                self.recording_select.options = tuple(str(i) for i in self.recording_ids())
                return f"recording {rid} processed"
            if self.scene is None:
                return None
            shown = self.candidate.value
            self.show(self.scene.recording_id)
            if shown.isdigit() and int(shown) in self._queue:
                self.select_candidate(int(shown))
            return f"recording {self.scene.recording_id} changed elsewhere: redrawn"


def _landmark_dict(lm: m.Landmark) -> dict:
    """A landmark's fields as the API's LandmarkOut gives them (what the viewer's callers read)."""
    return {"id": lm.id, "recording_id": lm.recording_id, "name": lm.name, "kind": lm.kind,
            "surveyed": edits.landmark_surveyed(lm), "x": lm.x, "y": lm.y, "deleted": lm.deleted,
            "created_by": lm.created_by, "created_at": lm.created_at,
            "observations": [{"node_index": o.node_index, "submap_index": o.submap_index, "x_local": o.x_local,
                              "y_local": o.y_local} for o in lm.observations]}
