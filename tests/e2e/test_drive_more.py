"""The Drive page's map, LEDs and recordings in real Chromium against the simulated robot (agent
+ dashboard as `make run` starts them), and the race that showed 'You are driving in another
window' right after Take control: what a person sees and does."""

import json
import re
import subprocess
import sys
import time
from pathlib import Path

import pytest
import requests
from helpers import wait_for
from playwright.sync_api import expect
from robot_stack import ROBOT
from test_drive import PHONE, open_drive, take_control
from ui import ui_login

pytestmark = pytest.mark.e2e
RERUN = Path(sys.executable).parent / "rerun"


def hold_key(page, key, seconds):
    page.keyboard.down(key)
    page.wait_for_timeout(int(seconds * 1000))
    page.keyboard.up(key)


def pose_of(page):
    pose = page.locator("#drive-map").get_attribute("data-pose")
    return tuple(float(v) for v in pose.split(",")) if pose else None


def test_the_map_shows_the_robot_and_its_trail_grows_as_it_drives(stack, new_page):
    w = open_drive(new_page, stack, "ada", **PHONE)
    page = w.page
    svg = page.locator("#drive-map")
    expect(svg).to_be_visible()
    expect(svg).to_have_attribute("data-pose", re.compile(r"."), timeout=5000)
    expect(page.locator("#map-note")).to_be_hidden()
    assert svg.locator("rect").count() >= 12  # the loop's 4 x 3 tiles
    start = pose_of(page)
    truth = stack.state()["pose"]
    assert abs(start[0] - truth["x"]) < 0.1 and abs(start[1] - truth["y"]) < 0.1  # the map frame, noise aside
    take_control(page)
    trail_before = int(svg.get_attribute("data-trail") or 0)
    hold_key(page, "KeyW", 2.0)
    assert wait_for(lambda: stack.speed() < 0.02, 3)
    page.wait_for_timeout(600)  # the next pushes
    end = pose_of(page)
    moved = ((end[0] - start[0]) ** 2 + (end[1] - start[1]) ** 2) ** 0.5
    assert moved > 0.15, (start, end, stack.state()["pose"], page.locator("#hold-reason").inner_text(),
                          w.errors)
    assert int(svg.get_attribute("data-trail")) >= trail_before + 3
    points = svg.locator("polyline.trajectory").get_attribute("points").split()
    assert len(points) >= 4  # a line along the drive, not a dot
    marker = svg.locator(".robot-marker").get_attribute("transform")
    assert marker.startswith(f"translate({end[0]:.2f}") or marker.startswith(f"translate({end[0]:.1f}"), (marker, end)
    # Reset to start jumps back: the trail starts again instead of drawing a line across the map
    page.click("#reset")
    assert wait_for(lambda: int(svg.get_attribute("data-trail") or 0) <= 2, 5)
    assert w.errors == []


def test_leds_set_by_the_driver_are_reflected_by_the_robot_and_viewers_cannot_set_them(stack, new_page):
    w = open_drive(new_page, stack, "ada")
    page = w.page
    red = page.locator('.led-preset[data-colour="#ff0000"]')
    expect(red).to_be_disabled()  # not the driver yet
    take_control(page)
    expect(red).to_be_enabled()
    red.click()
    expect(page.locator('#led-shown [data-led="front_left"]')).to_have_attribute("data-colour", "#ff0000", timeout=5000)
    expect(page.locator('#led-shown [data-led="back_right"]')).to_have_attribute("data-colour", "#ff0000")
    leds = stack.robot.call("state")["measured"]["leds"]  # the robot itself says so
    assert leds["front_left"] == {"r": 1.0, "g": 0.0, "b": 0.0}, leds
    page.fill("#led-colour", "#0000ff")
    page.click("#led-apply")
    assert wait_for(lambda: stack.robot.call("state")["measured"]["leds"]["center"]["b"] == 1.0, 5)

    # a viewer sees the colours but gets no controls, and the server refuses the call anyway
    v = open_drive(new_page, stack, "val")
    expect(v.page.locator('#led-shown [data-led="center"]')).to_have_attribute("data-colour", "#0000ff", timeout=5000)
    assert v.page.locator(".led-preset").count() == 0
    expect(v.page.locator("#led-note")).to_have_text("Only the driver sets the LEDs.")
    ack = emit(v.page, "leds", {"robot": ROBOT, "leds": {"center": {"r": 0, "g": 1, "b": 0}}})
    assert ack["ok"] is False and "teleop.drive" in ack["error"]["message"], ack
    # an operator who does not drive is refused too, and bad values are refused before the robot
    b = open_drive(new_page, stack, "bob")
    ack = emit(b.page, "leds", {"robot": ROBOT, "leds": {"center": {"r": 0, "g": 1, "b": 0}}})
    assert ack["ok"] is False and ack["error"]["code"] == "not_driver", ack
    for bad in ({"nose": {"r": 1, "g": 0, "b": 0}}, {"center": {"r": 2, "g": 0, "b": 0}}, {"center": {"r": 1}}, {}, "red"):
        ack = emit(page, "leds", {"robot": ROBOT, "leds": bad})
        assert ack["ok"] is False and ack["error"]["code"] == "invalid", (bad, ack)
    assert stack.robot.call("state")["measured"]["leds"]["center"]["b"] == 1.0  # unchanged
    assert w.errors == [] and v.errors == []


def emit(page, event, data):
    """``event`` sent on a second /teleop connection of this page's session; its answer."""
    return page.evaluate("""([event, data]) => new Promise((resolve) => {
        const s = window.io("/teleop", window.dashboard.socketOptions());
        s.timeout(5000).emit(event, data, (err, ack) => { s.close(); resolve(err ? { ok: false, error: { code: "timeout", message: String(err) } } : ack); });
    })""", [event, data])


def rrd_verify(path: Path) -> subprocess.CompletedProcess:
    return subprocess.run([str(RERUN), "rrd", "verify", str(path)], capture_output=True, text=True, timeout=120,
                          env={"HOME": str(path.parent), "PATH": "/usr/bin:/bin"})


def test_record_a_drive_then_it_is_listed_downloadable_a_valid_rrd_and_deletable(stack, new_page, tmp_path):
    w = open_drive(new_page, stack, "ada")
    page = w.page
    expect(page.locator("#record")).to_be_hidden()  # only the driver records
    take_control(page)
    record = page.locator("#record")
    expect(record).to_be_visible()
    record.click()
    expect(record).to_have_attribute("data-recording", "true", timeout=5000)
    expect(page.locator("#record-status")).to_contain_text("Recording (ada)")
    hold_key(page, "KeyW", 1.5)
    page.wait_for_timeout(500)
    record.click()
    expect(record).to_have_attribute("data-recording", "false", timeout=5000)
    item = page.locator("#recordings li.recording").first
    expect(item).to_be_visible(timeout=5000)
    expect(item.locator(".recording-download")).to_be_visible()
    expect(item.locator(".recording-delete")).to_be_visible()  # her own
    listed = requests.get(stack.url + page.locator("#drive").get_attribute("data-recordings-url"), timeout=5,
                          headers={"Authorization": f"Bearer {stack.token}"}).json()
    assert len(listed) == 1 and listed[0]["user"] == "ada" and listed[0]["stopped_because"] == "stopped", listed
    assert listed[0]["frames"] >= 20 and listed[0]["commands"] >= 10 and listed[0]["poses"] >= 10, listed
    # the download as the page links it, with a viewer's token: a valid rerun file
    href = item.locator(".recording-download").get_attribute("href")
    got = requests.get(stack.url + href, timeout=30, headers={"Authorization": f"Bearer {stack.token}"})
    assert got.status_code == 200 and got.content[:4] == b"RRF2", got.content[:8]
    rrd = tmp_path / "drive.rrd"
    rrd.write_bytes(got.content)
    verified = rrd_verify(rrd)
    assert verified.returncode == 0, verified.stdout + verified.stderr
    # anonymous: refused
    assert requests.get(stack.url + href, timeout=5).status_code in (401, 403)

    # a viewer sees the list but has no Record button, cannot start one, and cannot delete
    v = open_drive(new_page, stack, "val")
    expect(v.page.locator("#recordings li.recording")).to_have_count(1, timeout=5000)
    assert v.page.locator("#record").count() == 0
    assert v.page.locator(".recording-delete").count() == 0
    ack = emit(v.page, "record_start", {"robot": ROBOT})
    assert ack["ok"] is False and "teleop.drive" in ack["error"]["message"], ack
    delete_url = listed[0]["urls"]["delete"] if "delete" in listed[0]["urls"] else href.replace(".rrd", "")
    assert requests.delete(stack.url + delete_url, timeout=5,
                           headers={"Authorization": f"Bearer {stack.token}"}).status_code == 403

    # the owner deletes it from the page
    page.on("dialog", lambda d: d.accept())
    item.locator(".recording-delete").click()
    expect(page.locator("#recordings li.recording")).to_have_count(0, timeout=5000)
    expect(page.locator("#recordings-empty")).to_be_visible()
    assert w.errors == [] and v.errors == []


def test_a_recording_stops_when_the_lease_ends(stack, new_page):
    w = open_drive(new_page, stack, "ada")
    page = w.page
    take_control(page)
    page.click("#record")
    expect(page.locator("#record")).to_have_attribute("data-recording", "true", timeout=5000)
    page.wait_for_timeout(500)
    page.click("#release")
    item = page.locator("#recordings li.recording").first
    expect(item).to_contain_text("stopped: the lease ended", timeout=5000)
    expect(page.locator("#record")).to_be_hidden()
    # closing the page while recording stops it too
    take_control(page)
    page.click("#record")
    expect(page.locator("#record")).to_have_attribute("data-recording", "true", timeout=5000)
    page.close()
    url = f"{stack.url}/api/teleop/{ROBOT}/recordings"
    headers = {"Authorization": f"Bearer {stack.token}"}
    assert wait_for(lambda: not any(r["recording"] for r in requests.get(url, headers=headers, timeout=5).json()), 5)
    listed = requests.get(url, headers=headers, timeout=5).json()
    assert [r["stopped_because"] for r in listed] == ["the lease ended", "the lease ended"], listed


def test_take_control_is_not_undone_by_a_state_read_before_it(stack, new_page):
    """The race behind 'You are driving in another window' right after Take control: a state
    read before the acquire (a push, the join's answer, formerly the REST poll) that arrives
    after its answer. Here that late state is delivered by the test, on the page's own socket."""
    w = new_page()
    ui_login(w.page, stack, "ada")
    sockets = []

    def route(ws):
        server = ws.connect_to_server()  # pass everything through, both ways
        sockets.append(ws)
        ws.on_message(lambda m: server.send(m))
        server.on_message(lambda m: (seen.append(m) if isinstance(m, str) else None, ws.send(m)))

    seen = []
    w.page.route_web_socket("**/socket.io/**", route)
    w.page.goto(f"{stack.url}/teleop/drive")
    expect(w.page.locator("#lease-text")).to_have_text("Nobody is driving.", timeout=10_000)
    stale = next(json.loads(m[m.index("["):]) for m in reversed(seen)
                 if m.startswith("42/teleop,") and '"state"' in m[:40])[1]
    assert stale["lease"]["holder"] is None and stale["lease"]["yours"] is False
    take_control(w.page)
    # every text the lease line shows from now on (sampling could miss a 200 ms flicker)
    w.page.evaluate("""() => { window.leaseTexts = [];
        new MutationObserver(() => window.leaseTexts.push(document.getElementById("lease-text").textContent))
          .observe(document.getElementById("lease-text"), { childList: true, characterData: true, subtree: true }); }""")
    for ws in sockets:  # the old news arrives now (engine.io message, socket.io event on /teleop)
        ws.send("42/teleop," + json.dumps(["state", stale]))
    w.page.wait_for_timeout(1500)
    texts = w.page.evaluate("() => window.leaseTexts")
    assert texts and set(texts) == {"You are driving."}, ("an older state undid Take control", texts, stale["lease"])
    assert w.errors == []


def test_the_fullscreen_button_draws_an_svg_icon_not_a_glyph(stack, new_page):
    """Issue 16 point 14: the glyph rendered as an empty box on phones without it."""
    w = new_page(**PHONE)
    ui_login(w.page, stack, "val")
    w.page.goto(f"{stack.url}/camera/live")
    button = w.page.locator(f'section[data-camera="{ROBOT}/front"] .camera-fullscreen')
    icon = button.locator(".icon-fullscreen")
    expect(icon).to_be_visible(timeout=10_000)
    assert button.inner_text().strip() == ""  # no text glyph left
    box = icon.bounding_box()
    assert box["width"] >= 16 and box["height"] >= 16
    mask = icon.evaluate("el => getComputedStyle(el).webkitMaskImage || getComputedStyle(el).maskImage")
    assert "fullscreen.svg" in mask, mask
    svg = requests.get(mask.split('"')[1], timeout=5, cookies={c["name"]: c["value"] for c in w.context.cookies()})
    assert svg.status_code == 200 and svg.headers["Content-Type"].startswith("image/svg+xml") and b"<path" in svg.content
    # the icon is painted (not transparent): some pixels of the button differ from its background
    import cv2
    import numpy as np

    pixels = cv2.imdecode(np.frombuffer(icon.screenshot(), np.uint8), cv2.IMREAD_GRAYSCALE)
    assert int(pixels.max()) - int(pixels.min()) > 80, "the icon's box is blank"
    assert w.errors == []


def test_a_drive_recording_opens_in_the_rerun_viewer_through_the_dashboard(stack, new_page):
    w = open_drive(new_page, stack, "ada", viewport={"width": 1280, "height": 900})
    page = w.page
    take_control(page)
    page.click("#record")
    expect(page.locator("#record")).to_have_attribute("data-recording", "true", timeout=5000)
    page.wait_for_timeout(1000)
    page.click("#record")
    viewer = page.locator("#recordings li.recording .recording-viewer").first
    expect(viewer).to_be_visible(timeout=5000)
    href = viewer.get_attribute("href")
    assert href.startswith("/autolab/viewer/?url=")  # the Autolab's viewer mount, linked by url_for
    fetched = []
    page.on("requestfinished", lambda r: fetched.append(r.url))
    page.goto(f"{stack.url}{href}")
    expect(page.locator("canvas")).to_have_count(1, timeout=30_000)
    deadline = time.time() + 30
    while not any("/api/teleop/" in u and u.endswith(".rrd") for u in fetched):  # loaded from the dashboard
        assert time.time() < deadline, fetched
        page.wait_for_timeout(200)
    assert all(u.startswith(stack.url) or not u.startswith("http://127.0.0.1") for u in fetched)


def test_the_map_is_hidden_with_a_note_while_the_robot_reports_no_position(stack, new_page):
    """The simulator always has a position: states without one are delivered on the page's own
    socket (newer than any it has seen), then the robot's own states show the map again."""
    w = new_page()
    ui_login(w.page, stack, "val")
    sockets, seen = [], []

    def route(ws):
        server = ws.connect_to_server()
        sockets.append(ws)
        ws.on_message(lambda m: server.send(m))
        server.on_message(lambda m: (seen.append(m) if isinstance(m, str) else None, ws.send(m)))

    w.page.route_web_socket("**/socket.io/**", route)
    w.page.goto(f"{stack.url}/teleop/drive")
    svg = w.page.locator("#drive-map")
    expect(svg).to_have_attribute("data-pose", re.compile(r"."), timeout=10_000)
    w.page.evaluate("""() => { window.mapSeen = [];
        const svg = document.getElementById("drive-map"), note = document.getElementById("map-note");
        new MutationObserver(() => window.mapSeen.push([svg.hasAttribute("hidden"), note.hidden, note.textContent]))
          .observe(svg, { attributes: true, attributeFilter: ["hidden"] }); }""")
    latest = [json.loads(m[m.index("["):])[1] for m in seen if m.startswith("42/teleop,") and '"state"' in m[:40]][-1]
    for k in range(1, 7):  # numbered a few seconds of pushes ahead (about 10 reads a second), so none comes between
        lost = {**latest, "pose": None, "pose_source": None, "lease": {**latest["lease"], "rev": latest["lease"]["rev"] + 40 + k}}
        for ws in sockets:
            ws.send("42/teleop," + json.dumps(["state", lost]))
    assert wait_for(lambda: [False, True] in [s[:2] for s in w.page.evaluate("() => window.mapSeen")], 20), \
        w.page.evaluate("() => window.mapSeen")  # hidden, then shown again by the robot's own states
    hidden = next(s for s in w.page.evaluate("() => window.mapSeen") if s[0])
    assert hidden[1] is False and "reports no position right now" in hidden[2], hidden
    expect(svg).to_be_visible()
    expect(w.page.locator("#map-note")).to_be_hidden()
    assert w.errors == []
