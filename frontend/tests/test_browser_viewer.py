"""The 3D viewer (viser) started by `slamdesk serve`, in a real browser, on the processed office
loop: opened from the dashboard on the selected candidate, a candidate approved and another
rejected in the viewer's review panel, a landmark placed with two clicks on the map; each effect
checked in the database."""

import re
import sqlite3
import time
from pathlib import Path

from playwright.sync_api import expect

SHOTS = Path(__file__).resolve().parents[2] / "out" / "screenshots"


def _wait_db(db, sql, want, timeout=30.0):
    deadline = time.monotonic() + timeout
    got = db.execute(sql).fetchall()
    while got != want and time.monotonic() < deadline:
        time.sleep(0.2)
        got = db.execute(sql).fetchall()
    assert got == want
    return got


def _input(page, label):
    """A viser text input by its label (viser's labels do not point at their inputs): the input in
    the innermost row holding that label."""
    row = page.locator("div.mantine-Flex-root", has=page.locator("label", has_text=re.compile(f"^{re.escape(label)}$")))
    return row.last.locator("input").first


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
    # review in the viewer: approve the shown candidate as the named reviewer
    _input(viewer, "Reviewer").fill("qa-kim")
    _input(viewer, "Reviewer").press("Enter")
    viewer.get_by_role("button", name="Approve").click()
    _wait_db(db, f"select status, decided_by from loop_candidate where id = {cid}", [("accepted", "qa-kim")])
    # the next pending one comes up; reject it with a reason
    nxt = db.execute("select id from loop_candidate where status = 'pending' and id > ? order by id", (cid,)).fetchone()[0]
    a, b = db.execute("select node_a, node_b from loop_candidate where id = ?", (nxt,)).fetchone()
    expect(viewer.get_by_text(f"nodes {a} -> {b}", exact=False)).to_be_visible(timeout=30_000)
    _input(viewer, "Reason (to reject)").fill("the walls are doubled")
    _input(viewer, "Reason (to reject)").press("Enter")
    viewer.get_by_role("button", name="Reject").click()
    _wait_db(db, f"select status, decided_by, reason from loop_candidate where id = {nxt}",
             [("rejected", "qa-kim", "the walls are doubled")])
    viewer.screenshot(path=str(SHOTS / "viewer-review.png"))
    # a landmark: two clicks on the map from above, one in each sub-map
    viewer.get_by_text("Top-down view").click()
    viewer.wait_for_timeout(1500)
    viewer.get_by_role("button", name="Place: click in the first, then the second").click()
    expect(viewer.get_by_text("the only one shown", exact=False).first).to_be_visible(timeout=10_000)
    canvas = viewer.locator("canvas[data-engine]").first  # the three.js one (the panel is on the right)
    box = canvas.bounding_box()
    canvas.click(position={"x": 0.35 * box["width"], "y": 0.45 * box["height"]})
    expect(viewer.get_by_text("Now the same feature", exact=False)).to_be_visible(timeout=15_000)
    canvas.click(position={"x": 0.36 * box["width"], "y": 0.46 * box["height"]})
    expect(viewer.get_by_text("Both clicked", exact=False)).to_be_visible(timeout=15_000)
    _input(viewer, "Name").fill("stair post")
    _input(viewer, "Name").press("Enter")
    viewer.get_by_role("button", name="Save landmark").click()
    _wait_db(db, "select name, created_by, deleted from landmark", [("stair post", "qa-kim", 0)])
    last = db.execute('select max("index") from submap').fetchone()[0]
    assert [r[0] for r in db.execute("select submap_index from observation order by id")] == [0, last]
    expect(viewer.get_by_text("saved landmark stair post", exact=False)).to_be_visible(timeout=30_000)
    viewer.wait_for_timeout(3000)  # software WebGL: let the scene draw
    viewer.screenshot(path=str(SHOTS / "viewer.png"))
