"""The course's view, in a real Chromium with third-party cookies blocked: a course page on the
platform's origin (localhost, another site than the dashboard's 127.0.0.1) frames the tool; the
launch runs inside the iframe (its state bound to the browser through the platform's
client-side postMessage storage), the learner sees the exercise, its realtime connection comes
up with the tab's credential, they see their own practice robot's camera, take control and
drive it, open code-server on the exercise folder, run the check, the grade reaches the
platform by AGS, and "open in a new window" works. Without the platform's storage the frame offers a new window, where the login's
cookie is first-party; someone else's launch form posted into the frame is refused."""

from __future__ import annotations

import shutil

import pytest
from helpers import ROOT
from lti_platform import Platform
from lti_support import start_world
from servers import AgentProcess

CHROMIUM = shutil.which("chromium") or "/usr/bin/chromium"
ROBOT = "duckiebot"
LEARNER_PERMISSIONS = ["lti.learn", "ide.view", "ide.code", "ide.desktop", "camera.view", "teleop.view", "teleop.drive"]
CODE_SERVER = ROOT / ".tools" / "code-server" / "bin" / "code-server"
ARGS = ["--headless", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
        "--disable-background-networking", "--disable-component-update", "--disable-sync",
        "--test-third-party-cookie-phaseout"]  # Chrome's switch: third-party cookies blocked


@pytest.fixture(scope="module")
def course(tmp_path_factory):
    assert CODE_SERVER.exists(), "code-server is missing: run `make test` (it installs it into .tools/)"
    # a simulated robot linked to the dashboard, for the shared exercises' Drive page (a few
    # camera frames a second: enough to see one, less load on a shared machine); practice-drive's
    # learners get a practice robot of their own, which the dashboard starts
    agent = AgentProcess(tmp_path_factory.mktemp("agent"), "--fps", "4", robot=ROBOT)
    try:
        # the platform's learners may use the IDE and drive (each exercise's grant is narrower)
        world = start_world(tmp_path_factory, Platform(hostname="localhost"), learner_role="learner",
                            learner_permissions=LEARNER_PERMISSIONS,
                            server_args=("--robot", agent.address, "--robot-token-file", str(agent.token_file)),
                            settings=f'[packages.ide]\nrunner = "local"\nprograms = {{ code-server = "{CODE_SERVER}" }}\n'
                                     '[packages.lti]\nlearner_robot_fps = 4\nlearner_desktop = true\n')
    except BaseException:
        agent.stop()
        raise
    yield world
    world.server.stop()
    world.platform.stop()
    agent.stop()


@pytest.fixture(scope="module")
def chromium(playwright):
    if not shutil.which("chromium"):
        pytest.fail("chromium is not installed: run `make test` (it installs Debian's chromium as root)")
    browser = playwright.chromium.launch(executable_path=CHROMIUM, args=ARGS)
    yield browser
    browser.close()


def tool_frame(page, timeout_s: float = 60):
    """The course page's frame of the tool, once it shows the exercise page (after the login, the
    platform's authentication and the launch's confirmation), or a clear failure naming the page
    it stayed on: a locator started while the frame was still on its way at times never
    answered, even past its own timeout."""
    import time
    import urllib.parse

    deadline = time.time() + timeout_s
    while True:
        # asked again each time: a cross-site navigation can move the frame to another renderer
        # process, and a Frame object held from before may go on reporting its old URL
        frame = page.wait_for_selector("#tool").content_frame()
        if frame is not None and urllib.parse.urlsplit(frame.url).path == "/lti/launch/confirm":
            break
        # under load the element's frame went on reporting the platform's /auth page once the
        # launch had been accepted (the server's log had it): the page's own list of its frames
        found = next((f for f in page.frames if f.parent_frame == page.main_frame
                      and urllib.parse.urlsplit(f.url).path == "/lti/launch/confirm"), None)
        if found is not None:
            frame = found
            break
        if time.time() > deadline:
            pytest.fail(f"the tool's frame stayed on {frame.url if frame else None}")  # (evaluate would wait)
        page.wait_for_timeout(200)
    frame.wait_for_load_state("domcontentloaded")
    return frame


def learner_credential(tool) -> str:
    """The tab's credential of the exercise page in the course's frame (its data-grant)."""
    return tool.locator("body").get_attribute("data-grant")


def test_the_course_flow_camera_drive_code_check_and_grade(course, chromium):
    """Issue 19's whole flow in the course's iframe, third-party cookies blocked: the learner sees
    the camera of their own practice robot, takes control, drives it (the robot's measured
    speed), opens code-server on the exercise folder, runs the exercise's check, and the platform
    receives the grade by AGS; "open in a new window" gives the same exercise."""
    import urllib.parse

    import requests
    from helpers import wait_for
    from playwright.sync_api import expect

    course.reset()  # this test's accounts and grades only
    context = chromium.new_context()
    errors: list[str] = []
    try:
        page = context.new_page()
        page.on("pageerror", lambda e: errors.append(str(e)))
        page.goto(f"{course.platform.url}/course/practice-drive?user=zoe")
        expect(page.get_by_role("heading", name="Course unit: practice-drive")).to_be_visible()
        tool = tool_frame(page)
        expect(tool.get_by_role("heading", name="Drive your own robot (test)")).to_be_visible(timeout=15000)
        # the page's Socket.IO connection authenticated with the tab's credential, no cookie
        expect(tool.locator("#connection-status")).to_have_attribute("data-state", "online", timeout=15000)
        expect(tool.get_by_role("heading", name="Camera and driving")).to_be_visible()
        credential = learner_credential(tool)
        assert credential
        src = tool.locator(".lti-drive-frame").get_attribute("src")
        query = urllib.parse.parse_qs(urllib.parse.urlsplit(src).query)
        robot = query["robot"][0]
        assert robot.startswith("learner-") and query["grant"] == [credential], src  # zoe's own robot

        def state(name: str) -> requests.Response:
            return requests.get(f"{course.server.url}/api/teleop/{name}/state", timeout=10,
                                headers={"Authorization": f"Bearer {credential}"})

        assert state(ROBOT).status_code == 404  # the lab's robot is not this exercise's

        # the camera, and driving, in the embedded Drive page of the learner's robot
        drive = tool.wait_for_selector(".lti-drive-frame").content_frame()
        expect(drive.locator("#connection-status")).to_have_attribute("data-state", "online", timeout=30000)
        camera = drive.locator("#drive-camera")
        expect(camera).to_be_visible(timeout=15000)
        assert wait_for(lambda: camera.evaluate("img => img.complete && img.naturalWidth > 0"), 30, 0.5), \
            "the camera image got no frame"
        drive.get_by_role("button", name="Take control").click()
        expect(drive.get_by_role("button", name="Release")).to_be_visible(timeout=15000)

        def speed() -> float:  # what the robot measures, read as the learner's Drive page does
            resp = state(robot)
            assert resp.status_code == 200, resp.text
            return abs((resp.json().get("measured") or {}).get("v") or 0.0)

        drive.locator("#commanded").click()  # the keyboard's focus in the Drive frame
        page.keyboard.down("KeyW")
        try:
            assert wait_for(lambda: speed() > 0.05, 15, 0.2), "the robot did not move"
            expect(drive.locator("#acked")).to_contain_text("m/s", timeout=10000)
        finally:
            page.keyboard.up("KeyW")
        assert wait_for(lambda: speed() == 0.0, 15, 0.2), "the robot did not stop when the key was released"
        drive.get_by_role("button", name="Release").click()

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

        # the exercise's check (it finds my_solution.py), and the grade at the course
        tool.get_by_role("button", name="Run the check").click()
        expect(tool.locator("#lti-result")).to_contain_text("Your grade was sent to the course", timeout=30000)
        expect(tool.locator("#lti-result")).to_contain_text("0.75 / 1")
        assert [(s["userId"], s["scoreGiven"], s["lineitem"]) for s in course.platform.scores] == \
            [("user-zoe", 0.75, "practice-drive")]
        # the dashboard set no cookie the frame relies on: none is stored for its site
        assert not [c for c in context.cookies(course.server.url) if c["name"] == "rd_embed"]

        with context.expect_page() as popup_info:
            tool.get_by_role("link", name="Open in a new window").click()
        popup = popup_info.value
        expect(popup.get_by_role("heading", name="Drive your own robot (test)")).to_be_visible(timeout=15000)
        expect(popup.locator("#connection-status")).to_have_attribute("data-state", "online", timeout=15000)
        assert f"robot={robot}" in popup.locator(".lti-drive-frame").get_attribute("data-src")  # the same robot
        assert errors == []
    finally:
        context.close()


def test_a_code_exercise_has_no_drive_section_and_its_credential_cannot_open_the_drive_page(course, chromium):
    import requests
    from playwright.sync_api import expect

    context = chromium.new_context()
    try:
        page = context.new_page()
        page.goto(f"{course.platform.url}/course/code-only?user=cody")
        tool = tool_frame(page)
        expect(tool.get_by_role("heading", name="A code exercise (test)")).to_be_visible(timeout=15000)
        expect(tool.get_by_role("button", name="Start the code editor")).to_be_visible()
        assert tool.get_by_role("heading", name="Camera and driving").count() == 0
        assert tool.locator("iframe").count() == 0
        credential = learner_credential(tool)
        assert credential
        resp = requests.get(f"{course.server.url}/embed/teleop/drive", params={"grant": credential, "robot": ROBOT},
                            timeout=10, allow_redirects=False)
        assert resp.status_code == 403, resp.status_code
        resp = requests.get(f"{course.server.url}/api/teleop/{ROBOT}/state", timeout=10,
                            headers={"Authorization": f"Bearer {credential}"})
        assert resp.status_code == 403, resp.status_code
        # the same request with a drive exercise's credential opens the page (the 403 is the grant's)
        page.goto(f"{course.platform.url}/course/graded-score?user=cody")
        tool = tool_frame(page)
        expect(tool.get_by_role("heading", name="A graded exercise (test)")).to_be_visible(timeout=15000)
        resp = requests.get(f"{course.server.url}/embed/teleop/drive", timeout=10, allow_redirects=False,
                            params={"grant": learner_credential(tool), "robot": ROBOT})
        assert resp.status_code == 200 and "drive-camera" in resp.text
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
    import re
    import subprocess

    import psutil
    from helpers import wait_for
    from playwright.sync_api import TimeoutError as PlaywrightTimeout
    from playwright.sync_api import expect

    context = chromium.new_context()
    try:
        page = context.new_page()
        page.goto(f"{course.platform.url}/course/desktop-tools?user=quinn")
        tool = tool_frame(page)
        expect(tool.get_by_role("heading", name="A desktop exercise (test)")).to_be_visible(timeout=15000)
        tool.get_by_role("button", name="Start the desktop").click()
        expect(tool.get_by_role("link", name="Open the desktop")).to_be_visible(timeout=60000)
        with context.expect_page() as desktop_info:
            tool.get_by_role("link", name="Open the desktop").click()
        desktop = desktop_info.value
        connected = "document.documentElement.classList.contains('noVNC_connected')"
        try:
            desktop.wait_for_function(connected, timeout=30000)
        except PlaywrightTimeout:  # once in a clean-clone run (see tests/ide/test_desktop_browser.py): once more
            desktop.reload()
            desktop.wait_for_function(connected, timeout=30000)
        # on the learner's display: a window manager, the terminal and the file manager the exercise names
        def descendants() -> dict[str, list[str]]:  # name -> command line, of the dashboard's processes
            found = {}
            for p in psutil.Process(course.server.proc.pid).children(recursive=True):
                try:
                    found[p.name()] = p.cmdline()
                except psutil.NoSuchProcess:  # a short-lived one ended meanwhile
                    pass
            return found

        display = next(a for a in descendants()["Xtigervnc"] if a.startswith(":"))

        def windows() -> str:
            return subprocess.run(["xwininfo", "-root", "-tree"], capture_output=True, text=True, timeout=10,
                                  env={**os.environ, "DISPLAY": display}).stdout.lower()

        assert wait_for(lambda: "xterm" in windows() and "pcmanfm" in windows(), 30, 0.5), windows()
        assert "openbox" in descendants()

        def screen() -> list[int] | None:  # the X screen's size, as X clients see it
            found = re.search(r"dimensions:\s+(\d+)x(\d+) pixels", subprocess.run(
                ["xdpyinfo"], capture_output=True, text=True, timeout=10, env={**os.environ, "DISPLAY": display}).stdout)
            return [int(found[1]), int(found[2])] if found else None

        # sized to the viewer: the X screen takes the desktop window's size, and follows it
        view = "[document.getElementById('noVNC_container').clientWidth, document.getElementById('noVNC_container').clientHeight]"
        assert wait_for(lambda: screen() == desktop.evaluate(view), 20, 0.2), (screen(), desktop.evaluate(view))
        desktop.set_viewport_size({"width": 900, "height": 700})
        assert wait_for(lambda: screen() == [900, 700] == desktop.evaluate(view), 20, 0.2), (screen(), desktop.evaluate(view))
    finally:
        context.close()
