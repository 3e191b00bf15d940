"""The Autolab console in real Chromium: an operator opens the Lab page, sees the robots of a
real three-robot sim lab on the map, runs `lf-passive` with an unmodified AIDO agent (the
reference wrapper, .venv-aido) for 3 repetitions, watches it, and finds the job successful with
its 3 episodes and their trajectories. And the page on a phone."""

from __future__ import annotations

import math
import sys
from pathlib import Path

import pytest
from helpers import ROOT, wait_for
from playwright.sync_api import expect
from ui import ui_login

sys.path.insert(0, str(ROOT / "tests" / "autolab"))
from lab_support import AIDO_PYTHON, Console, SimLab  # noqa: E402

pytestmark = pytest.mark.e2e
PHONE = {"viewport": {"width": 360, "height": 740}, "is_mobile": True, "has_touch": True}


@pytest.fixture
def lab_console(tmp_path):
    if not AIDO_PYTHON.exists():
        pytest.fail("the AIDO peers are not installed: run `make test` (it creates .venv-aido)")
    lab = SimLab(tmp_path / "lab")
    console = Console(tmp_path / "console", lab)
    yield console
    console.stop()
    lab.stop()


def position(page, name) -> tuple[float, float]:
    """Where the page draws a robot (metres; localization noise moves it by millimetres)."""
    transform = page.locator(f'#map g.robot[data-robot="{name}"]').get_attribute("transform")
    x, y = transform.split("translate(")[1].split(")")[0].split()
    return float(x), float(y)


def test_an_operator_runs_lf_passive_three_times_and_finds_it_successful(lab_console, new_page):
    w = new_page(viewport={"width": 1280, "height": 900})
    page = w.page
    ui_login(page, lab_console.server, "operator")
    page.goto(f"{lab_console.url}/autolab/lab")
    robots = page.locator("#map g.robot")
    expect(robots).to_have_count(3, timeout=10_000)
    expect(page.locator("#map rect")).to_have_count(30)  # the loop's 6 x 5 tiles
    expect(page.locator("#robots li")).to_have_count(3)
    expect(page.locator('#robots li[data-robot="duckiebot2"]')).to_contain_text("online")

    page.select_option("#run-experiment", "lf-passive")
    page.select_option("#run-agent", "forward")
    page.fill("#run-repetitions", "3")
    page.click("#run")
    expect(page.locator("#run-message")).to_contain_text("queued")
    expect(page.locator("#running")).to_contain_text("evaluating", timeout=20_000)

    # the active robot moves on the map while the job runs; the parked ones do not
    expect(page.locator("#job-steps")).to_contain_text("agent forward started on duckiebot", timeout=30_000)
    before, parked = position(page, "duckiebot"), position(page, "duckiebot2")
    assert wait_for(lambda: math.dist(position(page, "duckiebot"), before) > 0.1, 15, 0.2)
    assert math.dist(position(page, "duckiebot2"), parked) < 0.05
    # its camera, on a click
    page.locator('#robots li[data-robot="duckiebot"]').click()
    expect(page.locator("#robot-name")).to_have_text("duckiebot")
    assert wait_for(lambda: page.evaluate("document.getElementById('robot-camera').naturalWidth") > 0, 10, 0.2)

    title = page.locator("#job-title")
    expect(title).to_have_attribute("data-state", "success", timeout=180_000)
    episodes = page.locator("#job-episodes tr")
    expect(episodes).to_have_count(3)
    for i in range(3):
        expect(episodes.nth(i)).to_have_attribute("data-state", "completed")
    assert not [e for e in w.errors if "favicon" not in e], w.errors

    job_id = int(page.locator("#jobs li").first.get_attribute("data-job"))
    for index in (1, 2, 3):
        traj = lab_console.api("GET", f"/jobs/{job_id}/episodes/{index}/trajectory").json()
        assert set(traj["robots"]) == {"duckiebot", "duckiebot2", "duckiebot3"}
        assert len(traj["robots"]["duckiebot"]) > 20


def test_the_lab_page_works_on_a_phone(lab_console, new_page):
    w = new_page(**PHONE)
    page = w.page
    ui_login(page, lab_console.server, "viewer")
    page.goto(f"{lab_console.url}/autolab/lab")
    expect(page.locator("#map g.robot")).to_have_count(3, timeout=10_000)
    assert page.evaluate("document.documentElement.scrollWidth") <= 360
    expect(page.locator("#run-form")).to_have_count(0)  # a viewer watches, it does not run jobs
    box = page.locator("#estop-all").bounding_box()
    assert box["width"] >= 300 and box["height"] >= 44  # easy to hit with a thumb
    page.locator("#map g.robot").first.tap()
    expect(page.locator("#robot-detail")).to_be_visible()
    page.click("#estop-all")
    expect(page.locator("#estop-message")).to_contain_text("E-stop sent to duckiebot, duckiebot2, duckiebot3")
    expect(page.locator('#robots li[data-robot="duckiebot"]')).to_contain_text("e-stopped", timeout=5000)
    assert not [e for e in w.errors if "favicon" not in e], w.errors
