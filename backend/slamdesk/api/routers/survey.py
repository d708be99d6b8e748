"""Survey accuracy: targets (clicked in the map, or imported with surveyed coordinates as control
or check points), spans between them with reference distances, and the accuracy report. Every
change is an event with who made it."""

from __future__ import annotations

from fastapi import APIRouter, Depends, status
from fastapi.responses import PlainTextResponse, Response
from sqlalchemy.orm import Session

from ... import edits
from ...errors import Conflict, NotFound
from ...jobs.products import survey_report
from ...store import Store
from ...store import models as m
from ...store import repo
from ...survey import read_references_csv, read_targets_csv, report_csv, report_html, report_pdf
from ..deps import get_session, get_store
from ..paging import Page, page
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


@router.get("/api/recordings/{recording_id}/targets", response_model=list[TargetOut])
def list_targets(recording_id: int, pg: Page = Depends(page), s: Session = Depends(get_session, scope="function")):
    _recording(s, recording_id)
    return _targets_out(s, recording_id, pg.of_query(s, repo.targets_query(recording_id)))


def _targets_out(s: Session, recording_id: int, rows: list[m.Target]) -> list[TargetOut]:
    pos = repo.target_positions(s, recording_id)
    return [_target_out(t, pos[t.id]) for t in rows]


@router.post("/api/recordings/{recording_id}/targets", response_model=TargetOut, status_code=status.HTTP_201_CREATED)
def create_target(recording_id: int, body: TargetCreate, s: Session = Depends(get_session, scope="function"),
                  actor: str = Depends(as_reviewer)):
    """A target clicked in the map (x, y, z in the map frame: it is anchored to the nearest node
    and follows the map), or surveyed only (located later with PATCH)."""
    t = edits.create_target(s, recording_id, body.name, actor, body.role, body.x, body.y, body.z, body.surveyed)
    return _target_out(t, repo.target_positions(s, recording_id)[t.id])


@router.post("/api/recordings/{recording_id}/targets/import", response_model=list[TargetOut])
def import_targets(recording_id: int, body: CsvImport, s: Session = Depends(get_session, scope="function"),
                   actor: str = Depends(as_reviewer)):
    """Surveyed targets from CSV (id,x,y,z[,role]): new names are added (not located in the map
    until clicked), known names get the new coordinates and role. All or nothing."""
    _recording(s, recording_id)
    edits.import_targets(s, recording_id, read_targets_csv(body.csv, body.role, body.name), body.name, actor)
    return _targets_out(s, recording_id, repo.targets(s, recording_id))


@router.patch("/api/targets/{target_id}", response_model=TargetOut)
def update_target(target_id: int, body: TargetUpdate, s: Session = Depends(get_session, scope="function"),
                  actor: str = Depends(as_reviewer)):
    """Rename, change the role, move (a new map position), or set / clear surveyed coordinates."""
    t = edits.update_target(s, target_id, actor, body.name, body.role, body.x, body.y, body.z, body.surveyed,
                            body.clear_surveyed)
    return _target_out(t, None if t.recording_id is None else repo.target_positions(s, t.recording_id)[t.id])


@router.delete("/api/targets/{target_id}", status_code=status.HTTP_204_NO_CONTENT)
def delete_target(target_id: int, s: Session = Depends(get_session, scope="function"), actor: str = Depends(as_reviewer)):
    """Delete a target and its spans (the event keeps everything that was deleted)."""
    edits.delete_target(s, target_id, actor)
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


@router.get("/api/recordings/{recording_id}/spans", response_model=list[SpanOut])
def list_spans(recording_id: int, pg: Page = Depends(page), s: Session = Depends(get_session, scope="function")):
    """Every span measured in the current map, with its error against the reference."""
    _recording(s, recording_id)
    return pg.of_list(_span_outs(s, recording_id))


@router.post("/api/recordings/{recording_id}/spans", response_model=SpanOut, status_code=status.HTTP_201_CREATED)
def create_span(recording_id: int, body: SpanCreate, s: Session = Depends(get_session, scope="function"),
                actor: str = Depends(as_reviewer)):
    row = edits.create_span(s, recording_id, body.a, body.b, actor, body.name, body.reference, body.reference_kind,
                            body.tolerance)
    return next(o for o in _span_outs(s, recording_id) if o.id == row.id)


@router.post("/api/recordings/{recording_id}/spans/import", response_model=list[SpanOut])
def import_spans(recording_id: int, body: CsvImport, s: Session = Depends(get_session, scope="function"),
                 actor: str = Depends(as_reviewer)):
    """Reference distances from CSV (a,b,distance[,kind[,tolerance]]): a span per row (an existing
    span between the same targets gets the new reference). All or nothing."""
    _recording(s, recording_id)
    edits.import_spans(s, recording_id, read_references_csv(body.csv, body.name), body.name, actor)
    return _span_outs(s, recording_id)


@router.patch("/api/spans/{span_id}", response_model=SpanOut)
def update_span(span_id: int, body: SpanUpdate, s: Session = Depends(get_session, scope="function"), actor: str = Depends(as_reviewer)):
    row = edits.update_span(s, span_id, actor, body.name, body.reference, body.clear_reference, body.reference_kind,
                            body.tolerance)
    if row.recording_id is None:
        raise Conflict(f"span {row.id} belongs to no recording: it has no measured distance")
    return next(o for o in _span_outs(s, row.recording_id) if o.id == row.id)


@router.delete("/api/spans/{span_id}", status_code=status.HTTP_204_NO_CONTENT)
def delete_span(span_id: int, s: Session = Depends(get_session, scope="function"), actor: str = Depends(as_reviewer)):
    edits.delete_span(s, span_id, actor)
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
