"""Browser-test helpers: the database polled for an effect, and the viser viewer driven in a real
browser (its inputs by label, a decision on the shown loop candidate, a landmark placed with two
clicks on the map)."""

import re
import time

from playwright.sync_api import expect


def wait_db(db, sql, want, timeout=30.0):
    """Poll the database until the query gives `want` (the viewer writes from its own thread)."""
    deadline = time.monotonic() + timeout
    got = db.execute(sql).fetchall()
    while got != want and time.monotonic() < deadline:
        time.sleep(0.2)
        got = db.execute(sql).fetchall()
    assert got == want
    return got


def viser_input(page, label):
    """A viser text input by its label (viser's labels do not point at their inputs): the input in
    the innermost row holding that label."""
    row = page.locator("div.mantine-Flex-root", has=page.locator("label", has_text=re.compile(f"^{re.escape(label)}$")))
    return row.last.locator("input").first


def _type(page, label, text):
    viser_input(page, label).fill(text)
    viser_input(page, label).press("Enter")


def decide_in_viewer(viewer, db, candidate_id, reviewer, decision, reason=""):
    """The candidate must be the one shown; approve or reject it and see it saved."""
    a, b = db.execute("select node_a, node_b from loop_candidate where id = ?", (candidate_id,)).fetchone()
    expect(viewer.get_by_text(f"nodes {a} -> {b}", exact=False)).to_be_visible(timeout=30_000)
    _type(viewer, "Reviewer", reviewer)
    if reason:
        _type(viewer, "Reason (to reject)", reason)
    viewer.get_by_role("button", name="Approve" if decision == "approve" else "Reject").click()
    want = ("accepted", reviewer) if decision == "approve" else ("rejected", reviewer)
    wait_db(db, f"select status, decided_by from loop_candidate where id = {candidate_id}", [want])


def place_landmark_in_viewer(viewer, name):
    """From above: Place, a click in the first sub-map (shown alone), a click in the second, Save."""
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
    _type(viewer, "Name", name)
    viewer.get_by_role("button", name="Save landmark").click()
