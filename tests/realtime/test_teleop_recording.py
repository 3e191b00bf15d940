"""The teleop recorder on its own: JPEG frames stored as they came (rerun EncodedImage: the file
is about the size of its frames), poses and commands on one timeline, the size and time bounds,
the file passes the matching `rerun rrd verify`, and the listing only trusts well-formed ids.
The link is a stand-in (the browser tests record the simulated robot)."""

from __future__ import annotations

import subprocess
import sys
import time
from pathlib import Path
from types import SimpleNamespace

import cv2
import numpy as np
import pytest
from helpers import ROOT, wait_for

sys.path.insert(0, str(ROOT / "packages"))
from teleop import recording  # noqa: E402  (a package module, for its logic)
from teleop.hooks import led_colours  # noqa: E402

from dashboard.api import Invalid  # noqa: E402

RERUN = Path(sys.executable).parent / "rerun"
LOOP = {"name": "loop", "tile_size": 0.585, "tiles": [["curve_left/W", "straight/W", "curve_left/N"],
                                                      ["straight/S", "grass", "straight/N"],
                                                      ["curve_left/S", "straight/E", "curve_left/E"]]}


@pytest.fixture(autouse=True)
def no_analytics(tmp_path, monkeypatch):
    monkeypatch.setenv("HOME", str(tmp_path / "home"))


class Link:
    name = "duckiebot"

    def __init__(self):
        self.callbacks: dict[str, list] = {}
        self.subscribed: list[tuple[str, bool]] = []

    def subscribe(self, stream, callback=None, every=False):
        self.subscribed.append((stream, every))
        if callback is not None:
            self.callbacks.setdefault(stream, []).append(callback)

    def unsubscribe(self, stream, callback=None):
        self.callbacks.get(stream, []).remove(callback)

    def clock_offset(self):
        return 0.0

    def send(self, stream, payload, stamp):
        for cb in list(self.callbacks.get(stream, [])):
            cb(SimpleNamespace(stamp=stamp, payload=payload))


def jpeg(k: int) -> bytes:
    image = np.random.default_rng(k).integers(0, 255, (120, 160, 3), dtype=np.uint8)  # noise: neither shrinks
    return cv2.imencode(".jpg", image)[1].tobytes()


def new(tmp_path, link, **kw):
    args = {"max_s": 60, "max_bytes": 50 * 2**20, "pose_stream": "localization", "described_map": LOOP}
    return recording.TeleopRecording(tmp_path / "duckiebot", link, "ada", "sid-1", **{**args, **kw})


def test_frames_poses_and_commands_make_a_valid_rrd_about_the_size_of_its_frames(tmp_path):
    link = Link()
    rec = new(tmp_path, link)
    assert ("camera/front", True) in link.subscribed and ("localization", True) in link.subscribed
    frames = [jpeg(k) for k in range(60)]
    t0 = time.time()
    for k, data in enumerate(frames):
        link.send("camera/front", data, t0 + k / 30)
        if k % 2 == 0:
            link.send("localization", {"x": 1.0 + k / 100, "y": 0.75, "yaw": 0.0, "t": t0 + k / 30}, t0 + k / 30)
            rec.command(0.3, 0.0)
    link.send("camera/front", frames[0], t0 - 5)  # before the start: not recorded
    info = rec.stop("stopped", keep_streams=False)
    assert link.callbacks == {"camera/front": [], "localization": []}
    assert (info["frames"], info["poses"], info["commands"], info["stopped_because"]) == (60, 30, 30, "stopped")
    assert rec.stop("again") is None  # the first stop only
    verified = subprocess.run([str(RERUN), "rrd", "verify", str(rec.path)], capture_output=True, text=True, timeout=120,
                              env={"HOME": str(tmp_path), "PATH": "/usr/bin:/bin"})
    assert verified.returncode == 0, verified.stdout + verified.stderr
    jpeg_bytes = sum(len(f) for f in frames)
    assert rec.path.stat().st_size <= 1.5 * jpeg_bytes  # stored encoded, not decoded (a decoded frame is 57,600 B)
    assert rec.path.stat().st_size >= jpeg_bytes  # ... and every frame is in it
    files = recording.RecordingFiles(tmp_path)
    [listed] = files.list("duckiebot")
    assert listed["id"] == rec.id and listed["recording"] is False and listed["size"] == rec.path.stat().st_size


def test_the_bounds_stop_a_recording_and_say_why(tmp_path):
    link = Link()
    rec = new(tmp_path, link, max_bytes=10_000)
    assert rec.over_bound() is None
    link.send("camera/front", jpeg(1), time.time())
    assert rec.over_bound() == "size limit (0 MiB)"
    short = new(tmp_path, Link(), max_s=0.01)
    time.sleep(0.02)
    assert short.over_bound().startswith("time limit")
    for r in (rec, short):
        r.stop("bound", keep_streams=False)


def test_after_a_stop_the_streams_stay_for_the_page_and_no_callback_is_left(tmp_path):
    link = Link()
    rec = new(tmp_path, link)
    link.subscribed.clear()
    rec.stop("the lease ended", keep_streams=True)
    assert link.callbacks == {"camera/front": [], "localization": []}
    assert link.subscribed == [("camera/front", False), ("localization", False)]  # re-subscribed without a callback


def test_ids_and_robot_names_are_checked_before_any_path_is_made(tmp_path):
    files = recording.RecordingFiles(tmp_path)
    assert files.folder("../etc") is None and files.folder("a/b") is None
    assert files.get("duckiebot", "../../x") is None and files.get("duckiebot", "20260101-000000-abcdeg") is None
    assert files.list("nobody") == []


def test_led_colours_are_checked_strictly():
    assert led_colours({"center": {"r": 1, "g": 0.5, "b": 0}}) == {"center": {"r": 1.0, "g": 0.5, "b": 0.0}}
    for bad in (None, {}, "red", {"nose": {"r": 1, "g": 0, "b": 0}}, {"center": {"r": 1, "g": 0}},
                {"center": {"r": 1, "g": 0, "b": 0, "a": 1}}, {"center": {"r": 1.5, "g": 0, "b": 0}},
                {"center": {"r": float("nan"), "g": 0, "b": 0}}, {"center": {"r": True, "g": 0, "b": 0}},
                {"center": [1, 0, 0]}):
        with pytest.raises(Invalid):
            led_colours(bad)


def test_a_recording_stops_when_the_robot_goes_offline(robot_app, agent):
    """Through the Socket.IO and REST layers against a real simulated agent, which then stops."""
    socketio = robot_app.extensions["robot_dashboard"].socketio
    op = socketio.test_client(robot_app, namespace="/teleop", auth={"token": robot_app.tokens["operator"]})
    viewer = socketio.test_client(robot_app, namespace="/teleop", auth={"token": robot_app.tokens["viewer"]})
    call = lambda c, event: c.emit(event, {"robot": "testbot"}, namespace="/teleop", callback=True)  # noqa: E731
    assert call(op, "join")["ok"] and call(op, "acquire")["ok"]
    assert call(viewer, "record_start")["error"]["code"] == "forbidden"  # needs teleop.drive
    started = call(op, "record_start")
    assert started["ok"] and started["recording"]["user"] == "operator", started
    assert call(op, "record_start")["error"]["code"] == "recording"  # one at a time
    http = robot_app.test_client()
    headers = {"Authorization": f"Bearer {robot_app.tokens['operator']}"}
    url = "/api/teleop/testbot/recordings"
    assert wait_for(lambda: http.get(url, headers=headers).get_json()[0]["frames"] > 5, 5)
    agent.stop()
    assert wait_for(lambda: not http.get(url, headers=headers).get_json()[0]["recording"], 5)
    [listed] = http.get(url, headers=headers).get_json()
    assert listed["stopped_because"] == "the robot went offline", listed
    assert http.get(listed["urls"]["file"], headers=headers).status_code == 200
    assert http.get(listed["urls"]["file"]).status_code in (401, 403)  # anonymous
    assert http.delete(listed["urls"]["delete"], headers={"Authorization": f"Bearer {robot_app.tokens['viewer']}"}
                       ).status_code == 403
    assert http.delete(listed["urls"]["delete"], headers=headers).status_code == 204
    assert http.get(url, headers=headers).get_json() == []
    assert http.get("/api/teleop/testbot/recordings/..%2F..%2Fx.rrd", headers=headers).status_code == 404
