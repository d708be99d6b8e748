"""The survey panel in a real browser, on the processed office loop: import the surveyed targets,
place one on the map, measure a span with two clicks and save it with a reference distance,
export the spans as CSV; each effect checked in the database and in the downloaded file."""

import csv
import io
import sqlite3
from pathlib import Path

from playwright.sync_api import expect
from pagetools import wait_js

SHOTS = Path(__file__).resolve().parents[2] / "out" / "screenshots"


def test_measure_a_span_and_export_the_csv(office_server, office, page):
    SHOTS.mkdir(parents=True, exist_ok=True)
    db = sqlite3.connect(office_server["data"] / "project.sqlite")
    page.set_viewport_size({"width": 1400, "height": 1800})
    page.goto(office_server["url"])
    page.fill("#user", "mo")
    page.dispatch_event("#user", "change")
    page.click("#recordings button.open-survey")
    wait_js(page, "document.querySelector('#survey-map img.survey-map-image')?.naturalWidth > 100")
    # 1. the surveyed targets, as check points
    page.set_input_files("#targets-file", str(office / "ground_truth" / "targets.csv"))
    page.click("#import-targets")
    expect(page.locator("#targets tbody tr")).to_have_count(10)
    assert db.execute("select count(*) from target where role = 'check' and surveyed_x is not null").fetchone()[0] == 10
    # 2. place T3 on the map
    page.check("input[name=map-mode][value=place]")
    page.select_option("#place-target", label="T3")
    img = page.locator("#survey-map img.survey-map-image")
    box = img.bounding_box()
    page.mouse.click(box["x"] + 0.8 * box["width"], box["y"] + 0.5 * box["height"])
    expect(page.locator("#targets tbody tr", has_text="T3").locator("td").nth(3)).not_to_have_text("not placed")
    node, source = db.execute("select node_index, source from target where name = 'T3'").fetchone()
    assert node is not None and source == "click"
    expect(page.locator("#survey-map path.pin.check")).to_have_count(1)
    # 3. measure with two clicks, save as a span with a reference
    page.check("input[name=map-mode][value=measure]")
    page.mouse.click(box["x"] + 0.25 * box["width"], box["y"] + 0.3 * box["height"])
    expect(page.locator("#save-span")).to_be_disabled()
    page.mouse.click(box["x"] + 0.6 * box["width"], box["y"] + 0.7 * box["height"])
    readout = page.locator("#measure-readout")
    expect(readout).to_contain_text("distance")
    shown = float(readout.get_attribute("data-distance"))
    page.fill("#span-name", "corridor check")
    page.fill("#span-ref", f"{shown + 0.012:.4f}")
    page.click("#save-span")
    row = page.locator("#spans tbody tr", has_text="corridor check")
    expect(row).to_have_count(1)
    expect(row.locator("td").nth(6)).to_have_text("-1.2 cm")
    a, b, ref, by = db.execute("select target_a, target_b, reference_distance, created_by from measurement "
                               "where name = 'corridor check'").fetchone()
    assert abs(ref - (shown + 0.012)) < 1e-6 and by == "mo"
    ends = db.execute("select x, y, node_index, role from target where id in (?, ?)", (a, b)).fetchall()
    assert all(n is not None and role == "clicked" for _, _, n, role in ends)
    assert abs(((ends[0][0] - ends[1][0]) ** 2 + (ends[0][1] - ends[1][1]) ** 2) ** 0.5 - shown) < 1e-3
    page.screenshot(path=str(SHOTS / "survey.png"), full_page=True)
    # the map zooms: the same two clicks on the screen measure half the distance at twice the zoom
    frame = page.locator("#survey-map").bounding_box()
    cx, cy = frame["x"] + frame["width"] / 2, frame["y"] + frame["height"] / 2
    page.mouse.click(cx - 100, cy)
    page.mouse.click(cx + 100, cy)
    expect(readout).to_contain_text("distance")
    wide = float(readout.get_attribute("data-distance"))
    page.click("#survey-map .leaflet-control-zoom-in")
    page.wait_for_timeout(600)  # the zoom animation
    page.mouse.click(cx - 100, cy)
    expect(readout).to_have_text("click the second point")
    page.mouse.click(cx + 100, cy)
    expect(readout).to_contain_text("distance")
    assert abs(float(readout.get_attribute("data-distance")) / wide - 0.5) < 0.01
    # 4. the CSV export: the span with the same numbers
    with page.expect_download() as dl:
        page.click("#export-csv")
    text = Path(dl.value.path()).read_text()
    rows = [r for r in csv.DictReader(io.StringIO(text)) if not r["name"].startswith("#")]
    (span,) = [r for r in rows if r["name"] == "corridor check"]
    assert abs(float(span["distance_3d_m"]) - shown) < 1e-3
    assert abs(float(span["error_m"]) + 0.012) < 2e-3 and span["passed"] == "True"
    # 5. the HTML report opens and names the graph version
    page.goto(f"{office_server['url']}/api/recordings/1/report.html")
    expect(page.locator("body")).to_contain_text("graph version 1")
