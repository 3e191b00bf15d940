"""What a person meets of the hardening in real Chromium: a common password refused with the
reason, and an API token that asks for the password again once the login is old."""

import sqlite3

import pytest
import requests
from playwright.sync_api import expect
from helpers import PASSWORD

from ui import add_user, ui_login

pytestmark = pytest.mark.e2e


def test_setup_refuses_a_common_password_and_keeps_the_link(live_server, new_page):
    server = live_server()
    page = new_page().page
    page.goto(server.setup_url)
    page.fill('input[name="username"]', "root")
    page.fill('input[name="password"]', "password1")
    page.fill('input[name="confirm"]', "password1")
    page.click('button[type="submit"]')
    expect(page.locator("p.error")).to_contain_text("most commonly used passwords")
    # the link was not used up by the refused attempt
    page.fill('input[name="password"]', PASSWORD)
    page.fill('input[name="confirm"]', PASSWORD)
    page.click('button[type="submit"]')
    page.wait_for_url(server.url + "/")
    assert page.inner_text("h1") == "Welcome, root"


def test_an_old_login_confirms_the_password_before_making_a_token(live_server, new_page):
    server = live_server()
    add_user(server, "ada", "developer")
    w = new_page()
    page = w.page
    ui_login(page, server, "ada")
    with sqlite3.connect(server.data_dir / "dashboard.db") as db:  # the login is now an hour old
        db.execute("UPDATE sessions SET auth_at = auth_at - 3600")
    page.goto(server.url + "/core/tokens")
    page.fill('#create-token input[name="name"]', "late")
    page.click('#create-token button[type="submit"]')
    page.wait_for_url("**/reauth?next=*")  # asked for the password, no token made
    page.fill('input[name="password"]', PASSWORD)
    page.click('button[type="submit"]')
    page.wait_for_url(server.url + "/core/tokens")
    page.fill('#create-token input[name="name"]', "fresh")
    page.click('#create-token button[type="submit"]')
    expect(page.locator("#create-token .form-result .result-value")).to_contain_text("rdt_")
    token = page.locator("#create-token .form-result .result-value").inner_text().strip()
    me = requests.get(server.url + "/api/core/me", headers={"Authorization": f"Bearer {token}"}, timeout=5)
    assert me.status_code == 200 and me.json()["name"] == "ada"
    names = [t["name"] for t in requests.get(server.url + "/api/core/tokens",
                                              headers={"Authorization": f"Bearer {token}"}, timeout=5).json()]
    assert names == ["fresh"]
    assert w.errors == [] or all("401" in e for e in w.errors), w.errors  # the refused call is a 401 in the console
