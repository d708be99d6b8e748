"""The edit service alone (no API, no viewer): every change checked, logged with who made it, and
refused without a trace where it conflicts."""

from __future__ import annotations

import pytest

from slamdesk import edits
from slamdesk.errors import Conflict, InputError
from slamdesk.store import models as m
from slamdesk.store import repo


@pytest.fixture
def store(three_nodes):
    return three_nodes  # tests/conftest.py


def events(store) -> list[tuple[str, str, str]]:
    with store.session() as s:
        return [(e.actor, e.action, e.entity) for e in s.query(m.Event).order_by(m.Event.id)]


def test_a_loop_decided_by_someone_else_meanwhile_is_a_conflict_that_changes_nothing(store):
    with store.session() as s:
        cand = edits.decide_loop(s, 1, "approve", "kim")
        assert (cand.status, cand.decided_by) == ("accepted", "kim")
    with pytest.raises(Conflict, match="accepted by kim, not pending"):
        with store.session() as s:
            edits.decide_loop(s, 1, "reject", "lee", expected_status="pending", reason="doubled walls")
    with pytest.raises(InputError, match="a rejection needs a reason"):
        with store.session() as s:
            edits.decide_loop(s, 1, "reject", "lee", expected_status="accepted", reason="  ")
    with store.session() as s:
        assert s.get(m.LoopCandidate, 1).status == "accepted"
        cand = edits.decide_loop(s, 1, "reject", "lee", expected_status="accepted", reason="doubled walls")
        assert (cand.status, cand.reason) == ("rejected", "doubled walls")
    assert events(store) == [("kim", "approve", "loop_candidate"), ("lee", "reject", "loop_candidate")]


def test_a_landmark_clicked_in_two_submaps_is_held_in_its_nearest_nodes_frames_and_restored(store):
    with store.session() as s:
        lm = edits.create_landmark(s, 1, [edits.Observation(submap_index=0, x=1.2, y=0.5),
                                          edits.Observation(submap_index=1, x=2.0, y=1.0)], "lee")
        lid = lm.id
        # the first click nearest node 1 (at x = 1), the second in node 2's frame (turned 90 degrees)
        got = [(o.node_index, round(o.x_local, 6), round(o.y_local, 6)) for o in lm.observations]
        assert got == [(1, 0.2, 0.5), (2, 1.0, 0.0)]
        assert lm.name == "L1" and lm.kind == "virtual" and (lm.x, lm.y) == pytest.approx((1.6, 0.75))
    with store.session() as s:
        back = edits.landmark_observations(s.get(m.Landmark, lid))
        edits.update_landmark(s, lid, "lee", surveyed=(5.0, 6.0, 0.0),
                              observations=[edits.Observation(node_index=0, x_local=0.1, y_local=0.0)])
    with store.session() as s:
        lm = s.get(m.Landmark, lid)
        assert lm.kind == "control" and edits.landmark_surveyed(lm) == (5.0, 6.0, 0.0) and len(lm.observations) == 1
        edits.update_landmark(s, lid, "lee", clear_surveyed=True, observations=back)  # the undo
    with store.session() as s:
        lm = s.get(m.Landmark, lid)
        assert lm.kind == "virtual" and [o.node_index for o in lm.observations] == [1, 2]
        edits.set_landmark_deleted(s, lid, True, "lee")
    with pytest.raises(Conflict, match="deleted: restore it first"):
        with store.session() as s:
            edits.update_landmark(s, lid, "lee", name="column")
    with pytest.raises(InputError, match="sub-map 7 does not exist"):
        with store.session() as s:
            edits.create_landmark(s, 1, [edits.Observation(submap_index=7, x=0.0, y=0.0)], "lee")
    with store.session() as s:
        edits.set_landmark_deleted(s, lid, False, "lee")
        assert repo.landmarks(s, 1)[0].id == lid and len(repo.landmarks(s, 1)) == 1  # the refused one left nothing
    assert [a for _, a, _ in events(store)] == ["create", "update", "update", "delete", "restore"]


def test_targets_and_a_span_between_them(store):
    with store.session() as s:
        a = edits.create_target(s, 1, "door", "kim", x=0.1, y=0.2, z=1.0)
        edits.create_target(s, 1, "pillar", "kim", x=2.1, y=0.2, z=1.0)
        assert (a.node_index, a.source) == (0, "click")
        span = edits.create_span(s, 1, "door", "pillar", "kim", reference=2.0)
        sid = span.id
        (row, result, source), = repo.span_results(s, 1)
        assert row.id == sid and result.distance_3d_m == pytest.approx(2.0) and source == "typed"
    with pytest.raises(Conflict, match="a target named 'door' exists"):
        with store.session() as s:
            edits.create_target(s, 1, "door", "kim", x=0.0, y=0.0)
    with pytest.raises(InputError, match="must be one of 3d, horizontal"):
        with store.session() as s:
            edits.update_span(s, sid, "kim", kind="slope")
    with store.session() as s:
        edits.delete_target(s, a.id, "kim")  # its span goes with it
        assert repo.span_results(s, 1) == [] and [t.name for t in repo.targets(s, 1)] == ["pillar"]
