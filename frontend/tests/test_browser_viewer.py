"""The 3D viewer (viser) started by `slamdesk serve`, opened in a real browser from the
dashboard's link, on the processed office loop."""

from pathlib import Path

from playwright.sync_api import expect

SHOTS = Path(__file__).resolve().parents[2] / "out" / "screenshots"


def test_the_viewer_shows_the_processed_survey(office_viewer_server, page):
    SHOTS.mkdir(parents=True, exist_ok=True)
    page.set_viewport_size({"width": 1280, "height": 800})
    page.goto(office_viewer_server["url"])
    link = page.locator("#viewer-link")
    expect(link).to_be_visible()
    url = link.get_attribute("href")
    assert url.startswith("http://127.0.0.1:")
    page.goto(url)
    expect(page.locator("canvas").first).to_be_visible(timeout=60_000)
    # the status line the viewer writes after building the scene from the store
    expect(page.get_by_text("graph version 1", exact=False)).to_be_visible(timeout=60_000)
    expect(page.get_by_text("cloud 50,000 of", exact=False)).to_be_visible()
    for layer in ("sub-maps", "accepted loops", "cloud", "targets"):
        expect(page.get_by_text(layer, exact=True).first).to_be_visible()
    expect(page.get_by_text("Loop review", exact=True)).to_be_visible()
    expect(page.get_by_text("ICP fit", exact=False).first).to_be_attached()
    page.get_by_text("Top-down view").click()
    page.wait_for_timeout(3000)
    page.screenshot(path=str(SHOTS / "viewer.png"))
