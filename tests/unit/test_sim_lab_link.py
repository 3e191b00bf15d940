"""A three-robot sim lab as a real ``robot-agent --lab 3`` process, seen by link clients: each
robot is its own robot (own socket, token, safety), they share one world, its lights and clock."""

import math
import signal
import subprocess
import threading
import time

import cv2
import numpy as np
import pytest
from helpers import wait_for
from servers import BIN, stop_group

from dashboard.robots.link import RobotLink
from robot_agent.backends.sim.robot import BODY_BACK, BODY_LENGTH

NAMES = ["duckiebot", "duckiebot2", "duckiebot3"]


@pytest.fixture(scope="module")
def lab(tmp_path_factory):
    folder = tmp_path_factory.mktemp("lab")
    proc = subprocess.Popen([str(BIN / "robot-agent"), "--lab", "3", "--listen", f"unix:{folder}/{{robot}}.sock",
                             "--token-file", f"{folder}/{{robot}}.token", "--pose-noise", "0.01",
                             "--pose-noise-yaw", "0.01", "--log-level", "warning"],
                            stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, start_new_session=True)
    lines: list[str] = []
    threading.Thread(target=lambda: [lines.append(line) for line in proc.stdout], daemon=True).start()
    assert wait_for(lambda: any("lab ready: 3 robots" in line for line in lines), 20), lines
    links = {}
    for name in NAMES:
        link = RobotLink(f"unix:{folder}/{name}.sock", (folder / f"{name}.token").read_text().strip(), "test")
        link.subscribe("localization")
        links[name] = link.start()
    assert all(link.wait_online(10) for link in links.values())
    yield {"proc": proc, "folder": folder, "links": links, "lines": lines}
    for link in links.values():
        link.stop()
    if proc.poll() is None:
        stop_group(proc)


def test_each_robot_is_its_own_robot_with_its_own_token(lab):
    folder, links = lab["folder"], lab["links"]
    assert [links[n].description["name"] for n in NAMES] == NAMES
    assert all(links[n].description["lab"]["robots"] == NAMES for n in NAMES)
    tokens = {(folder / f"{n}.token").read_text() for n in NAMES}
    assert len(tokens) == 3
    wrong = RobotLink(f"unix:{folder}/duckiebot.sock", (folder / "duckiebot2.token").read_text().strip(), "wrong")
    wrong.start()
    try:
        assert not wrong.wait_online(1.5) and "token" in (wrong.last_error or "")
    finally:
        wrong.stop()


def test_poses_in_the_map_frame_at_20_hz_with_their_time(lab):
    links = lab["links"]
    time.sleep(1.5)
    truth = links["duckiebot"].call("lab.robots")["robots"]
    for name, link in links.items():
        rate = link.rate("localization")
        assert rate is not None and rate[0] >= 15, (name, rate)  # >= 10 Hz asked; 20 Hz given
        msg = link.latest["localization"]
        pose = msg.payload
        assert pose["frame"] == "map" and pose["t"] == msg.stamp
        assert time.time() - msg.stamp < 0.5  # the time at which the robot was there, fresh
        assert math.dist((pose["x"], pose["y"]), (truth[name]["pose"]["x"], truth[name]["pose"]["y"])) < 0.06
        assert pose["noise"] == {"xy": 0.01, "yaw": 0.01}


def drive_for(link, v, seconds):
    end = time.time() + seconds
    while time.time() < end:
        link.drive(v, 0.0)
        time.sleep(0.05)
    link.drive(0.0, 0.0)


def test_a_collision_is_blocked_reported_on_both_links_and_in_state(lab):
    links = lab["links"]
    start = links["duckiebot"].call("lab.robots")["robots"]["duckiebot"]["start"]
    front = BODY_LENGTH - BODY_BACK
    # any robot's link places the lab's robots (an experiment's initialization)
    links["duckiebot3"].call("lab.place", {"poses": {
        "duckiebot": start, "duckiebot2": {"x": start["x"] + 2 * front + 0.08, "y": start["y"], "yaw": math.pi}}})
    drive_for(links["duckiebot"], 0.3, 0.8)
    for me, other in (("duckiebot", "duckiebot2"), ("duckiebot2", "duckiebot")):
        assert wait_for(lambda: any(e.name == "collision" and e.data["other"] == other and e.data["contact"]
                                    for e in list(links[me].events)), 3), me
    assert links["duckiebot"].call("state")["measured"]["collisions"] == ["duckiebot2"]
    assert wait_for(lambda: (links["duckiebot"].wanted("telemetry") or None)
                    and links["duckiebot"].latest["telemetry"].payload["collisions"] == ["duckiebot2"], 3)
    poses = links["duckiebot"].call("lab.robots")["robots"]
    gap = poses["duckiebot2"]["pose"]["x"] - poses["duckiebot"]["pose"]["x"]
    assert 2 * front - 0.001 <= gap < 2 * front + 0.02  # up against it, not through it
    # the contact ends when it backs away
    drive_for(links["duckiebot"], -0.2, 0.6)
    assert wait_for(lambda: any(e.name == "collision" and not e.data["contact"] for e in list(links["duckiebot"].events)), 3)
    assert links["duckiebot"].call("state")["measured"]["collisions"] == []


def test_each_robot_has_its_own_safety(lab):
    links = lab["links"]
    links["duckiebot"].call("lab.reset")
    links["duckiebot"].estop("test")
    try:
        assert wait_for(lambda: links["duckiebot"].call("state")["safety"]["estop"], 2)
        seq = links["duckiebot2"].drive(0.2, 0.0)
        ack = links["duckiebot2"].wait_ack(seq, 2)
        assert ack is not None and ack.held is None and ack.v == pytest.approx(0.2)
        assert not links["duckiebot2"].call("state")["safety"]["estop"]
    finally:
        links["duckiebot2"].drive(0.0, 0.0)
        links["duckiebot"].clear_estop()


def camera_frame(link):
    link.subscribe("camera/front")
    msg = link.wait_newer("camera/front", link.latest["camera/front"].seq if "camera/front" in link.latest else -1, 3)
    msg = link.wait_newer("camera/front", msg.seq, 3)  # one rendered after the change
    return cv2.imdecode(np.frombuffer(msg.payload, np.uint8), cv2.IMREAD_COLOR)


def test_the_lights_are_the_rooms_and_the_cameras_follow_them(lab):
    links = lab["links"]
    links["duckiebot"].call("lab.reset")
    normal = camera_frame(links["duckiebot3"]).mean()
    state = links["duckiebot"].call("lights.set", {"level": 0.3})
    assert state["level"] == 0.3 and state["changed_at"] > 0
    assert links["duckiebot2"].call("lights.get") == state
    assert wait_for(lambda: any(e.name == "lights" and e.data["level"] == 0.3 for e in list(links["duckiebot3"].events)), 2)
    time.sleep(0.1)
    assert camera_frame(links["duckiebot3"]).mean() < 0.5 * normal  # another robot's camera
    with pytest.raises(Exception, match="level must be a number"):
        links["duckiebot"].call("lights.set", {"level": 9})
    links["duckiebot"].call("lights.set", {"level": 1.0})


def body_pixels(img) -> int:
    b, r = img[:, :, 0].astype(int), img[:, :, 2].astype(int)
    return int(((b > 60) & (b > 1.6 * r)).sum())  # a robot body's blue sides


def test_robots_see_each_other_and_reset_to_their_start(lab):
    links = lab["links"]
    links["duckiebot"].call("lab.reset")
    robots = links["duckiebot"].call("lab.robots")["robots"]
    before = body_pixels(camera_frame(links["duckiebot3"]))  # duckiebot is in view, far off to the left
    me = robots["duckiebot3"]["start"]  # heading south on the loop's left side
    ahead = {"x": me["x"] + 0.5 * math.cos(me["yaw"]), "y": me["y"] + 0.5 * math.sin(me["yaw"]), "yaw": me["yaw"] + math.pi / 2}
    links["duckiebot2"].call("sim.set_pose", ahead)
    assert body_pixels(camera_frame(links["duckiebot3"])) > before + 4000  # duckiebot2's side, 0.5 m ahead
    back = links["duckiebot2"].call("sim.reset")
    assert back == pytest.approx(robots["duckiebot2"]["start"])
    assert abs(body_pixels(camera_frame(links["duckiebot3"])) - before) < 300


def test_sigterm_stops_every_robot_and_removes_every_socket(lab):
    proc, folder = lab["proc"], lab["folder"]
    proc.send_signal(signal.SIGTERM)
    assert proc.wait(timeout=10) == 0
    assert not list(folder.glob("*.sock"))
