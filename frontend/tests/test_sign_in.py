"""Signing in: with users in the database the dashboard asks for a name and password, shows
each role only what it may do, and every decision is recorded under the signed-in user."""

from __future__ import annotations

import sqlite3

from playwright.sync_api import expect


def _sign_in(page, url, name, password="a long password"):
    page.goto(url)
    expect(page.locator("#login")).to_be_visible()
    expect(page.locator("#app")).to_be_hidden()
    page.fill("#login input[name=name]", name)
    page.fill("#login input[name=password]", password)
    page.click("#login button")


def test_reviewer_signs_in_decides_a_loop_and_sees_no_admin_controls(office_server_with_users, page):
    url, db = office_server_with_users["url"], sqlite3.connect(office_server_with_users["data"] / "project.sqlite")
    _sign_in(page, url, "rita", "not the password")
    expect(page.locator("#login-error")).to_contain_text("wrong name or password")
    _sign_in(page, url, "rita")
    expect(page.locator("#who")).to_have_text("rita (reviewer)", timeout=45_000)  # argon2 and a reload, on 2 busy cores
    expect(page.locator("#app")).to_be_visible()
    # what only an admin may do is absent: new projects, uploads, imports
    for sel in ("#new-project", "#upload", "#import-path"):
        expect(page.locator(sel)).to_be_hidden()
    expect(page.locator("#local-user")).to_be_hidden()  # no name to type: the server knows who this is
    assert "slamdesk_session" not in page.evaluate("document.cookie")  # HttpOnly: scripts cannot read it
    page.click("#recordings button.review-loops")
    rows = page.locator("#loops tbody tr")
    expect(rows.first).to_be_visible()
    expect(page.locator("#reoptimise")).to_be_visible()
    pending = page.locator("#loops tbody tr[data-status='pending']").first
    cid = int(pending.get_attribute("data-candidate-id"))
    pending.locator("button.approve").click()
    expect(page.locator(f"#loops tr[data-candidate-id='{cid}']")).to_have_attribute("data-status", "accepted")
    assert db.execute("select status, decided_by from loop_candidate where id = ?", (cid,)).fetchone() == \
        ("accepted", "rita")
    actor = db.execute("select actor from event where action = 'approve' and entity_id = ?", (cid,)).fetchone()
    assert actor == ("rita",)
    page.click("#logout")
    expect(page.locator("#login")).to_be_visible()


def test_a_viewer_sees_the_review_but_no_buttons_that_change_it(office_server_with_users, page):
    _sign_in(page, office_server_with_users["url"], "vic")
    expect(page.locator("#who")).to_have_text("vic (viewer)", timeout=45_000)
    page.click("#recordings button.review-loops")
    expect(page.locator("#loops tbody tr").first).to_be_visible()
    for sel in ("#reoptimise", "#approve-selected", "#reject-selected", "#new-project",
                "#loops tbody tr button.approve", "#loops tbody tr button.reject"):
        expect(page.locator(sel).first).to_be_hidden()
