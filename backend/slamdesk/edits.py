"""What people change, in one place: a loop candidate decided, a weak stretch checked, a landmark
created, moved, surveyed, deleted or restored, a target and a span, a re-optimisation queued.

Plain functions over a session and plain values, used by the API's routers and the viewer alike
(both are thin adapters over them): each checks its input, writes, and logs an event with who
did it, in the caller's transaction, so a refused edit leaves the store as it was. A decision is
conditional on the status the reviewer saw: two reviewers cannot overwrite each other."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Iterable, Sequence

import numpy as np
from sqlalchemy.orm import Session

from . import se2
from .errors import Conflict, InputError
from .jobs import queue_reoptimisation  # noqa: F401  (an edit too: the decisions as they are now, re-optimised)
from .store import models as m
from .store import repo
from .store.models import utcnow
from .survey import anchor_point
from .survey.spans import REFERENCE_KINDS

LOOP_STATUSES = ("pending", "accepted", "rejected")
STRETCH_STATUSES = ("open", "checked")
TARGET_ROLES = ("control", "check", "clicked")
Point3 = tuple[float, float, float]


@dataclass(frozen=True)
class Observation:
    """Where a landmark was seen: a click at map (x, y) in a sub-map, or a position (x_local,
    y_local) in a node's frame."""

    submap_index: int | None = None
    x: float | None = None
    y: float | None = None
    node_index: int | None = None
    x_local: float | None = None
    y_local: float | None = None


def _one_of(where: str, field: str, value: str, allowed: Sequence[str]) -> None:
    if value not in allowed:
        raise InputError(where, f"must be one of {', '.join(allowed)}, got {value!r}", field=field)


# -- loop candidates and weak stretches -------------------------------------------------------------

def _decided_meanwhile(s: Session, model, what: str, row_id: int, expected: str) -> Conflict:
    """The conflict of a decision on a row someone else decided since the reviewer saw it."""
    s.rollback()
    row = repo.get_or_404(s, model, row_id)
    who = f" by {row.decided_by}" if row.decided_by else ""
    return Conflict(f"{what} {row_id} is {row.status}{who}, not {expected} as expected: reload it and decide again")


def _decision_of(row, text_field: str) -> dict:
    """What a decision replaces (who decided it before, when, why): what its undo puts back."""
    at = row.decided_at.isoformat() if row.decided_at is not None else None
    return {"previous_by": row.decided_by, "previous_at": at, f"previous_{text_field}": getattr(row, text_field)}


def decide_loop(s: Session, candidate_id: int, decision: str, actor: str, expected_status: str = "pending",
                reason: str = "") -> m.LoopCandidate:
    """Approve or reject a loop candidate that still has the status the reviewer saw."""
    cand = repo.get_or_404(s, m.LoopCandidate, candidate_id)
    _one_of("decision", "decision", decision, ("approve", "reject"))
    _one_of("decision", "expected_status", expected_status, LOOP_STATUSES)
    reason = reason.strip()
    if decision == "reject" and not reason:
        raise InputError("decision", "a rejection needs a reason", field="reason")
    new = "accepted" if decision == "approve" else "rejected"
    was = _decision_of(cand, "reason")
    if not repo.set_status_if(s, m.LoopCandidate, candidate_id, expected_status, status=new, decided_by=actor,
                              decided_at=utcnow(), reason=reason or None):
        raise _decided_meanwhile(s, m.LoopCandidate, "loop candidate", candidate_id, expected_status)
    repo.log_event(s, actor, decision, "loop_candidate", candidate_id, repo.project_of(s, cand.recording_id),
                   recording_id=cand.recording_id, reason=reason, previous=expected_status, **was)
    s.flush()
    s.refresh(cand)
    return cand


def decide_stretch(s: Session, stretch_id: int, status: str, actor: str, expected_status: str = "open",
                   note: str = "") -> m.WeakStretch:
    """Mark a weak stretch checked (tied down, or found harmless) or open again."""
    row = repo.get_or_404(s, m.WeakStretch, stretch_id)
    _one_of("decision", "status", status, STRETCH_STATUSES)
    _one_of("decision", "expected_status", expected_status, STRETCH_STATUSES)
    note = note.strip()
    was = _decision_of(row, "note")
    if not repo.set_status_if(s, m.WeakStretch, stretch_id, expected_status, status=status, decided_by=actor,
                              decided_at=utcnow(), note=note or None):
        raise _decided_meanwhile(s, m.WeakStretch, "weak stretch", stretch_id, expected_status)
    repo.log_event(s, actor, f"stretch_{status}", "weak_stretch", stretch_id, repo.project_of(s, row.recording_id),
                   recording_id=row.recording_id, note=note, previous=expected_status, **was)
    s.flush()
    s.refresh(row)
    return row


# -- landmarks ----------------------------------------------------------------------------------------

def _observation(s: Session, recording_id: int, o: Observation, k: int) -> m.Observation:
    """A click in a sub-map (map coordinates) becomes a position in the frame of that sub-map's
    node nearest to the click; or the position is given in a node's frame already."""
    where = f"observations[{k}]"
    if o.node_index is not None and o.x_local is not None and o.y_local is not None:
        node = repo.node_row(s, recording_id, o.node_index)
        if node is None:
            raise InputError(where, f"node {o.node_index} does not exist in recording {recording_id}", field="node_index")
        return m.Observation(node_index=node.index, submap_index=node.submap_index, x_local=float(o.x_local),
                             y_local=float(o.y_local))
    if o.submap_index is None or o.x is None or o.y is None:
        raise InputError(where, "needs submap_index, x and y (a click in a sub-map), or node_index, x_local "
                                "and y_local", field="observations")
    nodes = repo.node_rows(s, recording_id, o.submap_index)
    if not nodes:
        raise InputError(where, f"sub-map {o.submap_index} does not exist in recording {recording_id}",
                         field="submap_index")
    x, y = o.x, o.y
    node = min(nodes, key=lambda n: (n.x - x) ** 2 + (n.y - y) ** 2)
    local = se2.between([node.x, node.y, node.theta], [x, y, 0.0])
    return m.Observation(node_index=node.index, submap_index=o.submap_index, x_local=float(local[0]),
                         y_local=float(local[1]))


def observation_rows(s: Session, recording_id: int, obs: Iterable[Observation]) -> list[m.Observation]:
    out = [_observation(s, recording_id, o, k) for k, o in enumerate(obs)]
    if not out:
        raise InputError("observations", "a landmark needs at least one observation", field="observations")
    return out


def _set_surveyed(lm: m.Landmark, surveyed: Point3 | None) -> None:
    if surveyed is None:
        lm.kind, lm.surveyed_x, lm.surveyed_y, lm.surveyed_z = "virtual", None, None, None
    else:
        lm.kind = "control"
        lm.surveyed_x, lm.surveyed_y, lm.surveyed_z = (float(v) for v in surveyed)


def estimate_landmark(s: Session, lm: m.Landmark) -> None:
    """Until the next optimisation, the landmark is where its observations put it now."""
    pts = []
    for o in lm.observations:
        node = repo.node_row(s, lm.recording_id, o.node_index)
        if node is not None:
            pts.append(se2.compose([node.x, node.y, node.theta], [o.x_local, o.y_local, 0.0])[:2])
    if pts:
        mean = np.mean(pts, axis=0)
        lm.x, lm.y = float(mean[0]), float(mean[1])


def landmark_observations(lm: m.Landmark) -> list[Observation]:
    """A landmark's observations as they are stored (in their nodes' frames): what a move's undo
    puts back."""
    return [Observation(node_index=o.node_index, x_local=o.x_local, y_local=o.y_local) for o in lm.observations]


def landmark_surveyed(lm: m.Landmark) -> Point3 | None:
    if lm.surveyed_x is None or lm.surveyed_y is None:
        return None
    return lm.surveyed_x, lm.surveyed_y, lm.surveyed_z or 0.0


def _snapshot(lm: m.Landmark) -> dict:
    return {"name": lm.name, "kind": lm.kind, "surveyed": [lm.surveyed_x, lm.surveyed_y, lm.surveyed_z],
            "observations": [[o.node_index, o.x_local, o.y_local] for o in lm.observations]}


def create_landmark(s: Session, recording_id: int, observations: Sequence[Observation], actor: str,
                    name: str = "", surveyed: Point3 | None = None) -> m.Landmark:
    """A virtual landmark: the same feature clicked in two (or more) sub-maps; with surveyed
    coordinates, a control point."""
    repo.get_or_404(s, m.Recording, recording_id)
    obs = observation_rows(s, recording_id, observations)
    n = repo.last_landmark_id(s, recording_id)
    lm = m.Landmark(recording_id=recording_id, name=name.strip() or f"L{n + 1}", created_by=actor, observations=obs)
    _set_surveyed(lm, surveyed)
    s.add(lm)
    s.flush()
    estimate_landmark(s, lm)
    repo.log_event(s, actor, "create", "landmark", lm.id, repo.project_of(s, recording_id), recording_id=recording_id,
                   name=lm.name, observations=len(obs), control=surveyed is not None)
    return lm


def update_landmark(s: Session, landmark_id: int, actor: str, name: str | None = None,
                    surveyed: Point3 | None = None, clear_surveyed: bool = False,
                    observations: Sequence[Observation] | None = None) -> m.Landmark:
    """Rename, move (new observations), give surveyed coordinates (it becomes a control point)
    or clear them (virtual again)."""
    lm = repo.get_or_404(s, m.Landmark, landmark_id)
    if lm.deleted:
        raise Conflict(f"landmark {landmark_id} is deleted: restore it first")
    before = _snapshot(lm)
    if name is not None:
        lm.name = name
    if clear_surveyed:
        _set_surveyed(lm, None)
    elif surveyed is not None:
        _set_surveyed(lm, surveyed)
    if observations is not None:
        lm.observations = observation_rows(s, lm.recording_id, observations)
        s.flush()
        estimate_landmark(s, lm)
    repo.log_event(s, actor, "update", "landmark", lm.id, repo.project_of(s, lm.recording_id),
                   recording_id=lm.recording_id, name=lm.name, before=before)
    s.flush()
    return lm


def set_landmark_deleted(s: Session, landmark_id: int, deleted: bool, actor: str) -> m.Landmark:
    """Deleting only marks the landmark (restoring undoes it); the next optimisation leaves it out."""
    lm = repo.get_or_404(s, m.Landmark, landmark_id)
    lm.deleted = deleted
    repo.log_event(s, actor, "delete" if deleted else "restore", "landmark", lm.id,
                   repo.project_of(s, lm.recording_id), recording_id=lm.recording_id, name=lm.name)
    s.flush()
    return lm


# -- targets ------------------------------------------------------------------------------------------

def _locate(s: Session, t: m.Target, x: float, y: float, z: float) -> None:
    """Anchor a target clicked at map (x, y, z) to the nearest node: it follows the map."""
    if t.recording_id is None:
        raise Conflict(f"target {t.name} belongs to no recording: it cannot be placed in a map")
    nodes = repo.load_nodes(s, t.recording_id)
    if not nodes:
        raise Conflict(f"recording {t.recording_id} has no map yet: a target cannot be placed before the slam stage")
    a = anchor_point((x, y, z), np.array([n.index for n in nodes]), np.stack([n.pose for n in nodes]))
    t.node_index, t.x_local, t.y_local, t.z = a.node_index, float(a.local_xy[0]), float(a.local_xy[1]), float(z)
    t.x, t.y = float(x), float(y)


def _unique_name(s: Session, project_id: int, name: str, exclude: int | None = None) -> None:
    if repo.target_named(s, name, project_id=project_id, exclude=exclude) is not None:
        raise Conflict(f"a target named {name!r} exists in this project")


def create_target(s: Session, recording_id: int, name: str, actor: str, role: str = "clicked",
                  x: float | None = None, y: float | None = None, z: float = 0.0,
                  surveyed: Point3 | None = None) -> m.Target:
    """A target clicked in the map (x, y, z in the map frame: anchored to the nearest node), or
    surveyed only (located later with update_target)."""
    rec = repo.get_or_404(s, m.Recording, recording_id)
    _one_of("target", "role", role, TARGET_ROLES)
    if not name.strip():
        raise InputError("target", "needs a name", field="name")
    if (x is None) != (y is None):
        raise InputError("target", "give both x and y, or neither", field="x" if x is None else "y")
    if role == "control" and surveyed is None:
        raise InputError("target", "a control point needs its surveyed coordinates", field="surveyed")
    _unique_name(s, rec.project_id, name)
    t = m.Target(project_id=rec.project_id, recording_id=recording_id, name=name, role=role,
                 source="click" if x is not None else "typed", x=x or 0.0, y=y or 0.0, z=z, created_by=actor)
    if surveyed is not None:
        t.surveyed_x, t.surveyed_y, t.surveyed_z = (float(v) for v in surveyed)
    if x is not None and y is not None:
        _locate(s, t, x, y, z)
    s.add(t)
    s.flush()
    repo.log_event(s, actor, "create", "target", t.id, rec.project_id, recording_id=recording_id, name=t.name, role=t.role, x=x, y=y, z=z,
                   surveyed=None if surveyed is None else list(surveyed))
    return t


def import_targets(s: Session, recording_id: int, rows, file_name: str, actor: str) -> int:
    """Surveyed targets (survey.read_targets_csv's rows): new names are added (not located in
    the map until clicked), known names get the new coordinates and role. All or nothing."""
    rec = repo.get_or_404(s, m.Recording, recording_id)
    for r in rows:
        t = repo.target_named(s, r.name, project_id=rec.project_id)
        if t is not None and t.recording_id != recording_id:
            raise Conflict(f"{file_name}: target {r.name!r} belongs to another recording of this project")
        if t is None:
            t = m.Target(project_id=rec.project_id, recording_id=recording_id, name=r.name, x=0.0, y=0.0, z=0.0,
                         created_by=actor)
            s.add(t)
        t.role, t.source = r.role, "import"
        t.surveyed_x, t.surveyed_y, t.surveyed_z = (float(v) for v in r.xyz)
    s.flush()
    repo.log_event(s, actor, "import", "target", None, rec.project_id, recording_id=recording_id, file=file_name, count=len(rows))
    return len(rows)


def update_target(s: Session, target_id: int, actor: str, name: str | None = None, role: str | None = None,
                  x: float | None = None, y: float | None = None, z: float | None = None,
                  surveyed: Point3 | None = None, clear_surveyed: bool = False) -> m.Target:
    """Rename, change the role, move (a new map position), or set / clear surveyed coordinates."""
    t = repo.get_or_404(s, m.Target, target_id)
    before = {"name": t.name, "role": t.role, "node_index": t.node_index, "x_local": t.x_local,
              "y_local": t.y_local, "z": t.z, "surveyed": [t.surveyed_x, t.surveyed_y, t.surveyed_z]}
    if name is not None and name != t.name:
        if not name.strip():
            raise InputError(f"target {t.id}", "needs a name", field="name")
        _unique_name(s, t.project_id, name, exclude=t.id)
        t.name = name
    if clear_surveyed:
        t.surveyed_x = t.surveyed_y = t.surveyed_z = None
    if surveyed is not None:
        t.surveyed_x, t.surveyed_y, t.surveyed_z = (float(v) for v in surveyed)
    if role is not None:
        _one_of(f"target {t.id}", "role", role, TARGET_ROLES)
        t.role = role
    if t.role == "control" and t.surveyed_x is None:
        raise InputError(f"target {t.id}", "a control point needs its surveyed coordinates", field="surveyed")
    if (x is None) != (y is None):
        raise InputError(f"target {t.id}", "give both x and y to move it", field="x" if x is None else "y")
    if x is not None and y is not None:
        _locate(s, t, x, y, t.z if z is None else z)
        t.source = "click"
    elif z is not None:
        t.z = z
    after = {k: v for k, v in dict(name=name, role=role, x=x, y=y, z=z, clear_surveyed=clear_surveyed or None,
                                   surveyed=None if surveyed is None else list(surveyed)).items() if v is not None}
    repo.log_event(s, actor, "update", "target", t.id, t.project_id, recording_id=t.recording_id, before=before,
                   after=after)
    s.flush()
    return t


def delete_target(s: Session, target_id: int, actor: str) -> None:
    """Delete a target and its spans (the event keeps everything that was deleted)."""
    t = repo.get_or_404(s, m.Target, target_id)
    spans = repo.spans_of_target(s, t.id)
    repo.log_event(s, actor, "delete", "target", t.id, t.project_id, recording_id=t.recording_id, name=t.name,
                   role=t.role, source=t.source, created_by=t.created_by,
                   node_index=t.node_index, x_local=t.x_local, y_local=t.y_local, z=t.z,
                   surveyed=[t.surveyed_x, t.surveyed_y, t.surveyed_z],
                   spans=[_span_snapshot(x) for x in spans])
    for x in spans:
        s.delete(x)
    s.delete(t)
    s.flush()


# -- spans --------------------------------------------------------------------------------------------

def _span_snapshot(row: m.Measurement) -> dict:
    return {"id": row.id, "name": row.name, "a": row.target_a, "b": row.target_b, "reference": row.reference_distance,
            "kind": row.reference_kind, "tolerance": row.tolerance, "created_by": row.created_by}


def _target_of_span(s: Session, recording_id: int, name: str, field: str) -> m.Target:
    t = repo.target_named(s, name, recording_id=recording_id)
    if t is None:
        raise InputError("span", f"no target named {name!r} in recording {recording_id}", field=field)
    return t


def _check_reference(reference: float | None, kind: str | None, tolerance: float | None) -> None:
    if kind is not None:
        _one_of("span", "reference_kind", kind, REFERENCE_KINDS)
    if reference is not None and not reference > 0:
        raise InputError("span", f"a reference distance must be positive, got {reference}", field="reference")
    if tolerance is not None and not tolerance > 0:
        raise InputError("span", f"a tolerance must be positive, got {tolerance}", field="tolerance")


def create_span(s: Session, recording_id: int, a: str, b: str, actor: str, name: str = "",
                reference: float | None = None, kind: str = "3d", tolerance: float = 0.05) -> m.Measurement:
    """A span between two targets (by name), with a reference distance (none: from the targets'
    surveyed coordinates) and a tolerance."""
    rec = repo.get_or_404(s, m.Recording, recording_id)
    if a == b:
        raise InputError("span", "a span needs two different targets", field="b")
    _check_reference(reference, kind, tolerance)
    ta, tb = _target_of_span(s, rec.id, a, "a"), _target_of_span(s, rec.id, b, "b")
    row = m.Measurement(project_id=rec.project_id, recording_id=rec.id, name=name or f"{a}-{b}", target_a=ta.id,
                        target_b=tb.id, reference_distance=reference, reference_kind=kind, tolerance=tolerance,
                        created_by=actor)
    s.add(row)
    s.flush()
    repo.log_event(s, actor, "create", "span", row.id, rec.project_id, recording_id=rec.id, name=row.name, a=a, b=b, reference=reference, kind=kind)
    return row


def import_spans(s: Session, recording_id: int, rows, file_name: str, actor: str) -> int:
    """Reference distances (survey.read_references_csv's rows): a span per row, an existing span
    between the same targets gets the new reference. All or nothing."""
    rec = repo.get_or_404(s, m.Recording, recording_id)
    for a, b, dist, kind, tol in rows:
        ta, tb = _target_of_span(s, recording_id, a, "a"), _target_of_span(s, recording_id, b, "b")
        row = repo.span_between(s, recording_id, ta.id, tb.id)
        if row is None:
            create_span(s, recording_id, a, b, actor, "", dist, kind, tol)
        else:
            _check_reference(dist, kind, tol)
            row.reference_distance, row.reference_kind, row.tolerance = dist, kind, tol
    repo.log_event(s, actor, "import", "span", None, rec.project_id, recording_id=recording_id, file=file_name, count=len(rows))
    s.flush()
    return len(rows)


def update_span(s: Session, span_id: int, actor: str, name: str | None = None, reference: float | None = None,
                clear_reference: bool = False, kind: str | None = None,
                tolerance: float | None = None) -> m.Measurement:
    row = repo.get_or_404(s, m.Measurement, span_id)
    _check_reference(reference, kind, tolerance)
    before = {"name": row.name, "reference": row.reference_distance, "kind": row.reference_kind,
              "tolerance": row.tolerance}
    if name is not None:
        row.name = name
    if clear_reference:
        row.reference_distance = None
    if reference is not None:
        row.reference_distance = reference
    if kind is not None:
        row.reference_kind = kind
    if tolerance is not None:
        row.tolerance = tolerance
    after = {k: v for k, v in dict(name=name, reference=reference, clear_reference=clear_reference or None,
                                   reference_kind=kind, tolerance=tolerance).items() if v is not None}
    repo.log_event(s, actor, "update", "span", row.id, row.project_id, recording_id=row.recording_id, before=before,
                   after=after)
    s.flush()
    return row


def delete_span(s: Session, span_id: int, actor: str) -> None:
    row = repo.get_or_404(s, m.Measurement, span_id)
    repo.log_event(s, actor, "delete", "span", row.id, row.project_id, recording_id=row.recording_id,
                   **_span_snapshot(row))
    s.delete(row)
    s.flush()
