"""The course's view, in a real Chromium with third-party cookies blocked: a course page on the
platform's origin (localhost, another site than the dashboard's 127.0.0.1) frames the tool; the
launch runs inside the iframe, the learner sees the exercise, its realtime connection comes
up with the tab's credential, the check's grade reaches the platform by AGS, and "open in a new
window" works."""

from __future__ import annotations

import shutil

import pytest
from lti_platform import Platform
from lti_support import start_world

CHROMIUM = shutil.which("chromium") or "/usr/bin/chromium"
ARGS = ["--headless", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
        "--disable-background-networking", "--disable-component-update", "--disable-sync",
        "--test-third-party-cookie-phaseout"]  # Chrome's switch: third-party cookies blocked


@pytest.fixture(scope="module")
def course(tmp_path_factory):
    world = start_world(tmp_path_factory, Platform(hostname="localhost"))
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
