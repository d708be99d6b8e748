"""One undo for every edit, wherever it was made: the event log is the undo stack.

Each edit in `edits` logs an event with what it replaced; undoing reads a person's newest edit
on a recording that is not undone yet, puts back what it replaced and logs an "undo" event that
names it. So the dashboard and the viewer share one history per person and recording, and it
survives a reload or a restart. An undo is refused (409, nothing changed) where someone changed
the same thing since; an import is not undone (it may have touched many rows) and stops the walk
back, so an undo never reaches past it to an older edit the person no longer has in mind."""

from __future__ import annotations

from dataclasses import dataclass
from datetime import datetime

from sqlalchemy.orm import Session

from . import edits, se2
from .errors import Conflict
from .store import models as m
from .store import repo

# How far back a person's history is read: far more edits than anyone undoes in a row.
HISTORY = 500

_STATUS_OF = {"approve": "accepted", "reject": "rejected", "stretch_open": "open", "stretch_checked": "checked"}


@dataclass(frozen=True)
class Undoable:
    event_id: int
    label: str  # what the undo button says it will undo, e.g. "approval of loop 12"


def _label(e: m.Event) -> str:
    d = e.details or {}
    name = d.get("name") or (d.get("before") or {}).get("name")
    if e.entity == "loop_candidate":
        return f"{'approval' if e.action == 'approve' else 'rejection'} of loop {e.entity_id}"
    if e.entity == "weak_stretch":
        return f"{'check' if e.action == 'stretch_checked' else 'reopening'} of stretch {e.entity_id}"
    what = {"landmark": "landmark", "target": "target", "span": "span"}[e.entity]
    noun = {"create": "new", "update": "change of", "delete": "deletion of", "restore": "restoring of"}[e.action]
    return f"{noun} {what} {name or e.entity_id}"


def _history(s: Session, recording_id: int, actor: str):
    """The person's events on the recording, newest first, the ids their undos name, and where
    an undone deletion brought a row back under a new id (the old one was taken meanwhile)."""
    events = [e for e in repo.events_by(s, repo.project_of(s, recording_id), actor, HISTORY)
              if (e.details or {}).get("recording_id") == recording_id]
    undone = {e.details.get("undoes") for e in events if e.action == "undo"}
    moved = {(entity, old): new for e in reversed(events) if e.action == "undo"
             for entity, old, new in e.details.get("restored", [])}
    return events, undone, moved


def _newest(events: list[m.Event], undone: set) -> m.Event | None:
    """The newest edit not undone yet; None where there is none or an import stands first."""
    for e in events:
        if e.action == "undo" or e.id in undone:
            continue
        return None if e.action == "import" or e.entity not in _UNDO else e
    return None


def last_undoable(s: Session, recording_id: int, actor: str) -> Undoable | None:
    """The edit an undo would take back now, or None (nothing, or an import stands in the way)."""
    events, undone, _ = _history(s, recording_id, actor)
    e = _newest(events, undone)
    return None if e is None else Undoable(e.id, _label(e))


def undo_last(s: Session, recording_id: int, actor: str, expected_event_id: int | None = None) -> Undoable:
    """Undo the person's newest edit on the recording. With `expected_event_id` (what the button
    showed), a different newest edit (one made in another window meanwhile) is a conflict."""
    events, undone, moved = _history(s, recording_id, actor)
    e = _newest(events, undone)
    if e is None:
        raise Conflict(f"nothing of {actor}'s on recording {recording_id} can be undone")
    todo = Undoable(e.id, _label(e))
    if expected_event_id is not None and todo.event_id != expected_event_id:
        raise Conflict(f"the newest edit is now the {todo.label}, not the one shown: look at it and undo again")
    ids = _Ids(moved)
    _UNDO[e.entity](s, e, ids)
    repo.log_event(s, actor, "undo", e.entity, e.entity_id, e.project_id, recording_id=recording_id,
                   undoes=e.id, label=todo.label, restored=ids.restored)
    s.flush()
    return todo


# -- how each edit is put back ------------------------------------------------------------------------

class _Ids:
    """A row's id now: a deleted target or span comes back under its old id where that is free,
    else under a new one (SQLite gives a deleted row's id to the next row), which later undos follow."""

    def __init__(self, moved: dict[tuple[str, int], int]):
        self.moved = dict(moved)
        self.restored: list[tuple[str, int, int]] = []

    def now(self, entity: str, old: int) -> int:
        while (entity, old) in self.moved:
            old = self.moved[(entity, old)]
        return old

    @staticmethod
    def free(s: Session, model, old: int) -> int | None:
        """The old id where no row has it now (None: the database gives a new one)."""
        return old if s.get(model, old) is None else None

    def record(self, entity: str, old: int, new: int) -> None:
        if new != old:
            self.moved[(entity, old)] = new
            self.restored.append((entity, old, new))


def _same(row, name: str | None, what: str):
    """The row an old event names must still be the one it was (not another under a reused id,
    nor renamed by someone else since)."""
    _expect(row is not None and (name is None or row.name == name), f"{what} {name} is no longer there as it was")
    return row

def _entity(e: m.Event) -> int:
    """The id of the row an edit's event names (every undoable edit names one)."""
    if e.entity_id is None:
        raise Conflict(f"event {e.id} names no {e.entity}: it cannot be undone")
    return e.entity_id


def _decision(model, text_field: str, what: str):
    def undo(s: Session, e: m.Event, ids: _Ids) -> None:
        d = e.details
        at = datetime.fromisoformat(d["previous_at"]) if d.get("previous_at") else None
        row = repo.get_or_404(s, model, _entity(e))
        if not repo.set_status_if(s, model, _entity(e), _STATUS_OF[e.action], status=d["previous"],
                                  decided_by=d.get("previous_by"), decided_at=at,
                                  **{text_field: d.get(f"previous_{text_field}")}):
            who = f" by {row.decided_by}" if row.decided_by else ""
            raise Conflict(f"{what} {e.entity_id} was decided again since ({row.status}{who}): it is left as it is")
        s.refresh(row)
    return undo


def _landmark(s: Session, e: m.Event, ids: _Ids) -> None:
    lm = repo.get_or_404(s, m.Landmark, _entity(e))
    if e.action in ("create", "restore"):
        _expect(not lm.deleted, f"landmark {lm.name} is deleted already")
        lm.deleted = True
    elif e.action == "delete":
        _expect(lm.deleted, f"landmark {lm.name} was restored since")
        lm.deleted = False
    else:  # update: the snapshot it replaced
        _expect(not lm.deleted, f"landmark {lm.name} was deleted since: restore it first")
        b = e.details["before"]
        lm.name, lm.kind = b["name"], b["kind"]
        lm.surveyed_x, lm.surveyed_y, lm.surveyed_z = b["surveyed"]
        lm.observations = edits.observation_rows(s, lm.recording_id, [
            edits.Observation(node_index=n, x_local=xl, y_local=yl) for n, xl, yl in b["observations"]])
        s.flush()
        edits.estimate_landmark(s, lm)


def _in_map(s: Session, recording_id: int | None, node_index: int | None, x_local,
            y_local) -> tuple[float, float] | None:
    node = None if node_index is None or recording_id is None else repo.node_row(s, recording_id, node_index)
    if node is None:
        return None
    p = se2.compose([node.x, node.y, node.theta], [x_local, y_local, 0.0])
    return float(p[0]), float(p[1])


def _expect(ok: bool, why: str) -> None:
    if not ok:
        raise Conflict(f"{why}: the undo is refused, nothing changed")


def _target(s: Session, e: m.Event, ids: _Ids) -> None:
    d = e.details
    if e.action == "create":
        t = _same(s.get(m.Target, ids.now("target", _entity(e))), d.get("name"), "target")
        _expect(not repo.spans_of_target(s, t.id), f"spans now use target {t.name}: delete them first")
        s.delete(t)
    elif e.action == "update":
        b = d["before"]
        t = _same(s.get(m.Target, ids.now("target", _entity(e))), d["after"].get("name", b["name"]), "target")
        if b["name"] != t.name:
            _expect(repo.target_named(s, b["name"], project_id=t.project_id, exclude=t.id) is None,
                    f"another target is named {b['name']} now")
        t.name, t.role, t.z = b["name"], b["role"], b["z"]
        t.node_index, t.x_local, t.y_local = b["node_index"], b["x_local"], b["y_local"]
        t.surveyed_x, t.surveyed_y, t.surveyed_z = b["surveyed"]
        t.x, t.y = _in_map(s, t.recording_id, t.node_index, t.x_local, t.y_local) or (0.0, 0.0)
    else:  # delete: the target back, with its spans
        _expect(repo.target_named(s, d["name"], project_id=e.project_id) is None,
                f"another target is named {d['name']} now")
        t = m.Target(id=ids.free(s, m.Target, _entity(e)), project_id=e.project_id,
                     recording_id=d["recording_id"], name=d["name"], role=d["role"], source=d.get("source", ""),
                     created_by=d.get("created_by", ""), node_index=d["node_index"], x_local=d["x_local"],
                     y_local=d["y_local"], z=d["z"])
        t.surveyed_x, t.surveyed_y, t.surveyed_z = d["surveyed"]
        t.x, t.y = _in_map(s, t.recording_id, t.node_index, t.x_local, t.y_local) or (0.0, 0.0)
        s.add(t)
        s.flush()
        ids.record("target", _entity(e), t.id)
        for sp in d.get("spans", []):
            _add_span(s, e.project_id, d["recording_id"], sp["id"], sp, ids)


def _add_span(s: Session, project_id: int | None, recording_id: int, span_id: int, d: dict, ids: _Ids) -> None:
    ends = [ids.now("target", d[end]) for end in ("a", "b")]
    for end in ends:
        _expect(s.get(m.Target, end) is not None, f"a target of span {d['name']} no longer exists")
    row = m.Measurement(id=ids.free(s, m.Measurement, span_id), project_id=project_id,
                        recording_id=recording_id, name=d["name"], target_a=ends[0], target_b=ends[1],
                        reference_distance=d["reference"], reference_kind=d.get("kind", "3d"),
                        tolerance=d.get("tolerance", 0.05), created_by=d.get("created_by", ""))
    s.add(row)
    s.flush()
    ids.record("span", span_id, row.id)


def _span(s: Session, e: m.Event, ids: _Ids) -> None:
    d = e.details
    if e.action == "create":
        s.delete(_same(s.get(m.Measurement, ids.now("span", _entity(e))), d.get("name"), "span"))
    elif e.action == "update":
        b = d["before"]
        row = _same(s.get(m.Measurement, ids.now("span", _entity(e))), d["after"].get("name", b["name"]), "span")
        row.name, row.reference_distance, row.reference_kind, row.tolerance = (b["name"], b["reference"], b["kind"],
                                                                              b["tolerance"])
    else:
        _add_span(s, e.project_id, d["recording_id"], _entity(e), d, ids)


_UNDO = {"loop_candidate": _decision(m.LoopCandidate, "reason", "loop candidate"),
         "weak_stretch": _decision(m.WeakStretch, "note", "weak stretch"),
         "landmark": _landmark, "target": _target, "span": _span}
