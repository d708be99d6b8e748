"""The whole review-and-correct workflow in a real browser, from an empty server: import the
simulated survey through the dashboard and follow its job; in the 3D viewer, approve one loop
candidate and reject another, place a landmark with two clicks and re-optimise; back in the
dashboard, measure a span and export the CSV. Each effect is checked in the database and in the
exported file; the screenshots stay in out/screenshots/e2e-*.png."""

import csv
import io
import shutil
import sqlite3
from pathlib import Path

from playwright.sync_api import expect

from viewertools import decide_in_viewer, place_landmark_in_viewer, wait_db
from pagetools import wait_js

SHOTS = Path(__file__).resolve().parents[2] / "out" / "screenshots"


def test_import_review_landmark_reoptimise_measure_export(viewer_server, office, page):
    SHOTS.mkdir(parents=True, exist_ok=True)
    data = viewer_server["data"]
    shutil.copytree(office, data / "incoming" / "office-loop")
    page.set_viewport_size({"width": 1400, "height": 1600})
    page.goto(viewer_server["url"])
    page.fill("#user", "qa-lee")
    page.dispatch_event("#user", "change")
    # 1. import the simulated demo and wait for its job (all five stages)
    page.fill("#new-project input[name=name]", "office survey")
    page.click("#new-project button")
    page.fill("#import-path input[name=path]", "incoming/office-loop")
    page.click("#import-path button")
    expect(page.locator("#jobs tbody tr").first).to_have_attribute("data-status", "done", timeout=400_000)
    db = sqlite3.connect(data / "project.sqlite")
    assert db.execute("select status, stages, created_by from job").fetchone() == \
        ("done", '["import", "slam", "loops", "optimise", "cloud"]', "qa-lee")
    assert db.execute("select count(*) from cloud where num_points > 1000000").fetchone()[0] == 1
    page.screenshot(path=str(SHOTS / "e2e-1-imported.png"), full_page=True)
    # 2. open the viewer (from the dashboard's link), approve one pending candidate, reject the other
    pending = [r[0] for r in db.execute("select id from loop_candidate where status = 'pending' order by id")]
    accepted = [r[0] for r in db.execute("select id from loop_candidate where status = 'accepted' order by id")]
    assert pending and accepted
    # the other: a second pending one, or else one accepted automatically (QA may reject those too)
    first, second = pending[0], pending[1] if len(pending) > 1 else accepted[0]
    viewer = page  # the same tab: the viewer, then back to the dashboard
    viewer.set_viewport_size({"width": 1280, "height": 800})
    viewer.goto(page.locator("#viewer-link").get_attribute("href"))
    expect(viewer.locator("canvas[data-engine]").first).to_be_visible(timeout=60_000)
    # imported after the viewer started: it follows the store, no Refresh needed
    expect(viewer.get_by_text("graph version 1", exact=False)).to_be_visible(timeout=60_000)
    decide_in_viewer(viewer, db, first, "qa-lee", "approve")
    if second not in pending:  # brought up as the dashboard's "View in 3D" does
        rid = db.execute("select id from recording").fetchone()[0]
        got = viewer.request.post(f"{viewer_server['url']}/api/viewer/focus",
                                  data={"recording_id": rid, "candidate_id": second})
        assert got.ok, got.text()
    decide_in_viewer(viewer, db, second, "qa-lee", "reject", "the two images show different doors")
    assert db.execute("select reason from loop_candidate where id = ?", (second,)).fetchone() == \
        ("the two images show different doors",)
    viewer.screenshot(path=str(SHOTS / "e2e-2-reviewed.png"))
    # 3. a landmark: the same feature clicked in two sub-maps, on the map seen from above
    place_landmark_in_viewer(viewer, "door frame")
    wait_db(db, "select name, created_by from landmark", [("door frame", "qa-lee")])
    lm = db.execute("select id from landmark").fetchone()[0]
    assert db.execute("select count(*) from observation where landmark_id = ?", (lm,)).fetchone()[0] == 2
    # 4. re-optimise from the viewer: its progress, then graph version 2 with the trajectory's change;
    # the rejected loop out of the graph, the cloud rebuilt
    viewer.get_by_role("button", name="Re-optimise the graph").click()
    # the new map as soon as the optimise stage has committed it, while the cloud is built along it
    expect(viewer.get_by_text("Graph version 2 shown; the cloud is the last one", exact=False)).to_be_visible(
        timeout=300_000)
    expect(viewer.get_by_text("the cloud is the last one", exact=False)).to_have_count(0, timeout=300_000)
    expect(viewer.get_by_text("the trajectory moved", exact=False)).to_be_visible(timeout=60_000)
    expect(viewer.get_by_text("graph version 2", exact=False).first).to_be_visible(timeout=60_000)
    job = db.execute("select status, stages, created_by from job order by id desc").fetchone()
    assert job == ("done", '["optimise", "cloud"]', "qa-lee")
    loop_edges = {r[0] for r in db.execute("select loop_candidate_id from edge where kind = 'loop'")}
    assert first in loop_edges and second not in loop_edges
    assert db.execute("select graph_version from cloud").fetchone()[0] == 2
    viewer.wait_for_timeout(2000)
    viewer.screenshot(path=str(SHOTS / "e2e-3-reoptimised.png"))
    page.set_viewport_size({"width": 1400, "height": 1600})
    page.goto(viewer_server["url"])
    # 5. measure a span on the map, with a reference, and export the CSV
    page.click("#recordings button.open-survey")
    wait_js(page, "document.querySelector('#survey-map img.survey-map-image')?.naturalWidth > 100")
    img = page.locator("#survey-map img.survey-map-image")
    page.locator("#survey-map").scroll_into_view_if_needed()
    box = img.bounding_box()  # the map image takes no pointer events: the clicks go to the map under it
    page.mouse.click(box["x"] + 0.2 * box["width"], box["y"] + 0.3 * box["height"])
    page.mouse.click(box["x"] + 0.7 * box["width"], box["y"] + 0.6 * box["height"])
    expect(page.locator("#measure-readout")).to_contain_text("distance")
    shown = float(page.locator("#measure-readout").get_attribute("data-distance"))
    page.fill("#span-name", "hall diagonal")
    page.fill("#span-ref", f"{shown - 0.02:.4f}")
    page.click("#save-span")
    expect(page.locator("#spans tbody tr", has_text="hall diagonal")).to_have_count(1)
    ref, version = db.execute("select reference_distance, created_by from measurement").fetchone()
    assert abs(ref - (shown - 0.02)) < 1e-6 and version == "qa-lee"
    with page.expect_download() as dl:
        page.click("#export-csv")
    rows = [r for r in csv.DictReader(io.StringIO(Path(dl.value.path()).read_text())) if not r["name"].startswith("#")]
    (span,) = rows
    assert span["name"] == "hall diagonal" and abs(float(span["error_m"]) - 0.02) < 2e-3
    assert "graph version 2" in Path(dl.value.path()).read_text()
    page.screenshot(path=str(SHOTS / "e2e-4-measured.png"), full_page=True)
