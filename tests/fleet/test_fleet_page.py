"""The Fleet page in real Chromium against twenty real sim robots: every robot shown, the
e-stopped one flagged and first, filtering by name and state, the Drive link, a 360 px phone
without sideways scroll, no JavaScript errors."""

from __future__ import annotations

import sys

import pytest
from fleet_support import ROBOTS
from helpers import ROOT
from playwright.sync_api import expect

sys.path.insert(0, str(ROOT / "tests" / "e2e"))
from ui import ui_login  # noqa: E402


pytestmark = pytest.mark.e2e
PHONE = {"viewport": {"width": 360, "height": 740}, "is_mobile": True, "has_touch": True}
SLOW = 60_000  # ms: twenty robots linking up on a loaded 2-core machine
ESTOPPED = "fleetbot5"


@pytest.fixture(scope="module")
def estopped(fleet):
    fleet.wait_until(lambda rs: sorted(rs) == ROBOTS and all(r["online"] for r in rs.values()), "20 robots online")
    link = fleet.link(ESTOPPED)
    link.estop("fleet page test")
    fleet.wait_until(lambda rs: rs[ESTOPPED]["state"] == "estop", f"{ESTOPPED} e-stopped", 15)
    yield ESTOPPED
    link.clear_estop()
    link.stop()


def open_fleet(w, fleet, user="val"):
    ui_login(w.page, fleet.server, user)
    # the home page the login lands on answers 403 to a role that holds nothing it shows (the
    # fleet-only role): that page's console error is not the Fleet page's
    w.errors.clear()
    w.page.goto(fleet.url + "/fleet/fleet")
    cards = w.page.locator("#fleet-robots li.fleet-robot")
    expect(cards).to_have_count(20, timeout=SLOW)
    return cards


def test_the_page_shows_twenty_robots_the_estopped_first_and_filters(fleet, estopped, new_page):
    w = new_page(viewport={"width": 1280, "height": 900})
    page = w.page
    cards = open_fleet(w, fleet)
    expect(page.locator("nav#nav a", has_text="Fleet")).to_have_count(1)  # the menu entry
    flagged = page.locator(f'li.fleet-robot[data-robot="{estopped}"]')
    expect(flagged).to_have_attribute("data-state", "estop", timeout=SLOW)
    expect(flagged.locator(".fleet-state")).to_have_text("E-STOP")
    expect(flagged.locator(".fleet-estop")).to_have_text("engaged: fleet page test")
    expect(cards.first).to_have_attribute("data-robot", estopped)  # what needs a person comes first
    expect(page.locator("#fleet-counts")).to_have_text("20 robots: 19 online, 1 e-stopped, 0 offline")
    expect(page.locator('li.fleet-robot[data-state="online"]')).to_have_count(19)
    # twenty robots in the top bar's status strip: it stays inside the bar, the user menu in view
    expect(page.locator("#robot-status .status.robot")).to_have_count(20)
    bar = page.evaluate("""() => { const b = document.querySelector('header.topbar');
      const strip = document.querySelector('#robot-status').getBoundingClientRect();
      const menu = document.querySelector('.user-menu').getBoundingClientRect();
      return { scroll: b.scrollWidth, client: b.clientWidth, stripRight: strip.right, menuLeft: menu.left,
               menuRight: menu.right, width: innerWidth, page: document.documentElement.scrollWidth }; }""")
    assert bar["scroll"] <= bar["client"] and bar["stripRight"] <= bar["menuLeft"] and bar["menuRight"] <= bar["width"], bar

    page.fill("#fleet-search", "fleetbot1")  # fleetbot10 ... fleetbot19 (the lab's first is "fleetbot")
    expect(cards).to_have_count(10)
    page.fill("#fleet-search", "LONER")  # case does not matter
    expect(cards).to_have_count(1)
    expect(cards.first).to_have_attribute("data-robot", "loner")
    page.fill("#fleet-search", "no such robot")
    expect(cards).to_have_count(0)
    expect(page.locator("#fleet-empty")).to_be_visible()
    page.fill("#fleet-search", "")
    page.select_option("#fleet-state", "estop")
    expect(cards).to_have_count(1)
    expect(cards.first).to_have_attribute("data-robot", estopped)
    page.select_option("#fleet-state", "attention")
    expect(cards).to_have_count(1)
    page.select_option("#fleet-state", "online")
    expect(cards).to_have_count(19)
    page.wait_for_timeout(4500)  # two more polls: the filter holds across updates
    expect(cards).to_have_count(19)
    page.select_option("#fleet-state", "")
    expect(cards).to_have_count(20)

    page.locator('li.fleet-robot[data-robot="fleetbot3"] a.fleet-drive').click()
    page.wait_for_url(fleet.url + "/teleop/drive?robot=fleetbot3")
    assert w.errors == []


def test_a_robot_without_links_for_a_fleet_only_role(fleet, new_page):
    w = new_page(viewport={"width": 1280, "height": 900})
    cards = open_fleet(w, fleet, "fleetonly")
    expect(cards.first.locator(".fleet-camera")).to_be_visible()
    assert w.page.locator("a.fleet-drive, a.fleet-camera-link").count() == 0
    assert w.errors == []


def test_on_a_360_px_phone_nothing_scrolls_sideways(fleet, estopped, new_page):
    w = new_page(**PHONE)
    page = w.page
    open_fleet(w, fleet)
    expect(page.locator(f'li.fleet-robot[data-robot="{estopped}"]')).to_have_attribute("data-state", "estop")
    page.wait_for_timeout(700)
    found = page.evaluate("""() => {
      const doc = document.documentElement;
      const wide = [...document.querySelectorAll("#fleet *")].filter((el) => el.getBoundingClientRect().right > doc.clientWidth + 1)
        .slice(0, 4).map((el) => el.tagName + "." + el.className + " " + Math.round(el.getBoundingClientRect().right));
      const small = [...document.querySelectorAll("#fleet a, #fleet input, #fleet select")].filter((el) => {
        const r = el.getBoundingClientRect();
        return r.width < 40 || r.height < 40;  // finger-sized targets, as tests/e2e/test_phone.py asks
      }).map((el) => el.tagName + "." + el.className);
      return { scrollWidth: doc.scrollWidth, clientWidth: doc.clientWidth, wide, small };
    }""")
    assert found["clientWidth"] <= 360
    assert found["scrollWidth"] <= found["clientWidth"], found
    assert found["wide"] == [], found
    assert found["small"] == [], found
    assert w.errors == []
