"""The review-and-correct workflow: loop candidates and their decisions, virtual landmarks and
control points, the pose graph, re-optimisation. Every change is logged as an event with who
made it; decisions are conditional updates, so two reviewers cannot overwrite each other."""

from __future__ import annotations

import cv2
import numpy as np
from fastapi import APIRouter, Depends, Query, Request, status
from fastapi.responses import FileResponse, Response
from sqlalchemy.orm import Session

from ... import edits, undo
from ...errors import InputError, NotFound
from ...store.recordings import cached_recording
from ...export.occupancy import occupancy_image
from ...graph import trajectory_change
from ...graph.change import change_image
from ...loops.overlay import end_image, overlay_image, relative, scan_in_base
from ...store import Store
from ...store import models as m
from ...store import repo
from ..deps import get_session, get_store
from ..paging import Page, page
from ..security import as_reviewer, as_viewer
from .recordings import map_raster
from ...slam.uncertainty import REASONS
from ..schemas import (Decision, GraphEdgeOut, GraphNodeOut, GraphOut, JobOut, LandmarkCreate, LandmarkOut,
                       GraphChangeOut, LandmarkUpdate, LoopCandidateOut, StretchDecision, SubmapOut, UndoDone,
                       UndoOut, UndoRequest, WeakStretchOut)

router = APIRouter(tags=["review"], dependencies=[Depends(as_viewer)])


# -- loop candidates ------------------------------------------------------------------------------

@router.get("/api/recordings/{recording_id}/loops", response_model=list[LoopCandidateOut])
def list_loops(recording_id: int, status_: str | None = Query(None, alias="status"), method: str | None = None,
               pg: Page = Depends(page), s: Session = Depends(get_session, scope="function")):
    """The recording's loop candidates, pending first (the review queue), then by id.
    Filter with ?status=pending|accepted|rejected and ?method=lidar|visual|manual."""
    repo.get_or_404(s, m.Recording, recording_id)
    if status_ is not None and status_ not in edits.LOOP_STATUSES:
        raise InputError("status", f"must be one of {', '.join(edits.LOOP_STATUSES)}, got {status_!r}", field="status")
    return pg.of_query(s, repo.loop_candidates_query(recording_id, status_, method, pending_first=True))


@router.get("/api/loops/{candidate_id}", response_model=LoopCandidateOut)
def get_loop(candidate_id: int, s: Session = Depends(get_session, scope="function")):
    return repo.get_or_404(s, m.LoopCandidate, candidate_id)


@router.get("/api/loops/{candidate_id}/image/{side}")
def loop_image(candidate_id: int, side: str, request: Request, store: Store = Depends(get_store),
               width: int | None = Query(None, ge=16, le=4096, description="a thumbnail this wide")):
    """The camera image of either end of a candidate (side a or b), for the reviewer: the matched
    image of a visual candidate, else the one nearest in time to the node. Tagged with the image
    file it came from (name, size, time) and the width: a reloaded page revalidates and gets 304,
    not a new thumbnail."""
    if side not in ("a", "b"):
        raise NotFound(f"no side {side!r}: a or b")
    with store.session() as s:
        cand = repo.get_or_404(s, m.LoopCandidate, candidate_id)
        node_index = cand.node_a if side == "a" else cand.node_b
        node = repo.node_row(s, cand.recording_id, node_index)
        evidence, image = dict(cand.evidence), cand.evidence.get(f"image_{side}")
        rid = cand.recording_id
    rec = cached_recording(store, rid)
    if not rec.cameras or not rec.cameras[0].image_paths:
        raise NotFound(f"recording {rid} has no camera images")
    cam = rec.cameras[0]
    if image is None and node is None:
        raise NotFound(f"node {node_index} of loop candidate {candidate_id} no longer exists")
    image = end_image(cam, evidence, side, node.timestamp if node is not None else 0.0)
    path = cam.image_paths[int(image)]
    st = path.stat()
    etag = f'"{path.name}-{st.st_size}-{st.st_mtime_ns}-{width or 0}"'
    cache = {"ETag": etag, "Cache-Control": "private, no-cache"}
    if request.headers.get("if-none-match") == etag:
        return Response(status_code=status.HTTP_304_NOT_MODIFIED, headers=cache)
    if width is not None:
        img = cv2.imread(str(path), cv2.IMREAD_COLOR)
        if img is None:
            raise NotFound(f"{path.name} cannot be read as an image")
        img = cv2.resize(img, (width, max(1, round(width * img.shape[0] / img.shape[1]))), interpolation=cv2.INTER_AREA)
        return Response(cv2.imencode(".jpg", img, [cv2.IMWRITE_JPEG_QUALITY, 85])[1].tobytes(), media_type="image/jpeg",
                        headers=cache)
    return FileResponse(path, media_type="image/jpeg" if path.suffix.lower() in (".jpg", ".jpeg") else "image/png",
                        headers=cache)


@router.get("/api/loops/{candidate_id}/overlay.png")
def loop_overlay(candidate_id: int, store: Store = Depends(get_store)):
    """Both scans of a candidate overlaid in the first node's frame: before (the graph's current
    estimate) and after (the candidate's relative pose). Red: node a, blue: node b."""
    with store.session() as s:
        cand = repo.get_or_404(s, m.LoopCandidate, candidate_id)
        nodes = {n.index: n for n in repo.load_nodes(s, cand.recording_id)}
        rid, delta = cand.recording_id, np.array([cand.dx, cand.dy, cand.dtheta])
        a, b = nodes.get(cand.node_a), nodes.get(cand.node_b)
    if a is None or b is None:
        raise NotFound(f"the nodes of loop candidate {candidate_id} no longer exist")
    h = cached_recording(store, rid).horizontal
    img = overlay_image(scan_in_base(h, a.scan_index), scan_in_base(h, b.scan_index), relative(a.pose, b.pose), delta)
    ok, png = cv2.imencode(".png", img)
    return Response(png.tobytes(), media_type="image/png")


@router.post("/api/loops/{candidate_id}/decision", response_model=LoopCandidateOut)
def decide(candidate_id: int, body: Decision, s: Session = Depends(get_session, scope="function"), actor: str = Depends(as_reviewer)):
    """Approve or reject. The candidate must still have the status the reviewer saw
    (`expected_status`); if someone else decided it meanwhile the answer is 409 and nothing changes."""
    return edits.decide_loop(s, candidate_id, body.decision, actor, body.expected_status, body.reason)


# -- weak stretches: where the map is unsure ----------------------------------------------------------

def _stretch_out(row: m.WeakStretch, path_xy: np.ndarray | None) -> WeakStretchOut:
    path = [] if path_xy is None else [[round(float(x), 3), round(float(y), 3)] for x, y in path_xy]
    if row.reasons == ["unconstrained"] and row.direction_deg is not None:
        advice = (f"the scans leave the position along {row.direction_deg:.0f} degrees unfixed over {row.length_m:.1f} m: "
                  "place a landmark seen from both ends of it, or a control point inside it, then re-optimise")
    else:
        advice = ("the map may be distorted here: place a landmark or a control point in this stretch and check "
                  "the spans that cross it, then re-optimise")
    return WeakStretchOut(
        id=row.id, recording_id=row.recording_id, first_scan=row.first_scan, last_scan=row.last_scan,
        reasons=list(row.reasons), explanation=[REASONS.get(r, r) for r in row.reasons], length_m=row.length_m,
        direction_deg=row.direction_deg, information=row.information, failed_fraction=row.failed_fraction,
        spread_m=row.spread_m, status=row.status, decided_by=row.decided_by, decided_at=row.decided_at,
        note=row.note, advice=advice, path=path)


@router.get("/api/recordings/{recording_id}/weak-stretches", response_model=list[WeakStretchOut])
def list_weak_stretches(recording_id: int, pg: Page = Depends(page), s: Session = Depends(get_session, scope="function")):
    """The stretches the scans did not fix (open ones first, then along the trajectory), each
    with its path in the current map and what to do about it: the review queue's second kind of item."""
    repo.get_or_404(s, m.Recording, recording_id)
    paths = _stretch_paths(s, recording_id)
    return pg.of_list(sorted((_stretch_out(r, paths.get(r.id)) for r in repo.load_weak_stretches(s, recording_id)),
                             key=lambda w: (w.status != "open", w.first_scan)))


def _stretch_paths(s: Session, recording_id: int) -> dict[int, np.ndarray]:
    try:
        return {p.id: p.path for p in repo.stretch_paths(s, recording_id, include_checked=True)}
    except NotFound:  # no trajectory yet
        return {}


@router.post("/api/weak-stretches/{stretch_id}/decision", response_model=WeakStretchOut)
def decide_weak_stretch(stretch_id: int, body: StretchDecision, s: Session = Depends(get_session, scope="function"),
                        actor: str = Depends(as_reviewer)):
    """Mark a stretch checked (tied down by a landmark or control point, or found harmless) or
    open again. Conditional on the status the reviewer saw: 409 if it changed meanwhile."""
    row = edits.decide_stretch(s, stretch_id, body.status, actor, body.expected_status, body.note)
    return _stretch_out(row, _stretch_paths(s, row.recording_id).get(row.id))


# -- landmarks ------------------------------------------------------------------------------------

def _observations(obs) -> list[edits.Observation]:
    return [edits.Observation(**o.model_dump()) for o in obs]


@router.get("/api/recordings/{recording_id}/landmarks", response_model=list[LandmarkOut])
def list_landmarks(recording_id: int, include_deleted: bool = False, pg: Page = Depends(page),
                   s: Session = Depends(get_session, scope="function")):
    repo.get_or_404(s, m.Recording, recording_id)
    return pg.of_query(s, repo.landmarks_query(recording_id, include_deleted))


@router.post("/api/recordings/{recording_id}/landmarks", response_model=LandmarkOut,
             status_code=status.HTTP_201_CREATED)
def create_landmark(recording_id: int, body: LandmarkCreate, s: Session = Depends(get_session, scope="function"),
                    actor: str = Depends(as_reviewer)):
    """A virtual landmark: the same feature clicked in two (or more) sub-maps."""
    return edits.create_landmark(s, recording_id, _observations(body.observations), actor, body.name, body.surveyed)


@router.patch("/api/landmarks/{landmark_id}", response_model=LandmarkOut)
def update_landmark(landmark_id: int, body: LandmarkUpdate, s: Session = Depends(get_session, scope="function"),
                    actor: str = Depends(as_reviewer)):
    """Rename, move (new observations), type in surveyed coordinates (it becomes a control point)."""
    obs = None if body.observations is None else _observations(body.observations)
    return edits.update_landmark(s, landmark_id, actor, body.name, body.surveyed, body.clear_surveyed, obs)


@router.delete("/api/landmarks/{landmark_id}", response_model=LandmarkOut)
def delete_landmark(landmark_id: int, s: Session = Depends(get_session, scope="function"), actor: str = Depends(as_reviewer)):
    """Deleting only marks the landmark (undo: POST .../restore); the next optimisation leaves it out."""
    return edits.set_landmark_deleted(s, landmark_id, True, actor)


@router.post("/api/landmarks/{landmark_id}/restore", response_model=LandmarkOut)
def restore_landmark(landmark_id: int, s: Session = Depends(get_session, scope="function"), actor: str = Depends(as_reviewer)):
    return edits.set_landmark_deleted(s, landmark_id, False, actor)


# -- one undo for every edit ----------------------------------------------------------------------

def _undo_out(todo: undo.Undoable | None) -> UndoOut:
    return UndoOut() if todo is None else UndoOut(event_id=todo.event_id, label=todo.label)


@router.get("/api/recordings/{recording_id}/undo", response_model=UndoOut)
def next_undo(recording_id: int, s: Session = Depends(get_session, scope="function"), who=Depends(as_viewer)):
    """What the signed-in person's undo would take back on this recording: their newest edit
    (a decision, a landmark, a target, a span), made in the dashboard or in the viewer."""
    return _undo_out(undo.last_undoable(s, recording_id, who.name))


@router.post("/api/recordings/{recording_id}/undo", response_model=UndoDone)
def undo_edit(recording_id: int, body: UndoRequest, s: Session = Depends(get_session, scope="function"),
              actor: str = Depends(as_reviewer)):
    """Take back that edit. 409 (nothing changed) where it is not the one the button showed, or
    someone changed the same thing since."""
    done = undo.undo_last(s, recording_id, actor, body.expected_event_id)
    return UndoDone(undone=done.label, next=_undo_out(undo.last_undoable(s, recording_id, actor)))


# -- sub-maps, for placing landmarks --------------------------------------------------------------

@router.get("/api/recordings/{recording_id}/submaps", response_model=list[SubmapOut])
def list_submaps(recording_id: int, pg: Page = Depends(page), s: Session = Depends(get_session, scope="function")):
    """Each sub-map's image geometry: pixel (col, row) of its PNG is at map x = origin_x +
    (col + 0.5) resolution, y = origin_y + (height - row - 0.5) resolution."""
    repo.get_or_404(s, m.Recording, recording_id)
    out = []
    for row in pg.of_query(s, repo.submaps_query(recording_id)):
        i0, j0, i1, j1 = row.bounds
        half = row.grid_size // 2
        out.append({"index": row.index, "first_scan": row.first_scan, "last_scan": row.last_scan,
                    "anchor_node": row.anchor_node, "version": row.version, "resolution": row.resolution,
                    "origin": [(i0 - half) * row.resolution, (j0 - half) * row.resolution],
                    "width": i1 - i0 + 1, "height": j1 - j0 + 1})
    return out


@router.get("/api/recordings/{recording_id}/submaps/{index}.png")
def submap_image(recording_id: int, index: int, store: Store = Depends(get_store)):
    """One sub-map as a PNG at full resolution (occupied black, free white, unknown grey)."""
    with store.session() as s:
        repo.get_or_404(s, m.Recording, recording_id)
        cfg = repo.config_of_recording(s, recording_id)
        sm = next(iter(repo.load_submaps(s, recording_id, index)), None)
    if sm is None:
        raise NotFound(f"recording {recording_id} has no sub-map {index}")
    img, _ = occupancy_image(sm.grid, cfg.map.occupied_threshold)
    ok, png = cv2.imencode(".png", img)
    return Response(png.tobytes(), media_type="image/png")


# -- the graph and its re-optimisation ------------------------------------------------------------

@router.get("/api/recordings/{recording_id}/graph", response_model=GraphOut)
def get_graph(recording_id: int, s: Session = Depends(get_session, scope="function")):
    repo.get_or_404(s, m.Recording, recording_id)
    traj, _, _ = repo.latest_trajectory(s, recording_id)
    nodes, edges = repo.node_rows(s, recording_id), repo.edge_rows(s, recording_id)
    return GraphOut(recording_id=recording_id, version=traj.version,
                    nodes=[GraphNodeOut(index=n.index, scan_index=n.scan_index, timestamp=n.timestamp, x=n.x, y=n.y,
                                        theta=n.theta, submap_index=n.submap_index) for n in nodes],
                    edges=[GraphEdgeOut(kind=e.kind, node_from=e.node_from, node_to=e.node_to, residual=e.residual,
                                        loop_candidate_id=e.loop_candidate_id) for e in edges])


def _change(s: Session, recording_id: int, before: int | None, after: int | None):
    repo.get_or_404(s, m.Recording, recording_id)
    row_a, t_a, p_a = repo.trajectory_version(s, recording_id, after)
    row_b, t_b, p_b = repo.trajectory_version(s, recording_id, before, below=None if before is not None else row_a.version)
    return row_b.version, row_a.version, trajectory_change(t_b, p_b, t_a, p_a)


@router.get("/api/recordings/{recording_id}/graph/change", response_model=GraphChangeOut)
def graph_change(recording_id: int, before: int | None = None, after: int | None = None,
                 s: Session = Depends(get_session, scope="function")):
    """How far the trajectory moved between two graph versions (by default the latest and the
    one before it): mean, 95th percentile and largest displacement, and where."""
    v_before, v_after, change = _change(s, recording_id, before, after)
    return {"recording_id": recording_id, "before_version": v_before, "after_version": v_after, **change.summary()}


@router.get("/api/recordings/{recording_id}/graph/change.png")
def graph_change_image(recording_id: int, before: int | None = None, after: int | None = None, max_px: int = 1600,
                       store: Store = Depends(get_store)):
    """The map with the trajectory before (orange) and after (blue) and where it moved most."""
    with store.session() as s:
        _, _, change = _change(s, recording_id, before, after)
    grey, origin, res = map_raster(store, recording_id, max_px)
    ok, png = cv2.imencode(".png", change_image(grey, origin, res, change))
    return Response(png.tobytes(), media_type="image/png")


@router.post("/api/recordings/{recording_id}/optimise", response_model=JobOut, status_code=status.HTTP_202_ACCEPTED)
def reoptimise(recording_id: int, request: Request, store: Store = Depends(get_store),
               actor: str = Depends(as_reviewer)):
    """Re-optimise the graph with the decisions and landmarks as they are now (a job)."""
    job_id = edits.queue_reoptimisation(store, recording_id, actor)
    request.app.state.wake_worker()
    with store.session() as s:
        return JobOut.model_validate(s.get(m.Job, job_id))
