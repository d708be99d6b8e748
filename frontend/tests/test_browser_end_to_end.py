"""The whole review-and-correct workflow in a real browser, from an empty server: import the
simulated survey through the dashboard and follow its job; approve one loop candidate and
reject another; place a landmark with two clicks; re-optimise; measure a span and export the
CSV; open the 3D viewer on the result. Each effect is checked in the database and in the
exported file; the screenshots stay in out/screenshots/e2e-*.png."""

import csv
import io
import shutil
import sqlite3
from pathlib import Path

from playwright.sync_api import expect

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
    # 2. approve one candidate, reject another
    page.click("#recordings button.review-loops")
    rows = page.locator("#loops tbody tr")
    expect(rows.first).to_be_visible()
    first, second = (int(rows.nth(k).get_attribute("data-candidate-id")) for k in (0, 1))
    rows.nth(0).locator("button.approve").click()
    expect(page.locator(f"#loops tr[data-candidate-id='{first}'] td").nth(11)).to_have_text("qa-lee")
    page.fill("#reason", "the two images show different doors")
    page.locator(f"#loops tr[data-candidate-id='{second}'] button.reject").click()
    expect(page.locator(f"#loops tr[data-candidate-id='{second}']")).to_have_attribute("data-status", "rejected")
    assert db.execute("select status, decided_by from loop_candidate where id = ?", (first,)).fetchone() == \
        ("accepted", "qa-lee")
    assert db.execute("select status, reason from loop_candidate where id = ?", (second,)).fetchone() == \
        ("rejected", "the two images show different doors")
    # 3. a landmark: the same feature in two sub-maps
    for side in ("a", "b"):
        page.wait_for_function(f"document.querySelector('#submap-img-{side}').naturalWidth > 50")
    page.fill("#landmark-name", "door frame")
    page.locator("#submap-img-a").click(position={"x": 40, "y": 30})
    page.locator("#submap-img-b").click(position={"x": 60, "y": 45})
    page.click("#save-landmark")
    expect(page.locator("#landmarks tbody tr")).to_have_count(1, timeout=30_000)
    lm = db.execute("select id, name from landmark").fetchone()
    assert lm[1] == "door frame"
    assert db.execute("select count(*) from observation where landmark_id = ?", (lm[0],)).fetchone()[0] == 2
    page.screenshot(path=str(SHOTS / "e2e-2-reviewed.png"), full_page=True)
    # 4. re-optimise: graph version 2, the rejected loop out of the graph, the cloud rebuilt
    page.click("#reoptimise")
    expect(page.locator("#graph-version")).to_have_attribute("data-version", "2", timeout=300_000)
    loop_edges = {r[0] for r in db.execute("select loop_candidate_id from edge where kind = 'loop'")}
    assert first in loop_edges and second not in loop_edges
    expect(page.locator("#jobs tbody tr").first).to_have_attribute("data-status", "done", timeout=120_000)
    assert db.execute("select graph_version from cloud").fetchone()[0] == 2
    # 5. measure a span on the map, with a reference, and export the CSV
    page.click("#recordings button.open-survey")
    page.wait_for_function("document.querySelector('#survey-map-img').naturalWidth > 100")
    img = page.locator("#survey-map-img")
    img.scroll_into_view_if_needed()
    box = img.bounding_box()
    img.click(position={"x": 0.2 * box["width"], "y": 0.3 * box["height"]})
    img.click(position={"x": 0.7 * box["width"], "y": 0.6 * box["height"]})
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
    page.screenshot(path=str(SHOTS / "e2e-3-measured.png"), full_page=True)
    # 6. the 3D viewer shows the re-optimised map
    url = page.locator("#viewer-link").get_attribute("href")
    page.goto(url)
    page.get_by_text("Refresh (after a re-optimisation)").click()
    expect(page.get_by_text("graph version 2", exact=False)).to_be_visible(timeout=60_000)
    page.get_by_text("Top-down view").click()
    page.wait_for_timeout(2000)
    page.screenshot(path=str(SHOTS / "e2e-4-viewer.png"))
