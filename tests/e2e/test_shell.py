"""What a person sees and does in the shell, in real Chromium."""

import re
import threading
from functools import partial
from http.server import SimpleHTTPRequestHandler, ThreadingHTTPServer

import pytest
import requests
from playwright.sync_api import expect
from helpers import PASSWORD, cli
from servers import free_port

from ui import add_user, ui_login

pytestmark = pytest.mark.e2e

CORE_PAGES = ["/", "/core/account", "/core/tokens", "/core/users", "/core/roles", "/core/packages",
              "/core/settings", "/core/embeds", "/core/audit", "/core/about", "/hello/greeting"]


def menu_labels(page):
    return page.locator("nav#nav a").all_inner_texts()


def test_first_run_setup_creates_admin(live_server, new_page):
    server = live_server()
    w = new_page()
    page = w.page
    page.goto(server.setup_url)
    page.fill('input[name="username"]', "root")
    page.fill('input[name="password"]', PASSWORD)
    page.fill('input[name="confirm"]', PASSWORD)
    page.click('button[type="submit"]')
    page.wait_for_url(server.url + "/")
    assert page.inner_text("h1") == "Welcome, root"
    assert "Users" in menu_labels(page)
    page.wait_for_selector('#connection-status[data-state="online"]', timeout=10_000)
    # the link worked once
    other = new_page().page
    other.goto(server.setup_url)
    assert "invalid, expired or already used" in other.inner_text("main")
    assert w.errors == []


def test_login_logout_and_menu_differs_by_role(live_server, new_page):
    server = live_server()
    add_user(server, "admin", "admin")
    add_user(server, "watcher", "viewer")
    viewer = new_page().page
    ui_login(viewer, server, "watcher")
    labels = menu_labels(viewer)
    assert "Greeting" in labels and "About" in labels
    assert "Users" not in labels and "API tokens" not in labels
    viewer.goto(server.url + "/core/users")
    assert "403" in viewer.inner_text("main")
    viewer.goto(server.url + "/")
    viewer.click("details.user-menu summary")
    viewer.click("#logout")
    viewer.wait_for_url(server.url + "/login")
    viewer.goto(server.url + "/")
    assert viewer.url.startswith(server.url + "/login")
    admin = new_page().page
    ui_login(admin, server, "admin")
    assert {"Users", "Roles", "Packages", "Settings", "Audit log", "API tokens"} <= set(menu_labels(admin))
    wrong = new_page().page
    wrong.goto(server.url + "/login")
    wrong.fill('input[name="username"]', "admin")
    wrong.fill('input[name="password"]', "not the password")
    wrong.click('button[type="submit"]')
    assert "Wrong user name or password" in wrong.inner_text("main")


def test_admin_manages_users_and_tokens_from_the_browser(live_server, new_page):
    server = live_server()
    add_user(server, "admin", "admin")
    w = new_page()
    page = w.page
    ui_login(page, server, "admin")
    page.goto(server.url + "/core/users")
    form = page.locator("#add-user")
    form.locator('input[name="name"]').fill("newbie")
    form.locator('input[name="display_name"]').fill("<b>New</b> Bie")
    form.locator('input[name="password"]').fill(PASSWORD)
    form.locator('button[type="submit"]').click()
    row = page.locator('tr[data-user="newbie"]')
    row.wait_for()
    expect(page.locator("#flash")).to_have_text("Added user newbie (role viewer)")  # says what was done
    assert "<b>New</b> Bie" in row.inner_text()  # shown as text, not markup
    row.locator('select[name="role"]').select_option("operator")
    with page.expect_navigation():  # the page reloads once the change is saved
        row.locator("button", has_text="Set").click()
    assert page.locator('tr[data-user="newbie"] select[name="role"]').input_value() == "operator"
    expect(page.locator("#flash")).to_have_text("Saved: role: viewer → operator")
    short = page.locator("#add-user")
    short.locator('input[name="name"]').fill("x2")
    short.locator('input[name="password"]').fill("12345678")
    short.locator('input[name="password"]').evaluate("el => el.value = 'short'")
    short.locator('button[type="submit"]').click()
    expect(short.locator(".form-error")).to_contain_text("at least 8")
    # tokens: created, shown once, usable
    page.goto(server.url + "/core/tokens")
    page.fill('#create-token input[name="name"]', "browser-made")
    page.click('#create-token button[type="submit"]')
    expect(page.locator("#create-token .form-result .result-value")).to_contain_text("rdt_")
    token = page.locator("#create-token .form-result .result-value").inner_text().strip()
    expect(page.locator("#create-token .form-result button.copy")).to_be_visible()
    me = requests.get(server.url + "/api/core/me", headers={"Authorization": f"Bearer {token}"}, timeout=5)
    assert me.status_code == 200, (token, me.text, w.errors, page.locator("#create-token .form-error").inner_text())
    assert me.json()["name"] == "admin"
    page.reload()  # the table shows when it was last used as a local date and time from now
    used = page.locator("tbody tr", has_text="browser-made").locator("time")
    expect(used).to_have_text(re.compile(r"\d{4}.*\((now|\d+ seconds? ago)\)$"))
    settings = page.goto(server.url + "/core/settings")
    assert settings.ok
    card = page.locator('section[data-settings="core"]')
    field = card.locator("input[type=number]").first
    label = field.locator("xpath=..").evaluate("el => el.firstChild.textContent.trim()")
    old = field.input_value()
    field.fill(str(int(float(old or 0)) + 1))
    with page.expect_navigation():
        card.locator('button[type="submit"]').click()
    expect(page.locator("#flash")).to_have_text(f"Saved: {label}: {old} → {int(float(old or 0)) + 1}")
    assert [e for e in w.errors if "the server responded with a status of 422" not in e] == []


def test_phone_viewport_has_no_horizontal_scroll(live_server, new_page):
    server = live_server()
    add_user(server, "admin", "admin")
    w = new_page(viewport={"width": 360, "height": 740}, is_mobile=True, has_touch=True)
    page = w.page
    ui_login(page, server, "admin")
    for path in CORE_PAGES:
        page.goto(server.url + path)
        overflow = page.evaluate("document.documentElement.scrollWidth - document.documentElement.clientWidth")
        assert overflow <= 0, f"{path} scrolls sideways by {overflow}px at 360px"
    page.goto(server.url + "/")
    nav = page.locator("nav#nav")
    assert not nav.is_visible()
    page.tap(".nav-toggle")
    assert nav.is_visible() and nav.locator("a", has_text="Users").is_visible()
    assert w.errors == []


def test_theme_toggle_switches_dark_and_light(live_server, new_page):
    server = live_server()
    add_user(server, "admin", "admin")
    page = new_page(color_scheme="light").page
    ui_login(page, server, "admin")
    bg = lambda: page.evaluate("getComputedStyle(document.body).backgroundColor")  # noqa: E731
    light = bg()
    page.click(".theme-toggle")  # auto -> light
    page.click(".theme-toggle")  # light -> dark
    assert page.evaluate("document.documentElement.dataset.theme") == "dark"
    assert bg() != light
    page.reload()
    assert page.evaluate("document.documentElement.dataset.theme") == "dark"  # remembered


def test_no_console_errors_on_any_core_page(live_server, new_page):
    server = live_server()
    add_user(server, "admin", "admin")
    w = new_page()
    ui_login(w.page, server, "admin")
    for path in CORE_PAGES:
        w.page.goto(server.url + path)
        w.page.wait_for_selector('#connection-status[data-state="online"]', timeout=10_000)
    for path in ["/login"]:
        new_page().page.goto(server.url + path)
    assert w.errors == []


class _Quiet(SimpleHTTPRequestHandler):
    def log_message(self, *args):
        pass


def test_embed_works_in_cross_origin_iframe_and_other_pages_are_refused(live_server, new_page, tmp_path):
    course_port = free_port("127.0.0.2")
    course = f"http://127.0.0.2:{course_port}"
    server = live_server(settings=f'[packages.core]\nembed_origins = ["{course}"]\n')
    add_user(server, "admin", "admin")
    token = cli("tokens", "create", "--user", "admin", data_dir=server.data_dir).stdout.strip().splitlines()[-1]
    link = requests.post(server.url + "/api/core/embed-links", timeout=5, headers={"Authorization": f"Bearer {token}"},
                         json={"package": "hello", "page": "greeting", "role": "viewer", "ttl_minutes": 10}).json()
    site = tmp_path / "course"
    site.mkdir()
    (site / "lesson.html").write_text(
        "<!doctype html><h1>Lesson</h1>"
        f'<iframe id="ok" src="{link["url"]}" width="600" height="400"></iframe>'
        f'<iframe id="refused" src="{server.url}/core/about" width="600" height="200"></iframe>')
    httpd = ThreadingHTTPServer(("127.0.0.2", course_port), partial(_Quiet, directory=str(site)))
    threading.Thread(target=httpd.serve_forever, daemon=True).start()
    try:
        w = new_page()
        page = w.page
        page.goto(f"{course}/lesson.html")
        embedded = page.frame_locator("#ok")
        assert embedded.locator("#hello-title").inner_text(timeout=10_000) == "Hello from a package"
        embedded.locator('#connection-status[data-state="online"]').wait_for(timeout=10_000)
        embedded.locator("#hello-name").fill("Ada")
        embedded.locator("#hello-form button").click()
        expect(embedded.locator("#hello-answer")).to_have_text("Hello, Ada.")
        # the non-embeddable page is refused by the browser (CSP frame-ancestors 'self')
        expect(page.frame_locator("#refused").locator("body")).to_contain_text("is blocked")
        assert [f.url for f in page.frames if f.url.startswith("chrome-error")] == ["chrome-error://chromewebdata/"]
        assert not page.frame_locator("#refused").locator("text=About").count()
        assert any("frame-ancestors 'self'" in e for e in w.errors)
        ours = [e for e in w.errors if "frame-ancestors" not in e and "File not found" not in e]
        assert ours == []  # the course site's own missing favicon aside
    finally:
        httpd.shutdown()


def test_the_api_reference_is_browsable_from_about(live_server, new_page):
    server = live_server()
    add_user(server, "reader", "viewer")
    w = new_page()
    page = w.page
    ui_login(page, server, "reader")
    page.goto(server.url + "/core/about")
    page.click("#api-docs-link")
    page.wait_for_url(server.url + "/api/docs")
    expect(page.locator("#swagger-ui .opblock").first).to_be_visible(timeout=10_000)
    assert page.locator("#swagger-ui .opblock").count() > 10  # every endpoint, not an empty shell
    users = page.locator("#swagger-ui .opblock-summary-path", has_text="/api/core/users").first
    expect(users).to_be_visible()
    users.click()  # an operation opens with its description
    expect(page.locator("#swagger-ui .opblock.is-open").first).to_be_visible()
    assert w.errors == []  # no Content-Security-Policy violation, no script error


def test_an_embed_link_comes_with_copy_buttons_an_iframe_snippet_and_a_local_expiry(live_server, new_page):
    server = live_server()
    add_user(server, "admin", "admin")
    w = new_page()
    page = w.page
    ui_login(page, server, "admin")
    page.goto(server.url + "/core/embeds")
    page.click('#create-embed button[type="submit"]')
    result = page.locator("#create-embed .form-result")
    url = result.locator(".result-value")
    expect(url).to_contain_text("/embed/")
    snippet = result.locator(".result-snippet")
    expect(snippet).to_have_text(f'<iframe src="{url.inner_text()}" width="800" height="600" allow="fullscreen; gamepad"></iframe>')
    assert result.locator("button.copy").count() == 2
    page.reload()
    expect(page.locator("tbody time").first).to_have_text(re.compile(r"\(in (60|59) minutes\)$"))
    assert w.errors == []
