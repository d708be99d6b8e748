"""Loop review in the dashboard, in a real browser, on the processed office loop: approve one
candidate, reject another (with a reason), re-optimise; each effect checked in the database."""

import re
import sqlite3
import time
from pathlib import Path

from playwright.sync_api import expect

from viewertools import wait_db
from pagetools import wait_js

SHOTS = Path(__file__).resolve().parents[2] / "out" / "screenshots"


def test_review_loops_and_reoptimise(office_server, page):
    SHOTS.mkdir(parents=True, exist_ok=True)
    db = sqlite3.connect(office_server["data"] / "project.sqlite")
    # the candidates come in pages of three here: the dashboard follows them to the last
    pages: list[str] = []

    def small_pages(route):
        pages.append(route.request.url)
        route.continue_(url=route.request.url + ("&" if "?" in route.request.url else "?") + "limit=3")

    page.route(re.compile(r".*/api/recordings/\d+/loops(\?.*)?$"), small_pages)
    page.goto(office_server["url"])
    page.fill("#user", "ana")
    page.dispatch_event("#user", "change")
    page.click("#recordings button.review-loops")
    rows = page.locator("#loops tbody tr")
    expect(rows.first).to_be_visible()
    n = db.execute("select count(*) from loop_candidate").fetchone()[0]
    assert n > 3
    expect(rows).to_have_count(n)
    assert any(f"offset={3 * ((n - 1) // 3)}" in u for u in pages), pages  # it asked for the last page
    expect(page.locator("#graph-version")).to_have_attribute("data-version", "1")
    # both camera images of the selected candidate are shown
    wait_js(page, "document.querySelector('#loop-images .side-b').naturalWidth > 100")
    # and both scans overlaid, before and after the match
    wait_js(page, "document.querySelector('#loop-images .overlay').naturalWidth > 400", timeout=30_000)
    first, second = (int(rows.nth(k).get_attribute("data-candidate-id")) for k in (0, 1))
    rows.nth(0).locator("button.approve").click()
    expect(page.locator(f"#loops tr[data-candidate-id='{first}'] td").nth(11)).to_have_text("ana")
    page.fill("#reason", "the corridors are doubled in the overlay")
    page.locator(f"#loops tr[data-candidate-id='{second}'] button.reject").click()
    expect(page.locator(f"#loops tr[data-candidate-id='{second}']")).to_have_attribute("data-status", "rejected")
    page.screenshot(path=str(SHOTS / "loop-review.png"), full_page=True)
    assert db.execute("select status, decided_by from loop_candidate where id = ?", (first,)).fetchone() == \
        ("accepted", "ana")
    assert db.execute("select status, decided_by, reason from loop_candidate where id = ?", (second,)).fetchone() == \
        ("rejected", "ana", "the corridors are doubled in the overlay")
    # thumbnails of both ends in every row
    wait_js(page, "[...document.querySelectorAll('#loops tbody tr:first-child .thumbs img')]"
                           ".every(i => i.naturalWidth === 96)", timeout=60_000)
    # bulk: tick the next two (one with the keyboard) and approve them at once
    third, fourth = (int(rows.nth(k).get_attribute("data-candidate-id")) for k in (2, 3))
    rows.nth(2).locator("input.pick").check()
    rows.nth(3).locator("td").nth(1).click()  # the id cell: a click on the row selects it
    expect(rows.nth(3)).to_have_class("selected")
    page.keyboard.press("x")  # the focus still on the ticked box: shortcuts work there too
    expect(rows.nth(3).locator("input.pick")).to_be_checked()
    page.fill("#reason", "")
    # the table redrawn meanwhile (here by the filter; also by a decision or a job's end) keeps the ticks
    page.evaluate("document.querySelectorAll('#loops tbody tr').forEach(r => r.dataset.drawn = 'before')")
    page.select_option("#loop-filter", "")
    expect(page.locator("#loops tbody tr[data-drawn]")).to_have_count(0)
    for cid in (third, fourth):
        expect(page.locator(f"#loops tr[data-candidate-id='{cid}'] input.pick")).to_be_checked()
    page.click("#approve-selected")
    for cid in (third, fourth):
        expect(page.locator(f"#loops tr[data-candidate-id='{cid}'] td").nth(11)).to_have_text("ana", timeout=20_000)
        expect(page.locator(f"#loops tr[data-candidate-id='{cid}'] input.pick")).not_to_be_checked()
    assert {r[0] for r in db.execute("select decided_by from loop_candidate where id in (?, ?)",
                                     (third, fourth))} == {"ana"}
    # keyboard: j moves the selection down
    page.locator("body").press("j")
    page.click("#reoptimise")
    expect(page.locator("#graph-version")).to_have_attribute("data-version", "2", timeout=120_000)
    job = db.execute("select status, stages, created_by from job order by id desc").fetchone()
    assert job == ("done", '["optimise", "cloud"]', "ana")
    loop_edges = {r[0] for r in db.execute("select loop_candidate_id from edge where kind = 'loop'")}
    assert first in loop_edges and second not in loop_edges
    assert db.execute("select max(version) from trajectory").fetchone()[0] == 2
    # the change between before and after: the numbers agree with the API's, the map shows both
    change = page.locator("#graph-change")
    expect(change).to_have_attribute("data-after", "2", timeout=30_000)
    expect(change.locator("figcaption")).to_contain_text("Graph version 1 -> 2")
    wait_js(page, "document.querySelector('#graph-change img').naturalWidth > 100", timeout=30_000)
    page.screenshot(path=str(SHOTS / "after-reoptimise.png"), full_page=True)


def test_place_a_landmark_make_it_a_control_point_move_it_and_undo(office_server, page):
    db = sqlite3.connect(office_server["data"] / "project.sqlite")
    # the candidate's overlay slow to come: the sub-maps below must not jump when it does (they
    # moved 400 px, under the reviewer's pointer, and a click landed elsewhere)
    page.route("**/overlay.png", lambda route: (time.sleep(1.0), route.continue_()))
    page.goto(office_server["url"])
    page.click("#recordings button.review-loops")
    expect(page.locator("#loops tbody tr").first).to_be_visible()
    before = page.locator("#submap-img-a").bounding_box()["y"]
    wait_js(page, "document.querySelector('#loop-images .overlay').naturalWidth > 400", timeout=30_000)
    wait_js(page, "document.querySelector('#loop-images .side-b').naturalWidth > 100", timeout=30_000)
    # (a line of text above may still wrap as the graph's summary arrives: a few px, not 400)
    assert abs(page.locator("#submap-img-a").bounding_box()["y"] - before) < 30
    # let the loop table's thumbnails load first (the first one reads the recording)
    wait_js(page, "[...document.querySelectorAll('#loops tbody tr:first-child .thumbs img')]"
                           ".every(i => i.naturalWidth === 96)", timeout=60_000)
    last = db.execute('select max("index") from submap').fetchone()[0]
    expect(page.locator("#submap-b")).to_have_value(str(last))
    for side in ("a", "b"):
        wait_js(page, f"document.querySelector('#submap-img-{side}').naturalWidth > 50")
    page.fill("#landmark-name", "pillar corner")
    page.locator("#submap-img-a").click(position={"x": 40, "y": 30})
    expect(page.locator("#save-landmark")).to_be_disabled()
    page.locator("#submap-img-b").click(position={"x": 60, "y": 45})
    page.click("#save-landmark")
    row = page.locator("#landmarks tbody tr").first
    expect(row).to_have_attribute("data-deleted", "false", timeout=30_000)
    lm = db.execute("select id, name, kind, deleted from landmark").fetchone()
    assert lm[1:] == ("pillar corner", "virtual", 0)
    obs = db.execute("select submap_index from observation where landmark_id = ? order by id", (lm[0],)).fetchall()
    assert [o[0] for o in obs] == [0, last]
    page.screenshot(path=str(SHOTS / "landmark.png"), full_page=True)
    row.locator("button.delete").click()
    expect(page.locator("#landmarks tbody tr").first).to_have_attribute("data-deleted", "true", timeout=30_000)
    assert db.execute("select deleted from landmark").fetchone()[0] == 1
    page.locator("#landmarks tbody tr button.restore").click()
    expect(page.locator("#landmarks tbody tr").first).to_have_attribute("data-deleted", "false", timeout=30_000)
    assert db.execute("select deleted from landmark").fetchone()[0] == 0
    # surveyed coordinates typed in: a control point; undo puts it back to virtual
    row = page.locator("#landmarks tbody tr").first
    row.locator("input.surveyed").fill("1.5, 2.25, 0.8")
    row.locator("button.set-surveyed").click()
    expect(page.locator("#landmarks tbody tr").first).to_have_attribute("data-kind", "control", timeout=30_000)
    assert db.execute("select kind, surveyed_x, surveyed_y, surveyed_z from landmark").fetchone() == \
        ("control", 1.5, 2.25, 0.8)
    page.locator("body").press("Control+z")
    expect(page.locator("#landmarks tbody tr").first).to_have_attribute("data-kind", "virtual", timeout=30_000)
    assert db.execute("select kind, surveyed_x from landmark").fetchone() == ("virtual", None)
    # a bad coordinate is refused with the reason, and nothing changes
    page.locator("#landmarks tbody tr").first.locator("input.surveyed").fill("1.5, north")
    page.locator("#landmarks tbody tr").first.locator("button.set-surveyed").click()
    expect(page.locator("#error")).to_contain_text("surveyed coordinates")
    assert db.execute("select kind from landmark").fetchone() == ("virtual",)
    # move: two new clicks replace its observations; undo restores the old ones exactly
    before = db.execute("select node_index, x_local, y_local from observation order by id").fetchall()
    page.locator("#submap-img-a").click(position={"x": 70, "y": 50})
    page.locator("#submap-img-b").click(position={"x": 30, "y": 20})
    page.locator("#landmarks tbody tr").first.locator("button.move").click()
    wait_js(page, "document.querySelector('#undo').textContent === 'Undo change of landmark pillar corner'",
            timeout=30_000)
    moved = db.execute("select node_index, x_local, y_local from observation order by id").fetchall()
    assert len(moved) == 2 and moved != before
    page.click("#undo")

    obs = "select node_index, round(x_local, 9), round(y_local, 9) from observation order by id"
    wait_db(db, obs, [(n, round(x, 9), round(y, 9)) for n, x, y in before])


def test_a_weak_stretch_is_drawn_and_marked_checked(office_server, page):
    """A stretch the scans did not fix (put in the database as the slam stage would): the survey
    map draws it over the map, the review queue lists it with its advice, and "Mark checked"
    records the reviewer's decision in the database. A loop held as ambiguous shows why."""
    db = sqlite3.connect(office_server["data"] / "project.sqlite")
    db.execute("insert into weak_stretch (recording_id, first_scan, last_scan, reasons, length_m, direction_deg, "
               "information, failed_fraction, spread_m, status) values (1, 200, 500, '[\"unconstrained\"]', 8.5, "
               "90.0, 0.12, 0.0, 0.02, 'open')")
    # and a loop held for review as the verifier holds an ambiguous one, with its reason
    cid = db.execute("select min(id) from loop_candidate where status = 'pending'").fetchone()[0]
    db.execute("update loop_candidate set evidence = json_set(evidence, '$.held_for_review', "
               "'ambiguous: both ends lie in weak stretches of the map') where id = ?", (cid,))
    db.commit()
    sid = db.execute("select id from weak_stretch").fetchone()[0]
    page.goto(office_server["url"])
    page.fill("#user", "ana")
    page.dispatch_event("#user", "change")
    page.click("#recordings button.open-survey")
    wait_js(page, "document.querySelector('#survey-map img.survey-map-image')?.naturalWidth > 100")
    line = page.locator(f"#survey-map path.stretch[data-stretch-id='{sid}']")
    expect(line).to_have_count(1)
    # the path lies on the map image, and is drawn along the trajectory (not a dot)
    box, img = line.bounding_box(), page.locator("#survey-map img.survey-map-image").bounding_box()
    assert box["width"] + box["height"] > 30
    assert img["x"] - 5 <= box["x"] and box["x"] + box["width"] <= img["x"] + img["width"] + 5
    assert img["y"] - 5 <= box["y"] and box["y"] + box["height"] <= img["y"] + img["height"] + 5
    page.click("#recordings button.review-loops")
    page.locator(f"#loops tr[data-candidate-id='{cid}'] td").nth(1).click()
    expect(page.locator("#loop-held")).to_have_text("Held for review: ambiguous: both ends lie in weak stretches of the map")
    row = page.locator(f"#weak-stretches tr[data-stretch-id='{sid}']")
    expect(row).to_have_attribute("data-status", "open")
    expect(row.locator("td").nth(4)).to_contain_text("place a landmark")
    page.fill("#reason", "control point CP3 placed in it")
    row.locator("button").click()
    expect(row).to_have_attribute("data-status", "checked")
    wait_db(db, f"select status, decided_by, note from weak_stretch where id = {sid}",
            [("checked", "ana", "control point CP3 placed in it")])


def test_the_review_map_pans_zooms_and_selects_a_loop(office_server, page):
    """The review map (Leaflet): the occupancy map, the trajectory, every candidate as a line; a
    click on a line selects that candidate in the table, the wheel and the controls zoom, a drag
    pans, and a candidate picked in the table is brought into view."""
    db = sqlite3.connect(office_server["data"] / "project.sqlite")
    page.set_viewport_size({"width": 1400, "height": 1000})
    page.goto(office_server["url"])
    page.click("#recordings button.review-loops")
    expect(page.locator("#loops tbody tr").first).to_be_visible()
    wait_js(page, "document.querySelector('#review-map img.review-map-image')?.naturalWidth > 100", timeout=30_000)
    n = db.execute("select count(*) from loop_candidate").fetchone()[0]
    lines = page.locator("#review-map path.loop-hit")
    expect(lines).to_have_count(n)
    expect(page.locator("#review-map path.leaflet-interactive").first).to_be_visible()
    # a click on a candidate's line (its middle) selects the candidate drawn there, in the table and the overlay
    rows = page.locator("#loops tbody tr")
    target = int(rows.nth(rows.count() - 1).get_attribute("data-candidate-id"))
    page.locator(f"#loops tr[data-candidate-id='{rows.nth(0).get_attribute('data-candidate-id')}']").click()
    page.locator("#review-map").scroll_into_view_if_needed()
    box = page.locator(f"#review-map path.loop-hit[data-candidate-id='{target}']").bounding_box()
    x, y = box["x"] + box["width"] / 2, box["y"] + box["height"] / 2
    hit = page.evaluate(f"document.elementFromPoint({x}, {y}).closest('[data-candidate-id]')?.dataset.candidateId")
    assert hit is not None
    page.mouse.click(x, y)
    expect(page.locator(f"#loops tr[data-candidate-id='{hit}']")).to_have_class("selected")
    expect(page.locator("#loop-images figcaption")).to_contain_text(f"candidate {hit}:")
    widths = page.evaluate(f"""[...document.querySelectorAll("#review-map path.leaflet-interactive[data-candidate-id='{hit}']")]
        .map(p => p.getAttribute('stroke-width'))""")
    assert "7" in widths and "4" in widths  # its line and its marker highlighted
    # zoom in with the control: the map image doubles; a drag pans it by the drag
    image = page.locator("#review-map img.review-map-image")
    before = image.bounding_box()
    page.click("#review-map .leaflet-control-zoom-in")
    page.wait_for_timeout(600)  # the zoom animation
    zoomed = image.bounding_box()
    assert abs(zoomed["width"] / before["width"] - 2.0) < 0.05
    centre = page.locator("#review-map").bounding_box()
    cx, cy = centre["x"] + centre["width"] / 2, centre["y"] + centre["height"] / 2
    page.mouse.move(cx, cy)
    page.mouse.down()
    page.mouse.move(cx + 120, cy + 60, steps=8)
    page.mouse.up()
    page.wait_for_timeout(300)
    panned = image.bounding_box()
    assert abs(panned["x"] - zoomed["x"] - 120) < 3 and abs(panned["y"] - zoomed["y"] - 60) < 3
    # the wheel zooms out again
    page.mouse.wheel(0, 400)
    page.wait_for_timeout(800)
    assert image.bounding_box()["width"] < panned["width"]
    # picked in the table after zooming in far: the map brings its line into view
    for _ in range(3):
        page.click("#review-map .leaflet-control-zoom-in")
        page.wait_for_timeout(400)
    other = int(rows.nth(1).get_attribute("data-candidate-id"))
    rows.nth(1).locator("td").nth(1).click()
    page.wait_for_timeout(800)
    page.locator("#review-map").scroll_into_view_if_needed()
    centre = page.locator("#review-map").bounding_box()
    line = page.locator(f"#review-map path.loop-hit[data-candidate-id='{other}']").bounding_box()
    mx, my = line["x"] + line["width"] / 2, line["y"] + line["height"] / 2
    assert centre["x"] <= mx <= centre["x"] + centre["width"] and centre["y"] <= my <= centre["y"] + centre["height"]
    page.screenshot(path=str(SHOTS / "review-map.png"))


def test_an_address_per_recording_and_candidate_back_works_and_the_undo_outlives_a_reload(office_server, page):
    """The review's address names the recording and the candidate selected: a reload (or a colleague
    given the address) opens the same; Back returns to the project. A decision made with a key is
    taken back by ctrl+z, and the Undo button, kept by the server, still names it after a reload."""
    db = sqlite3.connect(office_server["data"] / "project.sqlite")
    page.set_viewport_size({"width": 1800, "height": 1150})  # the wide layout: list, map, detail side by side
    page.goto(office_server["url"])
    page.fill("#user", "ana")
    page.dispatch_event("#user", "change")
    expect(page.locator("#recordings tbody tr")).to_have_count(1)
    wait_js(page, "location.hash === '#/projects/1'")  # the only project, opened: its address
    page.click("#recordings button.review-loops")
    rows = page.locator("#loops tbody tr")
    expect(rows.first).to_have_class("selected")
    cid = db.execute("select min(id) from loop_candidate where status = 'pending'").fetchone()[0]
    page.locator(f"#loops tr[data-candidate-id='{cid}'] td").nth(1).click()
    wait_js(page, f"location.hash === '#/projects/1/recordings/1/review/loops/{cid}'")
    page.locator("body").press("a")  # approve it, with the key
    wait_db(db, f"select status, decided_by from loop_candidate where id = {cid}", [("accepted", "ana")])
    expect(page.locator("#undo")).to_have_text(f"Undo approval of loop {cid}")
    grid = [page.locator(s).bounding_box() for s in (".review-list", "#review-map", "#loop-images")]
    assert grid[0]["x"] < grid[1]["x"] < grid[2]["x"] and abs(grid[0]["y"] - grid[1]["y"]) < 40  # side by side
    wait_js(page, "document.querySelector('#loop-images .overlay').naturalWidth > 400", timeout=30_000)
    page.locator("#review-title").scroll_into_view_if_needed()
    page.screenshot(path=str(SHOTS / "review-wide.png"))
    # the address opens the same candidate, and the undo is still there (the decision moved the
    # selection on to the next candidate: the address follows; select it again, then reload)
    wait_js(page, f"location.hash !== '#/projects/1/recordings/1/review/loops/{cid}'")
    page.locator(f"#loops tr[data-candidate-id='{cid}'] td").nth(1).click()
    wait_js(page, f"location.hash === '#/projects/1/recordings/1/review/loops/{cid}'")
    page.reload()
    expect(page.locator(f"#loops tr[data-candidate-id='{cid}']")).to_have_class("selected")
    expect(page.locator("#loop-images figcaption")).to_contain_text(f"candidate {cid}:")
    expect(page.locator("#undo")).to_have_text(f"Undo approval of loop {cid}")
    page.locator("body").press("Control+z")
    wait_db(db, f"select status, decided_by from loop_candidate where id = {cid}", [("pending", None)])
    expect(page.locator(f"#loops tr[data-candidate-id='{cid}']")).to_have_attribute("data-status", "pending")
    expect(page.locator("#undo")).to_be_disabled()
    # the survey, then Back: the review again; Back once more: the project, no view open
    page.click("#recordings button.open-survey")
    wait_js(page, "location.hash === '#/projects/1/recordings/1/survey'")
    expect(page.locator("#review-panel")).to_be_hidden()
    page.go_back()
    expect(page.locator("#review-panel")).to_be_visible()
    expect(page.locator("#survey-panel")).to_be_hidden()
    expect(page.locator(f"#loops tr[data-candidate-id='{cid}']")).to_have_class("selected")
    page.go_back()
    expect(page.locator("#review-panel")).to_be_hidden()
    expect(page.locator("#recordings tbody tr")).to_have_count(1)
