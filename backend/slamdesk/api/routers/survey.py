"""Survey accuracy: targets (clicked in the map, or imported with surveyed coordinates as control
or check points), spans between them with reference distances, and the accuracy report. Every
change is an event with who made it."""

from __future__ import annotations

import numpy as np
from fastapi import APIRouter, Depends, status
from fastapi.responses import PlainTextResponse, Response
from sqlalchemy import or_, select
from sqlalchemy.orm import Session

from ...errors import Conflict, InputError, NotFound
from ...jobs.products import survey_report
from ...store import Store
from ...store import models as m
from ...store import repo
from ...survey import anchor_point, read_references_csv, read_targets_csv, report_csv, report_html, report_pdf
from ..deps import get_session, get_store
from ..security import as_reviewer, as_viewer
from ..schemas import CsvImport, SpanCreate, SpanOut, SpanUpdate, TargetCreate, TargetOut, TargetUpdate

router = APIRouter(tags=["survey"], dependencies=[Depends(as_viewer)])


def _recording(s: Session, recording_id: int) -> m.Recording:
    return repo.get_or_404(s, m.Recording, recording_id)


def _target_out(t: m.Target, pos) -> TargetOut:
    return TargetOut(id=t.id, name=t.name, role=t.role, source=t.source, located=pos is not None,
                     x=None if pos is None else float(pos[0]), y=None if pos is None else float(pos[1]),
                     z=None if pos is None else float(pos[2]), node_index=t.node_index,
                     surveyed=None if t.surveyed_x is None else (t.surveyed_x, t.surveyed_y, t.surveyed_z or 0.0),
                     created_by=t.created_by)


def _locate(s: Session, t: m.Target, x: float, y: float, z: float) -> None:
    nodes = repo.load_nodes(s, t.recording_id)
    if not nodes:
        raise Conflict(f"recording {t.recording_id} has no map yet: a target cannot be placed before the slam stage")
    a = anchor_point((x, y, z), np.array([n.index for n in nodes]), np.stack([n.pose for n in nodes]))
    t.node_index, t.x_local, t.y_local, t.z = a.node_index, float(a.local_xy[0]), float(a.local_xy[1]), float(z)
    t.x, t.y = float(x), float(y)


def _unique_name(s: Session, project_id: int, name: str, exclude: int | None = None) -> None:
    q = select(m.Target.id).where(m.Target.project_id == project_id, m.Target.name == name)
    if exclude is not None:
        q = q.where(m.Target.id != exclude)
    if s.scalar(q) is not None:
        raise Conflict(f"a target named {name!r} exists in this project")


@router.get("/api/recordings/{recording_id}/targets", response_model=list[TargetOut])
def list_targets(recording_id: int, s: Session = Depends(get_session)):
    _recording(s, recording_id)
    pos = repo.target_positions(s, recording_id)
    rows = s.scalars(select(m.Target).where(m.Target.recording_id == recording_id).order_by(m.Target.id))
    return [_target_out(t, pos[t.id]) for t in rows]


@router.post("/api/recordings/{recording_id}/targets", response_model=TargetOut, status_code=status.HTTP_201_CREATED)
def create_target(recording_id: int, body: TargetCreate, s: Session = Depends(get_session),
                  actor: str = Depends(as_reviewer)):
    """A target clicked in the map (x, y, z in the map frame: it is anchored to the nearest node
    and follows the map), or surveyed only (located later with PATCH)."""
    rec = _recording(s, recording_id)
    if (body.x is None) != (body.y is None):
        raise InputError("target", "give both x and y, or neither", field="x" if body.x is None else "y")
    if body.role == "control" and body.surveyed is None:
        raise InputError("target", "a control point needs its surveyed coordinates", field="surveyed")
    _unique_name(s, rec.project_id, body.name)
    t = m.Target(project_id=rec.project_id, recording_id=recording_id, name=body.name, role=body.role,
                 source="click" if body.x is not None else "typed", x=body.x or 0.0, y=body.y or 0.0, z=body.z,
                 created_by=actor)
    if body.surveyed is not None:
        t.surveyed_x, t.surveyed_y, t.surveyed_z = body.surveyed
    if body.x is not None:
        _locate(s, t, body.x, body.y, body.z)
    s.add(t)
    s.flush()
    repo.log_event(s, actor, "create", "target", t.id, rec.project_id, name=t.name, role=t.role,
                   x=body.x, y=body.y, z=body.z, surveyed=body.surveyed)
    return _target_out(t, repo.target_positions(s, recording_id)[t.id])


@router.post("/api/recordings/{recording_id}/targets/import", response_model=list[TargetOut])
def import_targets(recording_id: int, body: CsvImport, s: Session = Depends(get_session),
                   actor: str = Depends(as_reviewer)):
    """Surveyed targets from CSV (id,x,y,z[,role]): new names are added (not located in the map
    until clicked), known names get the new coordinates and role. All or nothing."""
    rec = _recording(s, recording_id)
    rows = read_targets_csv(body.csv, body.role, body.name)
    for r in rows:
        t = s.scalar(select(m.Target).where(m.Target.project_id == rec.project_id, m.Target.name == r.name))
        if t is not None and t.recording_id != recording_id:
            raise Conflict(f"{body.name}: target {r.name!r} belongs to another recording of this project")
        if t is None:
            t = m.Target(project_id=rec.project_id, recording_id=recording_id, name=r.name, x=0.0, y=0.0, z=0.0,
                         created_by=actor)
            s.add(t)
        t.role, t.source = r.role, "import"
        t.surveyed_x, t.surveyed_y, t.surveyed_z = (float(v) for v in r.xyz)
    s.flush()
    repo.log_event(s, actor, "import", "target", None, rec.project_id, file=body.name, count=len(rows))
    return list_targets(recording_id, s)


@router.patch("/api/targets/{target_id}", response_model=TargetOut)
def update_target(target_id: int, body: TargetUpdate, s: Session = Depends(get_session),
                  actor: str = Depends(as_reviewer)):
    """Rename, change the role, move (a new map position), or set / clear surveyed coordinates."""
    t = repo.get_or_404(s, m.Target, target_id)
    before = {"name": t.name, "role": t.role, "node_index": t.node_index, "x_local": t.x_local,
              "y_local": t.y_local, "z": t.z, "surveyed": [t.surveyed_x, t.surveyed_y, t.surveyed_z]}
    if body.name is not None and body.name != t.name:
        _unique_name(s, t.project_id, body.name, exclude=t.id)
        t.name = body.name
    if body.clear_surveyed:
        t.surveyed_x = t.surveyed_y = t.surveyed_z = None
    if body.surveyed is not None:
        t.surveyed_x, t.surveyed_y, t.surveyed_z = body.surveyed
    if body.role is not None:
        t.role = body.role
    if t.role == "control" and t.surveyed_x is None:
        raise InputError(f"target {t.id}", "a control point needs its surveyed coordinates", field="surveyed")
    if (body.x is None) != (body.y is None):
        raise InputError(f"target {t.id}", "give both x and y to move it", field="x" if body.x is None else "y")
    if body.x is not None:
        _locate(s, t, body.x, body.y, t.z if body.z is None else body.z)
        t.source = "click"
    elif body.z is not None:
        t.z = body.z
    repo.log_event(s, actor, "update", "target", t.id, t.project_id, before=before,
                   after=body.model_dump(exclude_none=True))
    return _target_out(t, repo.target_positions(s, t.recording_id)[t.id])


@router.delete("/api/targets/{target_id}", status_code=status.HTTP_204_NO_CONTENT)
def delete_target(target_id: int, s: Session = Depends(get_session), actor: str = Depends(as_reviewer)):
    """Delete a target and its spans (the event keeps everything that was deleted)."""
    t = repo.get_or_404(s, m.Target, target_id)
    spans = list(s.scalars(select(m.Measurement).where(or_(m.Measurement.target_a == t.id,
                                                           m.Measurement.target_b == t.id))))
    repo.log_event(s, actor, "delete", "target", t.id, t.project_id, name=t.name, role=t.role,
                   node_index=t.node_index, x_local=t.x_local, y_local=t.y_local, z=t.z,
                   surveyed=[t.surveyed_x, t.surveyed_y, t.surveyed_z],
                   spans=[{"name": x.name, "a": x.target_a, "b": x.target_b, "reference": x.reference_distance}
                          for x in spans])
    for x in spans:
        s.delete(x)
    s.delete(t)
    return Response(status_code=status.HTTP_204_NO_CONTENT)


# -- spans ------------------------------------------------------------------------------------------

def _span_outs(s: Session, recording_id: int) -> list[SpanOut]:
    version = _graph_version(s, recording_id)
    return [SpanOut(id=row.id, name=res.name, target_a=res.target_a, target_b=res.target_b,
                    horizontal_m=res.horizontal_m, distance_3d_m=res.distance_3d_m, reference_m=res.reference_m,
                    reference_source=src, reference_kind=res.reference_kind, tolerance_m=res.tolerance_m,
                    error_m=res.error_m, error_pct=res.error_pct, passed=res.passed, graph_version=version,
                    weak_stretches=res.weak_stretches, verified_by_map=res.verified_by_map)
            for row, res, src in repo.span_results(s, recording_id)]


def _graph_version(s: Session, recording_id: int) -> int:
    try:
        return repo.latest_trajectory(s, recording_id)[0].version
    except NotFound:
        return 0


def _target_named(s: Session, recording_id: int, name: str, field: str) -> m.Target:
    t = s.scalar(select(m.Target).where(m.Target.recording_id == recording_id, m.Target.name == name))
    if t is None:
        raise InputError("span", f"no target named {name!r} in recording {recording_id}", field=field)
    return t


@router.get("/api/recordings/{recording_id}/spans", response_model=list[SpanOut])
def list_spans(recording_id: int, s: Session = Depends(get_session)):
    """Every span measured in the current map, with its error against the reference."""
    _recording(s, recording_id)
    return _span_outs(s, recording_id)


def _add_span(s: Session, rec: m.Recording, a: str, b: str, name: str, reference, kind: str, tolerance: float,
              actor: str) -> m.Measurement:
    if a == b:
        raise InputError("span", "a span needs two different targets", field="b")
    ta, tb = _target_named(s, rec.id, a, "a"), _target_named(s, rec.id, b, "b")
    row = m.Measurement(project_id=rec.project_id, recording_id=rec.id, name=name or f"{a}-{b}", target_a=ta.id,
                        target_b=tb.id, reference_distance=reference, reference_kind=kind, tolerance=tolerance,
                        created_by=actor)
    s.add(row)
    s.flush()
    repo.log_event(s, actor, "create", "span", row.id, rec.project_id, a=a, b=b, reference=reference, kind=kind)
    return row


@router.post("/api/recordings/{recording_id}/spans", response_model=SpanOut, status_code=status.HTTP_201_CREATED)
def create_span(recording_id: int, body: SpanCreate, s: Session = Depends(get_session),
                actor: str = Depends(as_reviewer)):
    rec = _recording(s, recording_id)
    row = _add_span(s, rec, body.a, body.b, body.name, body.reference, body.reference_kind, body.tolerance, actor)
    return next(o for o in _span_outs(s, recording_id) if o.id == row.id)


@router.post("/api/recordings/{recording_id}/spans/import", response_model=list[SpanOut])
def import_spans(recording_id: int, body: CsvImport, s: Session = Depends(get_session),
                 actor: str = Depends(as_reviewer)):
    """Reference distances from CSV (a,b,distance[,kind[,tolerance]]): a span per row (an existing
    span between the same targets gets the new reference). All or nothing."""
    rec = _recording(s, recording_id)
    rows = read_references_csv(body.csv, body.name)
    for a, b, dist, kind, tol in rows:
        ta, tb = _target_named(s, recording_id, a, "a"), _target_named(s, recording_id, b, "b")
        row = s.scalar(select(m.Measurement).where(m.Measurement.recording_id == recording_id, or_(
            (m.Measurement.target_a == ta.id) & (m.Measurement.target_b == tb.id),
            (m.Measurement.target_a == tb.id) & (m.Measurement.target_b == ta.id))))
        if row is None:
            _add_span(s, rec, a, b, "", dist, kind, tol, actor)
        else:
            row.reference_distance, row.reference_kind, row.tolerance = dist, kind, tol
    repo.log_event(s, actor, "import", "span", None, rec.project_id, file=body.name, count=len(rows))
    return _span_outs(s, recording_id)


@router.patch("/api/spans/{span_id}", response_model=SpanOut)
def update_span(span_id: int, body: SpanUpdate, s: Session = Depends(get_session), actor: str = Depends(as_reviewer)):
    row = repo.get_or_404(s, m.Measurement, span_id)
    before = {"name": row.name, "reference": row.reference_distance, "kind": row.reference_kind,
              "tolerance": row.tolerance}
    if body.name is not None:
        row.name = body.name
    if body.clear_reference:
        row.reference_distance = None
    if body.reference is not None:
        row.reference_distance = body.reference
    if body.reference_kind is not None:
        row.reference_kind = body.reference_kind
    if body.tolerance is not None:
        row.tolerance = body.tolerance
    repo.log_event(s, actor, "update", "span", row.id, row.project_id, before=before,
                   after=body.model_dump(exclude_none=True))
    s.flush()
    return next(o for o in _span_outs(s, row.recording_id) if o.id == row.id)


@router.delete("/api/spans/{span_id}", status_code=status.HTTP_204_NO_CONTENT)
def delete_span(span_id: int, s: Session = Depends(get_session), actor: str = Depends(as_reviewer)):
    row = repo.get_or_404(s, m.Measurement, span_id)
    repo.log_event(s, actor, "delete", "span", row.id, row.project_id, name=row.name, a=row.target_a, b=row.target_b,
                   reference=row.reference_distance, kind=row.reference_kind, tolerance=row.tolerance)
    s.delete(row)
    return Response(status_code=status.HTTP_204_NO_CONTENT)


# -- the report -------------------------------------------------------------------------------------

def _report(store: Store, recording_id: int):
    with store.session() as s:
        _recording(s, recording_id)
        cfg = repo.config_of_recording(s, recording_id)
    return survey_report(store, recording_id, cfg)


@router.get("/api/recordings/{recording_id}/report")
def report_json(recording_id: int, store: Store = Depends(get_store)) -> dict:
    """The accuracy report (Table I, the summary, loops, residuals) of the current graph version."""
    return _report(store, recording_id)[0]


@router.get("/api/recordings/{recording_id}/report.csv")
def report_as_csv(recording_id: int, store: Store = Depends(get_store)):
    """The spans as CSV (the measurement export), with the summary in comment lines."""
    text = report_csv(_report(store, recording_id)[0])
    return PlainTextResponse(text, media_type="text/csv", headers={
        "Content-Disposition": f'attachment; filename="recording-{recording_id}-spans.csv"'})


@router.get("/api/recordings/{recording_id}/report.html")
def report_as_html(recording_id: int, store: Store = Depends(get_store)):
    report, img = _report(store, recording_id)
    return Response(report_html(report, img), media_type="text/html")


@router.get("/api/recordings/{recording_id}/report.pdf")
def report_as_pdf(recording_id: int, store: Store = Depends(get_store)):
    """The same report as an A4 PDF."""
    report, img = _report(store, recording_id)
    return Response(report_pdf(report, img), media_type="application/pdf", headers={
        "Content-Disposition": f'attachment; filename="recording-{recording_id}-report.pdf"'})
