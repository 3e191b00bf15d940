"""The diagnostics page in real Chromium against the simulated robot: live plots, the
illumination verdict following the sim's room light, and an alert banner on another page."""

import re

import pytest
from playwright.sync_api import expect
from robot_stack import ROBOT
from ui import ui_login

pytestmark = pytest.mark.e2e
CAMERA = f"{ROBOT}/front"


def plot_state(page, plot: str) -> tuple[int, float, str]:
    el = page.locator(f"#plot-{plot}")
    return int(el.get_attribute("data-points") or 0), float(el.get_attribute("data-last") or 0), el.get_attribute("data-series") or ""


def test_live_plots_illumination_verdict_and_alert_banner(stack, new_page):
    w = new_page()
    page = w.page
    ui_login(page, stack, "ada")
    page.goto(f"{stack.url}/diagnostics/overview")
    # (the page's CSP allows no eval, so wait on attributes rather than with a JS predicate)
    expect(page.locator("#plot-latency")).to_have_attribute("data-points", re.compile(r"^([3-9]|\d{2,})$"), timeout=15_000)
    # the camera is streamed for the monitor from when someone looks (not before): its series follows
    expect(page.locator("#plot-latency")).to_have_attribute("data-series", re.compile(re.escape(f"{CAMERA}.frame_age_ms")),
                                                            timeout=10_000)
    points, last, series = plot_state(page, "latency")
    assert f"{ROBOT}.latency_ms" in series and f"{CAMERA}.frame_age_ms" in series
    page.wait_for_timeout(2500)
    later_points, later_last, series = plot_state(page, "latency")
    assert later_last > last and later_points > points  # the plot keeps moving
    assert "browser.rtt_ms" in series
    # labels as a person knows them: this browser, the robot and camera by name, no socket address
    labels = page.locator("#plot-latency").get_attribute("data-labels").split(",")
    assert "this browser ↔ dashboard" in labels and f"dashboard ↔ {ROBOT}" in labels
    assert f"{CAMERA} frame age" in labels
    legend = page.locator("#plot-latency .u-legend .u-series:not(:first-child) .u-label").all_inner_texts()
    assert sorted(legend) == sorted(labels)
    assert not [t for t in legend if re.search(r"\d+\.\d+\.\d+\.\d+|:\d{2,5}\b|unix:|tcp:|\.rtt_ms|\.latency_ms", t)], legend
    assert "this browser ↔ dashboard: p50" in page.locator("#latency-stats").inner_text()
    page.wait_for_selector("canvas", state="attached")  # uPlot drew
    # the legends show the newest values without hovering, and list only series with data
    values = page.locator("#plot-latency .u-legend .u-series:not(:first-child) .u-value").all_inner_texts()
    assert values and all(v not in ("--", "") for v in values), values
    expect(page.locator("#plot-luminance")).to_have_attribute("data-series", f"{CAMERA}.luminance", timeout=15_000)
    inspect = page.locator("#graph button", has_text="Inspect").first
    expect(inspect).to_be_disabled(timeout=10_000)  # the simulator lists streams, it has no ROS graph
    expect(inspect).to_have_attribute("title", re.compile("needs a ROS robot"))
    card = page.locator(f'.illumination[data-camera="{CAMERA}"]')
    expect(card).to_have_attribute("data-verdict", "ok", timeout=15_000)
    expect(page.locator(f'#checks tr[data-check="{ROBOT}.link"]')).to_have_attribute("data-status", "ok")

    stack.robot.call("sim.set_illumination", {"value": 0.05})  # lights out in the room
    expect(card).to_have_attribute("data-verdict", "too_dark", timeout=30_000)  # after "unstable"
    expect(card.locator(".verdict")).to_have_text("too dark")

    other = new_page().page  # another page of the dashboard shows the alert
    ui_login(other, stack, "ada")
    other.goto(f"{stack.url}/camera/live")
    banner = other.locator(f'#alerts .alert[data-alert="{CAMERA}.illumination"]')
    expect(banner).to_be_visible(timeout=30_000)
    expect(banner).to_contain_text("too_dark")
    expect(banner.locator("a")).to_have_attribute("href", "/diagnostics/overview")
    page.reload()
    expect(page.locator("#events li", has_text=f"{CAMERA} illumination").first).to_be_visible(timeout=10_000)

    stack.robot.call("sim.set_illumination", {"value": 1.0})
    expect(banner).to_have_count(0, timeout=30_000)  # the banner goes when the room is fit again
    assert w.errors == []


def test_no_banner_for_a_role_without_diagnostics(stack, new_page):
    import requests
    from helpers import PASSWORD, cli

    admin = {"Authorization": f"Bearer {stack.admin_token}"}
    assert requests.post(f"{stack.url}/api/core/roles", json={"name": "guest"}, headers=admin, timeout=5).status_code == 201
    assert requests.put(f"{stack.url}/api/core/roles/guest/permissions", json={"permissions": ["core.view", "camera.view"]},
                        headers=admin, timeout=5).ok
    assert cli("users", "add", "gus", "--role", "guest", data_dir=stack.data_dir, input=PASSWORD + "\n").returncode == 0
    stack.robot.call("sim.set_illumination", {"value": 0.05})
    seer, guest = new_page().page, new_page().page
    ui_login(seer, stack, "val")  # viewers see diagnostics (and so its alerts) by default
    ui_login(guest, stack, "gus")
    for page in (seer, guest):
        page.goto(f"{stack.url}/camera/live")
    expect(seer.locator(f'#alerts .alert[data-alert="{CAMERA}.illumination"]')).to_be_visible(timeout=20_000)
    guest.wait_for_timeout(3500)  # a full alerts poll later
    assert guest.locator("#alerts .alert").count() == 0
    stack.robot.call("sim.set_illumination", {"value": 1.0})
