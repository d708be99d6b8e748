"""One undo over the event log: every kind of edit taken back in reverse order puts the store back
exactly as it was at each step; one person's undo never takes back another's edit, and is
refused without a trace where someone changed the same thing since."""

from __future__ import annotations

import pytest

from slamdesk import edits, undo
from slamdesk.errors import Conflict
from slamdesk.store import models as m
from slamdesk.survey.targets import read_targets_csv


@pytest.fixture
def store(three_nodes):
    """tests/conftest.py's three nodes, and an open weak stretch to check."""
    with three_nodes.session() as s:
        s.add(m.WeakStretch(recording_id=1, first_scan=0, last_scan=20, reasons=["unconstrained"], length_m=2.0,
                            direction_deg=0.0))
    return three_nodes


def state(store) -> dict:
    """Everything an edit can change, in comparable values."""
    with store.session() as s:
        def rows(model, *cols):
            return sorted(tuple(getattr(r, c) for c in ("id", *cols)) for r in s.query(model))
        return {
            "loops": rows(m.LoopCandidate, "status", "decided_by", "decided_at", "reason"),
            "stretches": rows(m.WeakStretch, "status", "decided_by", "decided_at", "note"),
            "landmarks": sorted((lm.id, lm.name, lm.kind, lm.deleted, lm.surveyed_x, lm.surveyed_y,
                                 None if lm.x is None else round(lm.x, 9), None if lm.y is None else round(lm.y, 9),
                                 tuple((o.node_index, o.submap_index, round(o.x_local, 9), round(o.y_local, 9))
                                       for o in lm.observations)) for lm in s.query(m.Landmark)),
            # by name: a deleted target comes back under a new id where its own was given to another
            "targets": sorted((t.name, t.role, t.node_index, t.x_local, t.y_local, t.z, t.surveyed_x, t.surveyed_y,
                               t.surveyed_z, round(t.x, 9), round(t.y, 9)) for t in s.query(m.Target)),
            "spans": sorted((x.name, s.get(m.Target, x.target_a).name, s.get(m.Target, x.target_b).name,
                             x.reference_distance, x.reference_kind, x.tolerance) for x in s.query(m.Measurement)),
        }


def test_every_kind_of_edit_is_undone_in_reverse_order_back_to_each_earlier_state(store):
    edits_by_lee = [
        lambda s: edits.decide_loop(s, 1, "approve", "lee"),
        lambda s: edits.decide_loop(s, 1, "reject", "lee", expected_status="accepted", reason="doubled walls"),
        lambda s: edits.decide_stretch(s, 1, "checked", "lee", note="landmark L1 ties it"),
        lambda s: edits.create_landmark(s, 1, [edits.Observation(submap_index=0, x=1.2, y=0.5),
                                               edits.Observation(submap_index=1, x=2.0, y=1.0)], "lee"),
        lambda s: edits.update_landmark(s, 1, "lee", name="door", surveyed=(5.0, 6.0, 0.5),
                                        observations=[edits.Observation(node_index=0, x_local=0.1, y_local=0.0)]),
        lambda s: edits.set_landmark_deleted(s, 1, True, "lee"),
        lambda s: edits.set_landmark_deleted(s, 1, False, "lee"),
        lambda s: edits.create_target(s, 1, "T1", "lee", x=0.5, y=0.2, z=1.0),
        lambda s: edits.create_target(s, 1, "T2", "lee", role="check", x=1.8, y=-0.3, surveyed=(1.8, -0.3, 0.0)),
        lambda s: edits.update_target(s, 1, "lee", name="T1a", x=0.9, y=0.1),
        lambda s: edits.create_span(s, 1, "T1a", "T2", "lee", reference=1.0),
        lambda s: edits.update_span(s, 1, "lee", reference=1.05, tolerance=0.02),
        lambda s: edits.delete_target(s, 2, "lee"),  # takes span 1 with it
    ]
    states = [state(store)]
    for edit in edits_by_lee:
        with store.session() as s:
            edit(s)
        states.append(state(store))
    assert all(a != b for a, b in zip(states, states[1:])), "every edit changes something"
    with store.session() as s:  # someone else's edit in between is not lee's to undo
        edits.create_target(s, 1, "K1", "kim", x=0.0, y=0.0)
    kim = next(t for t in state(store)["targets"] if t[0] == "K1")

    labels = []
    for expected in reversed(states[:-1]):
        with store.session() as s:
            labels.append(undo.undo_last(s, 1, "lee").label)
        now = state(store)
        now["targets"].remove(kim)
        if "new landmark L1" in labels:  # marked deleted, as a deletion is (it can be restored)
            assert [lm[3] for lm in now["landmarks"]] == [True]
            now["landmarks"] = []
        assert now == expected, labels[-1]
    assert labels[:3] == ["deletion of target T2", "change of span T1a-T2", "new span T1a-T2"]
    assert labels[-2:] == ["rejection of loop 1", "approval of loop 1"]
    with store.session() as s:
        assert undo.last_undoable(s, 1, "lee") is None
        assert undo.last_undoable(s, 1, "kim").label == "new target K1"


def test_an_undo_of_something_changed_since_by_someone_else_is_refused_and_changes_nothing(store):
    with store.session() as s:
        edits.decide_loop(s, 1, "approve", "lee")
    with store.session() as s:
        edits.decide_loop(s, 1, "reject", "kim", expected_status="accepted", reason="wrong corridor")
    before = state(store)
    with pytest.raises(Conflict, match="decided again since .rejected by kim"):
        with store.session() as s:
            undo.undo_last(s, 1, "lee")
    assert state(store) == before
    with store.session() as s:  # kim's undo puts back lee's approval, with who made it
        assert undo.undo_last(s, 1, "kim").label == "rejection of loop 1"
        cand = s.get(m.LoopCandidate, 1)
        assert (cand.status, cand.decided_by, cand.reason) == ("accepted", "lee", None)


def test_the_undo_shown_must_be_the_one_made_and_an_import_is_not_reached_past(store, tmp_path):
    with store.session() as s:
        edits.create_target(s, 1, "T1", "lee", x=0.5, y=0.2)
        shown = undo.last_undoable(s, 1, "lee")
        edits.create_target(s, 1, "T2", "lee", x=1.5, y=0.2)  # in another window
    with pytest.raises(Conflict, match="newest edit is now the new target T2"):
        with store.session() as s:
            undo.undo_last(s, 1, "lee", expected_event_id=shown.event_id)
    csv = tmp_path / "targets.csv"
    csv.write_text("T3,1,2,0\n")
    with store.session() as s:
        edits.import_targets(s, 1, read_targets_csv(csv), "targets.csv", "lee")
    with store.session() as s:
        assert undo.last_undoable(s, 1, "lee") is None
    with pytest.raises(Conflict, match="nothing of lee's on recording 1 can be undone"):
        with store.session() as s:
            undo.undo_last(s, 1, "lee")
