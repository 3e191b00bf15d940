"""Camera and teleop in real Chromium against the simulated robot (agent + dashboard as
`make run` starts them): what a learner sees and does on a phone and on a laptop."""

import math
import re
import time

import psutil
import pytest
import requests
from helpers import wait_for
from playwright.sync_api import expect
from robot_stack import ROBOT
from ui import ui_login

pytestmark = pytest.mark.e2e
PHONE = {"viewport": {"width": 390, "height": 844}, "is_mobile": True, "has_touch": True}


def open_drive(new_page, stack, user, **ctx):
    w = new_page(**ctx)
    ui_login(w.page, stack, user)
    w.page.goto(f"{stack.url}/teleop/drive")
    expect(w.page.locator("#drive-camera")).to_have_attribute("data-offline", "0", timeout=10_000)
    return w


def take_control(page):
    page.click("#acquire")
    expect(page.locator("#lease-text")).to_have_text("You are driving.", timeout=5000)


def test_camera_views_show_frames_that_change(stack, new_page):
    w = new_page()
    ui_login(w.page, stack, "val")
    w.page.goto(f"{stack.url}/camera/live")
    socket_img = w.page.locator(f'section[data-camera="{ROBOT}/front"] img.camera-socket')
    expect(socket_img).to_have_attribute("data-offline", "0", timeout=10_000)
    first = int(socket_img.get_attribute("data-seq"))
    w.page.wait_for_timeout(500)
    assert int(socket_img.get_attribute("data-seq")) >= first + 5  # new frames keep coming
    assert float(socket_img.get_attribute("data-age")) < 500  # and they are fresh
    w.page.click(f'section[data-camera="{ROBOT}/front"] .camera-mjpeg-box summary')
    mjpeg = w.page.locator(f'section[data-camera="{ROBOT}/front"] img.camera-mjpeg')
    # polled from here: the page's CSP forbids eval, which JS-predicate waiting may need
    assert wait_for(lambda: mjpeg.evaluate("el => el.naturalWidth") == 640, 10, 0.1)
    # the <img> is a live stream, not a still: shots taken over a few seconds differ (not any two:
    # the sim's sensor noise repeats every 8 frames, and a loaded CI browser repaints late)
    shots = {mjpeg.screenshot()}
    deadline = time.monotonic() + 5
    while len(shots) < 2 and time.monotonic() < deadline:
        w.page.wait_for_timeout(250)
        shots.add(mjpeg.screenshot())
    assert len(shots) > 1, "the MJPEG view showed one still image for 5 s"
    assert w.errors == []


def test_joystick_drag_on_a_phone_moves_the_robot_and_release_stops_it(stack, new_page):
    w = open_drive(new_page, stack, "ada", **PHONE)
    page = w.page
    take_control(page)
    start = stack.state()["pose"]
    box = page.locator("#joystick").bounding_box()
    x0, y0 = box["x"] + box["width"] / 2, box["y"] + box["height"] / 2
    cdp = page.context.new_cdp_session(page)
    touch = lambda kind, pts: cdp.send("Input.dispatchTouchEvent", {"type": kind, "touchPoints": pts})  # noqa: E731
    touch("touchStart", [{"x": x0, "y": y0}])
    for i in range(1, 11):
        touch("touchMove", [{"x": x0, "y": y0 - 6 * i}])  # drag up: forward
        page.wait_for_timeout(20)
    speeds = []
    for _ in range(30):  # hold for about 1.5 s
        touch("touchMove", [{"x": x0 + 0.1, "y": y0 - 60}])
        page.wait_for_timeout(50)
        speeds.append(stack.speed())
    # the fastest moment of the hold: a short video stall on the phone rightly holds motion
    moving = max(speeds)
    seen = (page.locator("#hold-reason").inner_text(), page.locator("#acked").inner_text(), speeds[-5:])
    touch("touchEnd", [])
    released = time.time()
    assert stack.wait(lambda: stack.speed() == 0.0, timeout=2.0)
    assert time.time() - released < 0.3 + 0.1  # within 0.3 s (plus one state poll)
    end = stack.state()["pose"]
    assert moving > 0.1, seen
    heading = start["yaw"]
    forward = (end["x"] - start["x"]) * math.cos(heading) + (end["y"] - start["y"]) * math.sin(heading)
    assert forward > 0.1  # it went the way the stick was dragged
    assert w.errors == []


def test_keyboard_driving_and_closing_the_page_stops_the_robot(stack, new_page):
    w = open_drive(new_page, stack, "ada")
    page = w.page
    take_control(page)
    start = stack.state()["pose"]
    page.keyboard.down("KeyW")
    assert stack.wait(lambda: stack.speed() > 0.1, timeout=3)
    page.wait_for_timeout(500)
    expect(page.locator("#acked")).to_contain_text("m/s")
    page.keyboard.up("KeyW")
    assert stack.wait(lambda: stack.speed() == 0.0, timeout=1)
    assert stack.state()["pose"]["x"] - start["x"] > 0.05  # heading east: forward is +x
    expect(page.locator("#rtt")).to_contain_text("ms")
    page.keyboard.down("ArrowUp")
    assert stack.wait(lambda: stack.speed() > 0.1, timeout=3)
    page.close()  # the key is still down: the page goes away mid-drive
    closed = time.time()
    assert stack.wait(lambda: stack.speed() == 0.0, timeout=2)
    assert time.time() - closed < 0.8


def test_second_user_cannot_drive_until_granted(stack, new_page):
    ada = open_drive(new_page, stack, "ada").page
    bob = open_drive(new_page, stack, "bob").page
    take_control(ada)
    expect(bob.locator("#lease-text")).to_have_text("ada is driving.", timeout=5000)
    bob.keyboard.down("KeyW")
    bob.wait_for_timeout(600)
    bob.keyboard.up("KeyW")
    assert stack.speed() == 0.0  # bob's keys did nothing
    bob.click("#acquire")  # "Ask for control"
    grant = ada.locator('#requests button[data-grant="bob"]')
    expect(grant).to_be_visible(timeout=5000)
    grant.click()
    expect(bob.locator("#lease-text")).to_have_text("You are driving.", timeout=5000)
    expect(ada.locator("#lease-text")).to_have_text("bob is driving.", timeout=5000)
    bob.keyboard.down("KeyW")
    assert stack.wait(lambda: stack.speed() > 0.1, timeout=3)
    bob.keyboard.up("KeyW")
    assert stack.wait(lambda: stack.speed() == 0.0, timeout=1)
    audit = requests.get(f"{stack.url}/api/core/audit", timeout=5,
                         headers={"Authorization": f"Bearer {stack.admin_token}"}).json()
    assert any(e["action"] == "teleop_grant" and e["actor"] == "ada" and e["detail"]["to"] == "bob" for e in audit)


def test_estop_stops_and_latches_until_cleared(stack, new_page):
    page = open_drive(new_page, stack, "ada").page
    take_control(page)
    page.keyboard.down("KeyW")
    assert stack.wait(lambda: stack.speed() > 0.1, timeout=3)
    page.click("#estop")
    assert stack.wait(lambda: stack.speed() == 0.0, timeout=1)
    audit = requests.get(f"{stack.url}/api/core/audit", timeout=5,
                         headers={"Authorization": f"Bearer {stack.admin_token}"}).json()
    assert any(e["action"] == "teleop_estop" and e["actor"] == "ada" for e in audit)
    page.keyboard.up("KeyW")
    expect(page.locator("#estop")).to_have_attribute("data-engaged", "true", timeout=3000)
    page.keyboard.down("KeyW")
    page.wait_for_timeout(700)
    assert stack.speed() == 0.0 and stack.state()["estop"] is True  # latched
    page.keyboard.up("KeyW")
    page.click("#clear-estop")
    expect(page.locator("#estop")).to_have_attribute("data-engaged", "false", timeout=3000)
    page.keyboard.down("KeyW")
    assert stack.wait(lambda: stack.speed() > 0.1, timeout=3)
    page.keyboard.up("KeyW")


def test_frozen_camera_holds_motion(stack, new_page):
    page = open_drive(new_page, stack, "ada").page
    take_control(page)
    page.keyboard.down("KeyW")
    assert stack.wait(lambda: stack.speed() > 0.1, timeout=3)
    stack.robot.call("sim.pause_camera", {"paused": True})
    frozen = time.time()
    assert stack.wait(lambda: stack.speed() == 0.0, timeout=2)
    assert time.time() - frozen < 0.5 + 0.4  # the 0.5 s threshold, braking, the state poll
    expect(page.locator("#hold-reason")).to_contain_text("video", timeout=2000)
    page.wait_for_timeout(500)
    assert stack.speed() == 0.0  # still held while the key is down
    stack.robot.call("sim.pause_camera", {"paused": False})
    assert stack.wait(lambda: stack.speed() > 0.1, timeout=3)  # fresh frames: driving resumes
    page.keyboard.up("KeyW")
    assert stack.wait(lambda: stack.speed() == 0.0, timeout=1)


def dashboard_processes(stack) -> list[psutil.Process]:
    """The `dashboard serve` processes that scripts/run-dev.sh started: gunicorn's master (the
    command exec'd as dashboard/server_master.py) and its worker, which answers; not the agent."""
    children = psutil.Process(stack.proc.pid).children(recursive=True)
    return [p for p in children if any(part == "serve" or part.endswith("server_master.py") for part in p.cmdline())]


def test_a_slow_moment_holds_motion_and_the_page_drives_again_by_itself(stack, new_page):
    page = open_drive(new_page, stack, "ada").page
    take_control(page)
    page.keyboard.down("KeyW")
    assert stack.wait(lambda: stack.speed() > 0.1, timeout=3)
    dashboard = dashboard_processes(stack)
    assert dashboard
    for p in dashboard:
        p.suspend()  # SIGSTOP: a Wi-Fi hiccup or a loaded host, as the browser sees it
    time.sleep(0.6)
    for p in dashboard:
        p.resume()
    hold = page.locator("#hold-reason")
    expect(hold).to_contain_text("commands are slow", timeout=3000)
    expect(hold).to_contain_text("resuming once answers stay under")  # it says what it waits for
    page.keyboard.up("KeyW")
    assert stack.wait(lambda: stack.speed() == 0.0, timeout=2)
    expect(hold).to_be_hidden(timeout=5000)  # the pings went on: the hold cleared by itself
    page.keyboard.down("KeyW")
    assert stack.wait(lambda: stack.speed() > 0.1, timeout=3)  # no reload
    page.keyboard.up("KeyW")
    assert stack.wait(lambda: stack.speed() == 0.0, timeout=1)
    expect(page.locator("#rtt")).to_contain_text("ms")


def test_robot_says_clears_on_release_space_estops_and_the_chip_names_the_robot(stack, new_page):
    w = open_drive(new_page, stack, "ada")
    page = w.page
    expect(page.locator(f'#robot-status .status.robot[data-robot="{ROBOT}"] .robot-name')).to_have_text(ROBOT)
    expect(page.locator(".keys")).to_contain_text("Space")
    take_control(page)
    page.keyboard.down("KeyW")
    assert stack.wait(lambda: stack.speed() > 0.1, timeout=3)
    expect(page.locator("#acked")).to_contain_text("m/s")
    page.keyboard.up("KeyW")
    expect(page.locator("#acked")).to_have_text("stopped")  # not the last speed the robot acknowledged
    assert stack.wait(lambda: stack.speed() == 0.0, timeout=1)
    page.keyboard.down("KeyW")
    assert stack.wait(lambda: stack.speed() > 0.1, timeout=3)
    page.keyboard.press("Space")  # the keyboard e-stop, with W still held
    assert stack.wait(lambda: stack.speed() == 0.0, timeout=1)
    expect(page.locator("#estop")).to_have_attribute("data-engaged", "true", timeout=3000)
    expect(page.locator("#acked")).to_have_text("stopped (e-stop)")
    page.wait_for_timeout(500)
    assert stack.speed() == 0.0 and stack.state()["estop"] is True
    page.keyboard.up("KeyW")
    page.click("#clear-estop")  # focused now: Space must e-stop again, not "click" Clear
    expect(page.locator("#estop")).to_have_attribute("data-engaged", "false", timeout=3000)
    page.keyboard.press("Space")
    expect(page.locator("#estop")).to_have_attribute("data-engaged", "true", timeout=3000)
    page.wait_for_timeout(300)
    assert stack.state()["estop"] is True
    page.click("#clear-estop")
    expect(page.locator("#estop")).to_have_attribute("data-engaged", "false", timeout=3000)
    page.keyboard.press("Escape")
    expect(page.locator("#estop")).to_have_attribute("data-engaged", "true", timeout=3000)
    assert w.errors == []


def test_a_viewer_is_told_they_can_view_not_drive_and_who_clears_an_estop(stack, new_page):
    w = open_drive(new_page, stack, "val")
    page = w.page
    notice = page.locator("#view-only")
    expect(notice).to_contain_text("You can view, not drive")
    expect(notice).to_contain_text("teleop.override")
    for hidden in ("#joystick", "#speed", "#acquire", "#clear-estop"):
        expect(page.locator(hidden)).to_be_hidden()
    page.keyboard.press("Escape")  # a viewer may stop the robot
    expect(page.locator("#estop")).to_have_attribute("data-engaged", "true", timeout=3000)
    expect(page.locator("#clear-estop")).to_be_hidden()
    expect(page.locator("#estop-note")).to_have_text("e-stop by val. An operator (teleop.override) can clear it.")
    assert stack.state()["estop"] is True
    assert w.errors == []


def test_measured_telemetry_shows_and_reset_puts_the_simulated_robot_back_at_its_start(stack, new_page):
    w = open_drive(new_page, stack, "ada")
    page = w.page
    expect(page.locator("#tm-battery")).to_have_text(re.compile(r"^\d+ %$"))
    expect(page.locator("#tm-tof")).to_have_text(re.compile(r"^\d\.\d\d m$"))
    expect(page.locator("#tm-imu")).to_contain_text("yaw rate")
    expect(page.locator("#reset")).to_be_hidden()  # only the driver resets
    take_control(page)
    start = stack.state()["pose"]
    page.keyboard.down("KeyW")
    assert stack.wait(lambda: stack.speed() > 0.1, timeout=3)
    page.wait_for_timeout(800)
    page.keyboard.up("KeyW")
    assert stack.wait(lambda: stack.speed() == 0.0, timeout=1)
    moved = stack.state()["pose"]
    assert math.dist((moved["x"], moved["y"]), (start["x"], start["y"])) > 0.1
    page.click("#reset")
    assert stack.wait(lambda: math.dist((stack.state()["pose"]["x"], stack.state()["pose"]["y"]),
                                        (start["x"], start["y"])) < 0.02, timeout=3)
    assert w.errors == []
