"""The report page of a 3-repetition job in real Chromium: a viewer sees the scores, every
robot's trajectory on the map, the metric plots and the repeatability table, on a desktop and on
a phone; the recording opens in the rerun web viewer served through the dashboard."""

from __future__ import annotations

import sys
import time

import pytest
from helpers import ROOT
from playwright.sync_api import expect

sys.path.insert(0, str(ROOT / "tests" / "e2e"))
from ui import ui_login  # noqa: E402


pytestmark = pytest.mark.e2e
PHONE = {"viewport": {"width": 360, "height": 740}, "is_mobile": True, "has_touch": True}


@pytest.fixture(scope="module")
def finished(console):
    deadline = time.time() + 30  # a lab just started: its lights level comes with the robots' telemetry
    while not all(r["lights"] is not None for r in console.api("GET", "/lab").json()["robots"]):
        assert time.time() < deadline, "the robots report no lights level"
        time.sleep(0.2)
    job = console.submit("lab-long", "forward", repetitions=3)
    done = console.wait_final(job["id"], timeout=150)
    assert done["state"] == "success", (done["reason"], [(s["step"], s["state"], s["reason"]) for s in done["steps"]])
    return done


def test_a_viewer_reads_the_report_of_a_three_repetition_job(console, finished, new_page):
    w = new_page(viewport={"width": 1280, "height": 900})
    page = w.page
    ui_login(page, console.server, "viewer")
    page.goto(f"{console.url}/api/autolab/jobs/{finished['id']}/report")
    expect(page.locator("h1")).to_contain_text(f"Job {finished['id']}")
    expect(page.locator("#job-state")).to_have_text("success")
    scores = page.locator("#scores tbody tr")
    expect(scores.first).to_contain_text("driven_lanedir_consec")
    assert "—" not in scores.first.inner_text()  # a value, not a blank
    maps = page.locator("svg.report-map")
    expect(maps).to_have_count(3)
    for k in range(3):  # every robot's trajectory on each episode's map, over the map's 30 tiles
        expect(maps.nth(k).locator("rect")).to_have_count(30)
        expect(maps.nth(k).locator("polyline.trajectory")).to_have_count(3)
    expect(page.locator("#legend li")).to_have_count(3)
    expect(page.locator("#plot-list .uplot")).to_have_count(7)  # one per metric over time (MPD/MOD are per episode)
    table = page.locator("#repeatability-table")
    expect(table.locator("thead")).to_contain_text("duckiebot (n = 3)")
    expect(table.locator("tbody tr").filter(has_text="mpd")).to_contain_text("±")
    expect(page.locator("#compliance tbody tr")).to_have_count(3)
    expect(page.locator(".view-recording")).to_have_count(3)
    assert w.errors == []

    w.page.emulate_media(media="print")
    assert page.locator("nav#nav").is_hidden()


def test_the_report_reads_on_a_phone(console, finished, new_page):
    w = new_page(**PHONE)
    page = w.page
    ui_login(page, console.server, "viewer")
    page.goto(f"{console.url}/api/autolab/jobs/{finished['id']}/report")
    expect(page.locator("svg.report-map")).to_have_count(3)
    width = page.evaluate("document.documentElement.scrollWidth")
    assert width <= 360 + 1, f"the page is {width} px wide on a 360 px phone"
    box = page.locator("svg.report-map").first.bounding_box()
    assert box["width"] >= 250


def test_the_recording_opens_in_the_rerun_viewer_through_the_dashboard(console, finished, new_page):
    w = new_page(viewport={"width": 1280, "height": 900})
    page = w.page
    ui_login(page, console.server, "viewer")
    page.goto(f"{console.url}/api/autolab/jobs/{finished['id']}/report")
    href = page.locator(".view-recording").first.get_attribute("href")
    assert href.startswith("/autolab/viewer/?url=")
    fetched = []
    page.on("requestfinished", lambda r: fetched.append(r.url))
    page.goto(f"{console.url}{href}")
    expect(page.locator("canvas")).to_have_count(1, timeout=30_000)
    deadline = time.time() + 30
    while not any("recording.rrd" in u for u in fetched):  # the viewer loads it from the dashboard
        assert time.time() < deadline, fetched
        page.wait_for_timeout(200)
    assert all(u.startswith(console.url) or not u.startswith("http://127.0.0.1") for u in fetched)
