"""The viser viewer: the map, the graph, the targets and the coloured cloud of a recording, with
layers to toggle, a top-down view, and a measure tool (two clicks on the cloud or the ground,
3D and horizontal distance, saved as a span between two targets). It reads the same store as
the API and writes through the same survey functions; it computes no SLAM."""

from __future__ import annotations

import threading

import numpy as np
from sqlalchemy import select

from ..errors import NotFound
from ..jobs.stages import cached_recording
from ..store import Store
from ..store import models as m
from ..store.models import utcnow
from .scene import EDGE_COLOURS, SceneData, load_scene, pick

LAYERS = ("sub-maps", "trajectory", "nodes", "odometry", "accepted loops", "pending loops", "rejected loops",
          "landmarks", "targets", "cameras", "cloud")


class MapViewer:
    def __init__(self, store: Store, host: str = "127.0.0.1", port: int = 8080, max_cloud_points: int = 200_000):
        import viser

        self.store = store
        self.max_cloud_points = max_cloud_points
        self.server = viser.ViserServer(host=host, port=port, label="slamdesk viewer", verbose=False)
        self.scene: SceneData | None = None
        self.handles: dict[str, list] = {k: [] for k in LAYERS}
        self.measure_points: list[np.ndarray] = []
        self._queue: dict[int, str] = {}  # the review queue: candidate id -> the status shown
        self._lock = threading.Lock()
        self._build_gui()
        self.server.scene.on_click()(self._on_click)
        ids = self.recording_ids()
        if ids:
            self.show(ids[-1])

    @property
    def port(self) -> int:
        return self.server.get_port()  # the truth: viser takes the next port if the one asked for is busy

    def recording_ids(self) -> list[int]:
        with self.store.session() as s:
            return list(s.scalars(select(m.Recording.id).order_by(m.Recording.id)))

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

    # -- the scene --------------------------------------------------------------------------------------
    def show(self, recording_id: int) -> None:
        """(Re)build the scene of a recording from the store as it is now (a recording still in
        its first job has no map yet: the status line says so)."""
        try:
            self._show(recording_id)
        except NotFound as e:
            self.status.content = f"{e}. Press Refresh when its job has finished."
            return
        self.load_queue()

    def _show(self, recording_id: int) -> None:
        with self._lock:
            sc = self.server.scene
            for hs in self.handles.values():
                for h in hs:
                    h.remove()
            self.handles = {k: [] for k in LAYERS}
            scene = load_scene(self.store, recording_id, self.max_cloud_points)
            self.scene = scene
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
            for name, xyz in scene.landmarks:
                self._marker("landmarks", f"/landmarks/{name}", xyz, (160, 0, 160), name)
            for name, role, xyz in scene.targets:
                colour = {"control": (200, 30, 30), "check": (240, 120, 0)}.get(role, (30, 30, 200))
                self._marker("targets", f"/targets/{name}", xyz, colour, name)
            if len(scene.cameras):
                self.handles["cameras"].append(sc.add_point_cloud(
                    "/cameras", scene.cameras.astype(np.float32), (250, 200, 0), point_size=0.06, precision="float32"))
            if scene.cloud_points is not None:
                self.handles["cloud"].append(sc.add_point_cloud(
                    "/cloud", scene.cloud_points, scene.cloud_colours, point_size=0.02, precision="float32",
                    position=tuple(float(v) for v in scene.cloud_origin)))
            for k in LAYERS:
                self._set_visible(k)
            self.server.scene.add_line_segments("/review/edge", np.zeros((0, 2, 3)), (230, 0, 230))
            shown = 0 if scene.cloud_points is None else len(scene.cloud_points)
            self.status.content = (f"Recording {recording_id}, graph version {scene.graph_version}: "
                                   f"{len(scene.submaps)} sub-maps, {len(scene.nodes)} nodes, "
                                   f"{sum(len(v) for k, v in scene.edges.items() if k != 'odometry')} loops, "
                                   f"cloud {shown:,} of {scene.cloud_total:,} points")

    def _marker(self, layer: str, name: str, xyz, colour, label: str) -> None:
        sc = self.server.scene
        p = tuple(float(v) for v in xyz)
        self.handles[layer].append(sc.add_icosphere(name, radius=0.08, color=colour, position=p))
        self.handles[layer].append(sc.add_label(name + "/label", label, position=(0.0, 0.0, 0.15)))

    # -- loop review ------------------------------------------------------------------------------------
    def load_queue(self) -> list[int]:
        """The candidates of the current recording under the filter (by id), the first shown."""
        if self.scene is None:
            return []
        q = select(m.LoopCandidate.id, m.LoopCandidate.status).where(
            m.LoopCandidate.recording_id == self.scene.recording_id)
        if self.queue_filter.value != "all":
            q = q.where(m.LoopCandidate.status == self.queue_filter.value)
        with self.store.session() as s:
            self._queue = dict(s.execute(q.order_by(m.LoopCandidate.id)).all())  # id -> the status shown
        ids = [str(i) for i in self._queue] or ["-"]
        self.candidate.options = tuple(ids)
        self.candidate.value = ids[0]
        self.select_candidate()
        return list(self._queue)

    def select_candidate(self, candidate_id: int | None = None) -> None:
        """Show a candidate: its scores, both scans before and after the match, both camera
        images, its edge on the map."""
        from ..loops.overlay import end_image, overlay_image, relative, scan_in_base
        from ..store import repo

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
        try:
            self.decide(decision, self.reason.value)
        except Exception as e:  # the operator sees why, and nothing changed
            self.candidate_text.content = f"could not {decision}: {e}"

    def decide(self, decision: str, reason: str = "") -> dict:
        """Approve or reject the shown candidate through the API's function (the status shown is
        the one expected: a candidate decided meanwhile by someone else is a conflict)."""
        from ..api.routers.review import decide
        from ..api.schemas import Decision

        cid = int(self.candidate.value)
        expected = self._queue[cid]
        actor = self.reviewer.value.strip() or "viewer"
        with self.store.session() as s:
            out = decide(cid, Decision(decision=decision, reason=reason, expected_status=expected), s, actor)
            result = {"id": out.id, "status": out.status, "decided_by": out.decided_by}
        self.reason.value = ""
        self.load_queue()
        return result

    # -- measuring --------------------------------------------------------------------------------------
    def _on_click(self, event) -> None:
        if not self.measure_on.value or self.scene is None:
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
        from ..api.routers.survey import create_span, create_target
        from ..api.schemas import SpanCreate, TargetCreate

        if self.scene is None or len(self.measure_points) != 2:
            raise ValueError("measure two points first")
        rid = self.scene.recording_id
        base = name or f"span {utcnow():%Y-%m-%d %H:%M:%S}"
        with self.store.session() as s:
            ends = [create_target(rid, TargetCreate(name=f"{base} {end}", role="clicked", x=float(p[0]),
                                                    y=float(p[1]), z=float(p[2])), s, actor)
                    for end, p in zip("AB", self.measure_points)]
            out = create_span(rid, SpanCreate(a=ends[0].name, b=ends[1].name, name=base), s, actor)
            return out.model_dump()

    def stop(self) -> None:
        self.server.stop()
