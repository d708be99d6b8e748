import sqlite3

from playwright.sync_api import expect
from pagetools import wait_js


def test_create_project_import_and_follow_the_job(server, page, intel_head_in):
    page.goto(server["url"])
    page.fill("#user", "ana")
    page.dispatch_event("#user", "change")
    page.fill("#new-project input[name=name]", "Intel lab")
    page.click("#new-project button")
    expect(page.locator("#project-title")).to_have_text("Intel lab")
    page.fill("#import-path input[name=path]", "incoming/intel-head.clf")
    page.click("#import-path button")
    row = page.locator("#jobs tbody tr").first
    # while the slam stage runs, the map so far is drawn under the job, and renewed
    wait_js(page, "(window.previews = new Set([...(window.previews || []), ...[...document.querySelectorAll("
                  "'#jobs img.preview')].filter(i => i.naturalWidth > 50).map(i => i.dataset.at)])).size >= 2",
            timeout=60_000)
    expect(row).to_have_attribute("data-status", "done", timeout=60_000)
    expect(page.locator("#jobs img.preview")).to_have_count(0)  # gone with the job: the products replace it
    # the worker that ran it, in the server's process, listed under the jobs (the health list)
    expect(page.locator("#workers")).to_contain_text("(embedded, idle)")
    assert db_worker(server["data"]) == "embedded"
    expect(page.locator("#recordings tbody tr")).to_have_count(1)
    expect(page.locator("#recordings tbody tr td").nth(1)).to_have_text("intel-head")
    # the click changed the database: a recording, made by the named reviewer
    db = sqlite3.connect(server["data"] / "project.sqlite")
    assert db.execute("select count(*) from recording").fetchone()[0] == 1
    assert db.execute("select created_by, status from job").fetchone() == ("ana", "done")
    assert ("ana", "create", "project") in db.execute("select actor, action, entity from event").fetchall()
    # the map preview shows a real image
    page.click("#recordings button.show-map")
    img = page.locator("#map-preview img")
    expect(img).to_be_visible()
    wait_js(page, "document.querySelector('#map-preview img').naturalWidth > 50")
    # an export link downloads the map
    with page.expect_download() as d:
        page.click("#recordings a:text('map.yaml')")
    assert d.value.suggested_filename == "map.yaml"


def test_bad_import_shows_the_error(server, page):
    page.goto(server["url"])
    page.fill("#new-project input[name=name]", "p")
    page.click("#new-project button")
    page.fill("#import-path input[name=path]", "/etc/passwd")
    page.click("#import-path button")
    expect(page.locator("#error")).to_contain_text("outside incoming/ of the data folder")


def db_worker(data) -> str:
    return sqlite3.connect(data / "project.sqlite").execute("select kind from worker_seen").fetchone()[0]
