"""The course's view, in a real Chromium with third-party cookies blocked: a course page on the
platform's origin (localhost, another site than the dashboard's 127.0.0.1) frames the tool; the
launch runs inside the iframe (its state bound to the browser through the platform's
client-side postMessage storage), the learner sees the exercise, its realtime connection comes
up with the tab's credential, the check's grade reaches the platform by AGS, and "open in a new
window" works. Without the platform's storage the frame offers a new window, where the login's
cookie is first-party; someone else's launch form posted into the frame is refused."""

from __future__ import annotations

import shutil

import pytest
from helpers import ROOT
from lti_platform import Platform
from lti_support import start_world

CHROMIUM = shutil.which("chromium") or "/usr/bin/chromium"
CODE_SERVER = ROOT / ".tools" / "code-server" / "bin" / "code-server"
ARGS = ["--headless", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
        "--disable-background-networking", "--disable-component-update", "--disable-sync",
        "--test-third-party-cookie-phaseout"]  # Chrome's switch: third-party cookies blocked


@pytest.fixture(scope="module")
def course(tmp_path_factory):
    assert CODE_SERVER.exists(), "code-server is missing: run `make test` (it installs it into .tools/)"
    # developers may use the IDE: the learners get the exercise's code editor (not driving)
    world = start_world(tmp_path_factory, Platform(hostname="localhost"), learner_role="developer",
                        settings=f'[packages.ide]\nrunner = "local"\nprograms = {{ code-server = "{CODE_SERVER}" }}\n')
    yield world
    world.server.stop()
    world.platform.stop()


@pytest.fixture(scope="module")
def chromium(playwright):
    if not shutil.which("chromium"):
        pytest.fail("chromium is not installed: run `make test` (it installs Debian's chromium as root)")
    browser = playwright.chromium.launch(executable_path=CHROMIUM, args=ARGS)
    yield browser
    browser.close()


def test_a_course_page_launches_the_exercise_in_an_iframe_and_gets_the_grade(course, chromium):
    from playwright.sync_api import expect

    context = chromium.new_context()
    errors: list[str] = []
    try:
        page = context.new_page()
        page.on("pageerror", lambda e: errors.append(str(e)))
        page.goto(f"{course.platform.url}/course/graded-score?user=zoe")
        expect(page.get_by_role("heading", name="Course unit: graded-score")).to_be_visible()
        tool = page.frame_locator("#tool")
        expect(tool.get_by_role("heading", name="A graded exercise (test)")).to_be_visible(timeout=15000)
        # the page's Socket.IO connection authenticated with the tab's credential, no cookie
        expect(tool.locator("#connection-status")).to_have_attribute("data-state", "online", timeout=15000)
        # the code editor on the learner's exercise folder, in a new window (the frame's CSP is the course's)
        (account,) = course.accounts()
        folder = course.server.data_dir / "package-data" / "lti" / "workspaces" / account
        folder.mkdir(parents=True, exist_ok=True)
        (folder / "my_solution.py").write_text("print('square')\n")
        tool.get_by_role("button", name="Start the code editor").click()
        expect(tool.get_by_role("link", name="Open the code editor")).to_be_visible(timeout=90000)
        with context.expect_page() as editor_info:
            tool.get_by_role("link", name="Open the code editor").click()
        editor = editor_info.value
        editor.wait_for_selector(".monaco-workbench", timeout=60000)
        editor.wait_for_selector("text=my_solution.py", timeout=60000)  # its explorer: the exercise folder
        assert "grant=" not in editor.url  # the credential left the URL for a cookie of the editor's path
        editor.close()
        tool.get_by_role("button", name="Run the check").click()
        expect(tool.locator("#lti-result")).to_contain_text("Your grade was sent to the course", timeout=30000)
        expect(tool.locator("#lti-result")).to_contain_text("0.75 / 1")
        assert [(s["userId"], s["scoreGiven"]) for s in course.platform.scores] == [("user-zoe", 0.75)]
        # the dashboard set no cookie the frame relies on: none is stored for its site
        assert not [c for c in context.cookies(course.server.url) if c["name"] == "rd_embed"]

        with context.expect_page() as popup_info:
            tool.get_by_role("link", name="Open in a new window").click()
        popup = popup_info.value
        expect(popup.get_by_role("heading", name="A graded exercise (test)")).to_be_visible(timeout=15000)
        expect(popup.locator("#connection-status")).to_have_attribute("data-state", "online", timeout=15000)
        assert errors == []
    finally:
        context.close()


def test_without_the_platforms_storage_the_exercise_opens_in_a_new_window(course, chromium):
    from playwright.sync_api import expect

    context = chromium.new_context()
    try:
        page = context.new_page()
        page.goto(f"{course.platform.url}/course/graded-score?user=yann&storage=0")
        tool = page.frame_locator("#tool")
        # the frame's state cookie is third-party there, so the browser did not send it back
        expect(tool.get_by_role("heading", name="This exercise needs a new window")).to_be_visible(timeout=15000)
        with context.expect_page() as popup_info:
            tool.get_by_role("link", name="Open the exercise in a new window").click()
        popup = popup_info.value
        expect(popup.get_by_role("heading", name="A graded exercise (test)")).to_be_visible(timeout=15000)
        expect(popup.locator("#connection-status")).to_have_attribute("data-state", "online", timeout=15000)
    finally:
        context.close()


def test_someone_elses_launch_posted_into_the_frame_is_refused(course, chromium):
    """Login CSRF with the storage: the attacker's own completed login, posted in the victim's browser."""
    import re

    import requests
    from lti_platform import STORAGE_FRAME
    from playwright.sync_api import expect

    before = set(course.all_accounts())
    start = requests.get(course.platform.login_start_url(user="mallory", exercise="graded-score",
                                                         storage_target=STORAGE_FRAME), timeout=10).text
    auth_url = re.search(r'data-next="([^"]+)"', start).group(1).replace("&amp;", "&")
    form = requests.get(auth_url, timeout=10).text
    course.platform.forged_fields = dict(re.findall(r'name="(id_token|state)" value="([^"]+)"', form))
    context = chromium.new_context()
    try:
        page = context.new_page()
        page.goto(f"{course.platform.url}/forged")
        tool = page.frame_locator("#tool")
        expect(tool.locator("#lti-storage-status")).to_contain_text("not started in this browser", timeout=15000)
        expect(tool.get_by_role("link", name="Open the exercise in a new window")).to_be_visible()
        assert set(course.all_accounts()) == before
    finally:
        context.close()


def test_a_desktop_exercise_opens_a_desktop_with_its_tools(course, chromium):
    import os
    import subprocess

    import psutil
    from helpers import wait_for
    from playwright.sync_api import expect

    context = chromium.new_context()
    try:
        page = context.new_page()
        page.goto(f"{course.platform.url}/course/desktop-tools?user=quinn")
        tool = page.frame_locator("#tool")
        expect(tool.get_by_role("heading", name="A desktop exercise (test)")).to_be_visible(timeout=15000)
        tool.get_by_role("button", name="Start the desktop").click()
        expect(tool.get_by_role("link", name="Open the desktop")).to_be_visible(timeout=60000)
        with context.expect_page() as desktop_info:
            tool.get_by_role("link", name="Open the desktop").click()
        desktop = desktop_info.value
        desktop.wait_for_function("document.documentElement.classList.contains('noVNC_connected')", timeout=30000)
        # on the learner's display: a window manager, the terminal and the file manager the exercise names
        def descendants() -> dict[str, list[str]]:  # name -> command line, of the dashboard's processes
            found = {}
            for p in psutil.Process(course.server.proc.pid).children(recursive=True):
                try:
                    found[p.name()] = p.cmdline()
                except psutil.NoSuchProcess:  # a short-lived one ended meanwhile
                    pass
            return found

        display = next(a for a in descendants()["Xvfb"] if a.startswith(":"))

        def windows() -> str:
            return subprocess.run(["xwininfo", "-root", "-tree"], capture_output=True, text=True, timeout=10,
                                  env={**os.environ, "DISPLAY": display}).stdout.lower()

        assert wait_for(lambda: "xterm" in windows() and "pcmanfm" in windows(), 30, 0.5), windows()
        assert "openbox" in descendants()
    finally:
        context.close()
