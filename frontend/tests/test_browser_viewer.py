"""The 3D viewer (viser) started by `slamdesk serve`, in a real browser, on the processed office
loop: opened from the dashboard on the selected candidate, a candidate approved and another
rejected in the viewer's review panel, a landmark placed with two clicks on the map; each effect
checked in the database."""

import re
import sqlite3
from pathlib import Path

from playwright.sync_api import expect

from viewertools import decide_in_viewer, place_landmark_in_viewer, wait_db

SHOTS = Path(__file__).resolve().parents[2] / "out" / "screenshots"


def test_the_viewer_review_and_landmarks_in_a_browser(office_viewer_server, page):
    SHOTS.mkdir(parents=True, exist_ok=True)
    db = sqlite3.connect(office_viewer_server["data"] / "project.sqlite")
    db.execute("update loop_candidate set status = 'pending', decided_by = null")  # a queue to review
    db.commit()
    page.set_viewport_size({"width": 1280, "height": 800})
    page.goto(office_viewer_server["url"])
    link = page.locator("#viewer-link")
    expect(link).to_be_visible()
    assert link.get_attribute("href").startswith("http://127.0.0.1:")
    # the dashboard opens the viewer on the candidate selected in its loop table
    page.click("#recordings button.review-loops")
    rows = page.locator("#loops tbody tr")
    expect(rows.nth(2)).to_be_visible()
    rows.nth(2).click()
    cid = int(rows.nth(2).get_attribute("data-candidate-id"))
    a, b = db.execute("select node_a, node_b from loop_candidate where id = ?", (cid,)).fetchone()
    with page.expect_popup() as popup:
        page.click("#view-in-3d")
    viewer = popup.value
    viewer.set_viewport_size({"width": 1280, "height": 800})
    expect(viewer.locator("canvas").first).to_be_visible(timeout=60_000)
    expect(viewer.get_by_text(re.compile(r"cloud [\d,]+ of [\d,]+ points shown"))).to_be_visible(timeout=60_000)
    expect(viewer.get_by_text(f"nodes {a} -> {b}", exact=False)).to_be_visible(timeout=30_000)
    for layer in ("sub-maps", "accepted loops", "cloud", "targets", "previous trajectory"):
        expect(viewer.get_by_text(layer, exact=True).first).to_be_attached()
    # review in the viewer: approve the shown candidate as the named reviewer; the next pending one
    # comes up: reject it with a reason
    decide_in_viewer(viewer, db, cid, "qa-kim", "approve")
    nxt = db.execute("select id from loop_candidate where status = 'pending' and id > ? order by id", (cid,)).fetchone()[0]
    decide_in_viewer(viewer, db, nxt, "qa-kim", "reject", "the walls are doubled")
    assert db.execute("select reason from loop_candidate where id = ?", (nxt,)).fetchone() == ("the walls are doubled",)
    viewer.screenshot(path=str(SHOTS / "viewer-review.png"))
    # a landmark: two clicks on the map from above, one in each sub-map
    place_landmark_in_viewer(viewer, "stair post")
    wait_db(db, "select name, created_by, deleted from landmark", [("stair post", "qa-kim", 0)])
    last = db.execute('select max("index") from submap').fetchone()[0]
    assert [r[0] for r in db.execute("select submap_index from observation order by id")] == [0, last]
    expect(viewer.get_by_text("saved landmark stair post", exact=False)).to_be_visible(timeout=30_000)
    viewer.wait_for_timeout(3000)  # software WebGL: let the scene draw
    viewer.screenshot(path=str(SHOTS / "viewer.png"))
