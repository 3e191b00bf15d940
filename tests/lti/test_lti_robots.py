"""Robots of course exercises (issue 19), against a real dashboard process, a real LTI platform of
ours and real robot-agent processes: each learner of a ``per_learner`` exercise gets a practice
robot of their own that no other learner sees or drives (camera, teleop, Socket.IO, the robot
list); the learners of a ``shared`` exercise see the one lab robot and one browser tab at a time
drives it; practice robots are bounded (at most N at once, stopped when unused) and end with the
dashboard."""

from __future__ import annotations

import contextlib
import html
import re
import threading
import time
import urllib.parse

import psutil
import pytest
import requests
import socketio
from helpers import wait_for
from lti_platform import Platform
from lti_support import start_world
from servers import AgentProcess

SHARED = "duckiebot"
LEARNER_PERMISSIONS = ["lti.learn", "camera.view", "teleop.view", "teleop.drive", "ide.view", "ide.code"]
IDLE_S = 15
SETTINGS = f"[packages.lti]\nlearner_robots_max = 2\nlearner_robot_idle_s = {IDLE_S}\nlearner_robot_fps = 4\n"


def _world(tmp_path_factory, settings: str = SETTINGS):
    agent = AgentProcess(tmp_path_factory.mktemp("agent"), "--fps", "4", robot=SHARED)
    try:
        world = start_world(tmp_path_factory, Platform(), learner_role="learner", learner_permissions=LEARNER_PERMISSIONS,
                            server_args=("--robot", agent.address, "--robot-token-file", str(agent.token_file)),
                            settings=settings)
    except BaseException:
        agent.stop()
        raise
    world.agent = agent
    return world


@pytest.fixture(scope="module")
def world(tmp_path_factory):
    world = _world(tmp_path_factory)
    yield world
    world.server.stop()
    world.platform.stop()
    world.agent.stop()


class Launch:
    """A learner's exercise page, as the course's launch returned it."""

    def __init__(self, world, user: str, exercise: str):
        resp = world.launch(world.authenticate(world.start_login(user=user, exercise=exercise)))
        assert resp.status_code == 200, resp.text
        self.world, self.page = world, resp.text
        self.grant = re.search(r'data-grant="([^"]+)"', self.page).group(1)
        src = re.search(r'class="lti-drive-frame" data-src="([^"]+)"', self.page)
        query = urllib.parse.parse_qs(urllib.parse.urlsplit(html.unescape(src.group(1))).query) if src else {}
        self.robot = query.get("robot", [None])[0]
        alive = re.search(r'data-alive-url="([^"]+)"', self.page)
        self.alive_url = alive.group(1) if alive else None

    def get(self, path: str, **kw) -> requests.Response:
        return requests.get(self.world.server.url + path, headers={"Authorization": f"Bearer {self.grant}"},
                            timeout=10, **kw)

    def still_open(self) -> dict:
        resp = requests.post(self.world.server.url + self.alive_url, timeout=10,
                             headers={"Authorization": f"Bearer {self.grant}"})
        assert resp.status_code == 200, resp.text
        return resp.json()

    def sio(self, namespace: str) -> socketio.Client:
        client = socketio.Client(reconnection=False)
        client.connect(self.world.server.url, namespaces=[namespace], transports=["websocket"],
                       auth={"token": self.grant}, wait_timeout=10)
        return client


@contextlib.contextmanager
def pages_open(*launches: Launch):
    """While the block runs, these exercise pages say every second that they are open, as their
    script does (their practice robots are in use, whatever the machine's load)."""
    stop = threading.Event()

    def run():
        while not stop.wait(1):
            for launch in launches:
                try:
                    launch.still_open()
                except (AssertionError, requests.RequestException):
                    pass

    thread = threading.Thread(target=run, daemon=True)
    thread.start()
    try:
        yield
    finally:
        stop.set()
        thread.join(10)


def practice_agents(world) -> dict[str, int]:
    """Robot name -> pid of the practice robot-agent processes the dashboard runs now."""
    found = {}
    for proc in psutil.Process(world.server.proc.pid).children(recursive=True):
        try:
            cmd = proc.cmdline()
            if proc.status() != psutil.STATUS_ZOMBIE and any(a.endswith("robot-agent") for a in cmd[:2]):
                found[cmd[cmd.index("--robot") + 1]] = proc.pid
        except (psutil.Error, ValueError, IndexError):
            pass
    return found


def gone(pid: int) -> bool:
    try:
        return psutil.Process(pid).status() == psutil.STATUS_ZOMBIE
    except psutil.NoSuchProcess:
        return True


def test_two_learners_of_a_per_learner_exercise_get_their_own_robots_and_cannot_reach_each_others(world):
    ann, ben = Launch(world, "ann", "practice-drive"), Launch(world, "ben", "practice-drive")
    assert ann.robot and ben.robot and ann.robot != ben.robot
    assert ann.robot.startswith("learner-") and "your own" in ann.page
    running = practice_agents(world)
    assert {ann.robot, ben.robot} <= set(running), running
    with pages_open(ann, ben):
        _each_reaches_only_their_own(world, ann, ben)


def _each_reaches_only_their_own(world, ann: Launch, ben: Launch) -> None:
    # each reaches their own robot: its state, its camera, its Drive page
    assert ann.get(f"/api/teleop/{ann.robot}/state").json()["online"] is True
    assert wait_for(lambda: ann.get(f"/api/camera/{ann.robot}/front/snapshot").content[:2] == b"\xff\xd8", 20, 0.3)
    drive_page = ann.get("/embed/teleop/drive", params={"robot": ann.robot, "grant": ann.grant})
    assert drive_page.status_code == 200 and "drive-camera" in drive_page.text
    # and not the other's: "not found" everywhere, nor its name anywhere
    assert ann.get(f"/api/teleop/{ben.robot}/state").status_code == 404
    assert ann.get(f"/api/camera/{ben.robot}/front/snapshot").status_code == 404
    assert ann.get(f"/api/camera/{ben.robot}/front/mjpeg", params={"grant": ann.grant}).status_code == 404
    assert ann.get(f"/api/teleop/{SHARED}/state").status_code == 404  # the lab robot is not this exercise's
    assert [c["robot"] for c in ann.get("/api/camera/cameras").json()] == [ann.robot]
    other = ann.get("/embed/teleop/drive", params={"robot": ben.robot, "grant": ann.grant})
    assert other.status_code == 200 and ben.robot not in other.text and ann.robot in other.text
    teleop = ann.sio("/teleop")
    shell = ann.sio("/")
    pushed: list[list[str]] = []
    shell.on("robots", lambda robots: pushed.append([r["name"] for r in robots]))
    try:
        for event in ("join", "acquire"):
            refused = teleop.call(event, {"robot": ben.robot}, namespace="/teleop", timeout=10)
            assert refused["error"]["code"] == "not_found", refused
        drive = teleop.call("drive", {"robot": ben.robot, "v": 0.3, "omega": 0, "seq": 1}, namespace="/teleop",
                            timeout=10)
        assert drive["error"]["code"] == "not_found"
        assert ben.get(f"/api/teleop/{ben.robot}/state").json()["lease"]["holder"] is None
        # the status bar's push: a robot that comes or goes is named to no learner; an exercise's
        # grant holds no core.view (the robot list's permission), so its shell is told nothing at all
        cleo = Launch(world, "cleo", "shared-drive")  # another learner's launch: no practice robot
        assert cleo.robot == SHARED
        world.agent.stop()  # the lab robot goes offline: the shells that may see the robot list are told
        try:
            assert wait_for(lambda: cleo.get(f"/api/teleop/{SHARED}/state").json()["online"] is False, 20, 0.2)
            time.sleep(2)  # the push of that change has reached every shell it was sent to by now
        finally:
            world.agent.start()
        assert pushed == [], pushed
        # its own robot: joined and driven, by one of ann's tabs at a time
        assert teleop.call("join", {"robot": ann.robot}, namespace="/teleop", timeout=10)["ok"]
        assert teleop.call("acquire", {"robot": ann.robot}, namespace="/teleop", timeout=10)["ok"]
        second_tab = ann.sio("/teleop")
        try:
            assert second_tab.call("acquire", {"robot": ann.robot}, namespace="/teleop",
                                   timeout=10)["error"]["code"] == "lease_held"
            assert second_tab.call("drive", {"robot": ann.robot, "v": 0.2, "omega": 0, "seq": 1},
                                   namespace="/teleop", timeout=10)["error"]["code"] == "not_driver"
        finally:
            second_tab.disconnect()
        assert "error" not in teleop.call("drive", {"robot": ann.robot, "v": 0.2, "omega": 0, "seq": 2},
                                          namespace="/teleop", timeout=10)
    finally:
        teleop.disconnect()
        shell.disconnect()
    assert wait_for(lambda: ann.get(f"/api/teleop/{SHARED}/state").status_code == 404 and
                    cleo.get(f"/api/teleop/{SHARED}/state").json()["online"], 30, 0.5)


def test_a_shared_robot_is_seen_by_every_learner_and_driven_by_one_tab_at_a_time(world):
    dora, eli = Launch(world, "dora", "shared-drive"), Launch(world, "eli", "shared-drive")
    assert dora.robot == eli.robot == SHARED
    assert "one of you drives at a time" in dora.page and dora.alive_url is None
    assert wait_for(lambda: dora.get(f"/api/teleop/{SHARED}/state").json()["online"], 30, 0.5)
    assert eli.get(f"/api/teleop/{SHARED}/state").status_code == 200
    dora_tab, dora_other_tab, eli_tab = dora.sio("/teleop"), dora.sio("/teleop"), eli.sio("/teleop")
    try:
        for tab in (dora_tab, dora_other_tab, eli_tab):
            assert tab.call("join", {"robot": SHARED}, namespace="/teleop", timeout=10)["ok"]
        taken = dora_tab.call("acquire", {"robot": SHARED}, namespace="/teleop", timeout=10)
        assert taken["ok"] and taken["state"]["lease"]["yours"], taken
        driver = taken["state"]["lease"]["holder"]
        assert driver.startswith("lti-")  # dora's account
        # the other learner is told who drives, and cannot
        held = eli_tab.call("acquire", {"robot": SHARED}, namespace="/teleop", timeout=10)
        assert held["error"]["code"] == "lease_held", held
        assert f"{driver} is driving" in held["error"]["message"]
        refused = eli_tab.call("drive", {"robot": SHARED, "v": 0.3, "omega": 0, "seq": 1}, namespace="/teleop",
                               timeout=10)
        assert refused["error"]["code"] == "not_driver", refused
        # the same learner's second tab neither
        assert dora_other_tab.call("acquire", {"robot": SHARED}, namespace="/teleop",
                                   timeout=10)["error"]["code"] == "lease_held"
        assert dora_other_tab.call("drive", {"robot": SHARED, "v": 0.3, "omega": 0, "seq": 1}, namespace="/teleop",
                                   timeout=10)["error"]["code"] == "not_driver"
        driven = dora_tab.call("drive", {"robot": SHARED, "v": 0.2, "omega": 0, "seq": 1}, namespace="/teleop",
                               timeout=10)
        assert driven["ok"] and "error" not in driven, driven
        assert dora_tab.call("release", {"robot": SHARED}, namespace="/teleop", timeout=10)["ok"]
        assert eli_tab.call("acquire", {"robot": SHARED}, namespace="/teleop", timeout=10)["ok"]
    finally:
        for tab in (dora_tab, dora_other_tab, eli_tab):
            tab.disconnect()
    # a shared exercise's learner sees no practice robot of anyone
    for name in practice_agents(world):
        assert dora.get(f"/api/teleop/{name}/state").status_code == 404


def test_practice_robots_are_bounded_and_stop_when_unused(world):
    # the other tests' robots stop first, unused (no exercise page of theirs says it is open)
    assert wait_for(lambda: not practice_agents(world), IDLE_S * 4, 0.5), practice_agents(world)
    fay, gil = Launch(world, "fay", "practice-drive"), Launch(world, "gil", "practice-drive")
    assert fay.robot and gil.robot
    full = Launch(world, "hal", "practice-drive")
    assert full.robot is None and "All 2 practice robots are in use: try again in a few minutes." in full.page
    assert full.get(f"/api/teleop/{fay.robot}/state").status_code == 404  # a full house shows no one else's
    pids = practice_agents(world)
    assert set(pids) == {fay.robot, gil.robot}
    # gil's page stays open (it says so, as its script does); fay's was closed
    deadline = time.monotonic() + IDLE_S * 4
    while not gone(pids[fay.robot]) and time.monotonic() < deadline:
        assert gil.still_open()["robot_running"] is True
        time.sleep(1)
    assert gone(pids[fay.robot]), "the unused practice robot still runs"
    # gil's goes on while the page says so, well past the idle time since its launch
    until = time.monotonic() + IDLE_S * 1.5
    while time.monotonic() < until:
        assert gil.still_open()["robot_running"] is True
        time.sleep(1)
    assert not gone(pids[gil.robot]) and gil.get(f"/api/teleop/{gil.robot}/state").json()["online"]
    assert fay.get(f"/api/teleop/{fay.robot}/state").status_code == 404  # detached: no robot of that name
    assert not list((world.server.data_dir / "package-data" / "lti" / "robots").glob(f"{fay.robot}-*.sock"))
    # a slot is free again: the next learner gets a robot; fay's page learns hers stopped
    again = Launch(world, "hal", "practice-drive")
    assert again.robot and again.robot != gil.robot
    assert fay.still_open() == {"robot_running": False}


def test_practice_robots_end_with_the_dashboard(tmp_path_factory):
    world = _world(tmp_path_factory, settings="[packages.lti]\nlearner_robot_fps = 2\n")
    try:
        ivy, jon = Launch(world, "ivy", "practice-drive"), Launch(world, "jon", "practice-drive")
        pids = practice_agents(world)
        assert set(pids) == {ivy.robot, jon.robot}
    finally:
        world.server.stop()
        world.platform.stop()
        world.agent.stop()
    assert wait_for(lambda: all(gone(pid) for pid in pids.values()), 15, 0.2), pids
    assert not list((world.server.data_dir / "package-data" / "lti" / "robots").glob("*.sock"))
