"""Teleop and camera against a real simulated agent, through the Socket.IO and REST layers."""

import math
import time

import pytest
from helpers import wait_for


ROBOT = "testbot"



def sio(app, role, namespace="/teleop"):
    socketio = app.extensions["robot_dashboard"].socketio
    client = socketio.test_client(app, namespace=namespace, auth={"token": app.tokens[role]})
    assert client.is_connected(namespace)
    return client


def call(client, event, data, namespace="/teleop"):
    return client.emit(event, data, namespace=namespace, callback=True)


def speed(app):
    return app.link.wanted("telemetry").payload["velocity"]["v"]


def test_lease_rules(robot_app):
    op = sio(robot_app, "operator")
    admin = sio(robot_app, "admin")
    viewer = sio(robot_app, "viewer")
    assert call(op, "join", {"robot": ROBOT})["ok"]
    assert call(op, "acquire", {"robot": ROBOT})["ok"]
    assert call(admin, "drive", {"robot": ROBOT, "v": 0.2, "omega": 0, "seq": 1})["error"]["code"] == "not_driver"
    held = call(admin, "acquire", {"robot": ROBOT})
    assert held["error"]["code"] == "lease_held" and "operator is driving" in held["error"]["message"]
    assert call(viewer, "acquire", {"robot": ROBOT})["error"]["code"] == "forbidden"
    assert call(viewer, "takeover", {"robot": ROBOT})["error"]["code"] == "forbidden"
    assert call(op, "grant", {"robot": ROBOT, "to": "admin"})["ok"]  # admin had asked
    assert call(admin, "drive", {"robot": ROBOT, "v": 0.2, "omega": 0, "seq": 2})["held"] is None
    assert call(op, "takeover", {"robot": ROBOT})["ok"]  # operators hold teleop.override
    assert call(op, "drive", {"robot": ROBOT, "v": 0.1, "omega": 0, "seq": 3})["ok"]
    assert call(admin, "drive", {"robot": ROBOT, "v": 0.1, "omega": 0, "seq": 4})["error"]["code"] == "not_driver"
    state = robot_app.test_client().get(f"/api/teleop/{ROBOT}/state",
                                        headers={"Authorization": f"Bearer {robot_app.tokens['viewer']}"}).json
    assert state["lease"]["holder"] == "operator" and state["online"] and state["pose"]
    # the driver's connection drops: the robot stops and the lease is free
    assert wait_for(lambda: speed(robot_app) > 0.05, 2)
    op.disconnect(namespace="/teleop")
    assert wait_for(lambda: speed(robot_app) == 0.0, 1)
    assert call(admin, "acquire", {"robot": ROBOT})["ok"]


@pytest.mark.parametrize("payload", [
    {"v": math.nan, "omega": 0}, {"v": math.inf, "omega": 0}, {"v": "fast", "omega": 0},
    {"v": 1e9, "omega": 0}, {"v": 0.2}, {"omega": 0.2}, {"v": True, "omega": 0}, {"v": None, "omega": 0},
    {"v": 0.2, "omega": 0, "seq": "1"}, {"v": [0.2], "omega": 0},
])
def test_bad_drive_payloads_are_rejected_and_the_robot_stays_stopped(robot_app, payload):
    op = sio(robot_app, "operator")
    assert call(op, "acquire", {"robot": ROBOT})["ok"]
    body = {"robot": ROBOT, "seq": 1, **payload}
    ack = call(op, "drive", body)
    assert ack["ok"] is False and ack["error"]["code"] == "invalid"
    time.sleep(0.2)
    assert speed(robot_app) == 0.0
    for bad in (None, "x", [], {"robot": 5}, {"robot": "nobody"}):
        assert call(op, "drive", bad)["ok"] is False


def test_commands_are_clamped_and_acknowledged_by_the_robot(robot_app):
    op = sio(robot_app, "operator")
    assert call(op, "acquire", {"robot": ROBOT})["ok"]
    ack = call(op, "drive", {"robot": ROBOT, "v": 50, "omega": -50, "seq": 7})
    assert ack["ok"] and ack["held"] is None and ack["seq"] == 7
    assert ack["applied"] == {"v": 0.5, "omega": -4.0}  # the teleop settings' limits
    assert 0 < ack["robot_ms"] < 100
    call(op, "stop", {"robot": ROBOT})


def test_rate_limit(robot_app):
    op = sio(robot_app, "operator")
    assert call(op, "acquire", {"robot": ROBOT})["ok"]
    codes = [call(op, "drive", {"robot": ROBOT, "v": 0.0, "omega": 0, "seq": i}).get("error", {}).get("code")
             for i in range(60)]
    assert "rate_limited" in codes and codes[0] is None


def test_estop_latches_and_needs_override_to_clear(robot_app):
    viewer, op = sio(robot_app, "viewer"), sio(robot_app, "operator")
    assert call(viewer, "estop", {"robot": ROBOT})["ok"]  # anyone watching may stop the robot
    assert call(viewer, "clear_estop", {"robot": ROBOT})["error"]["code"] == "forbidden"
    assert call(op, "acquire", {"robot": ROBOT})["ok"]
    ack = call(op, "drive", {"robot": ROBOT, "v": 0.2, "omega": 0, "seq": 1})
    assert ack["held"] == "e-stop is engaged" and ack["applied"] == {"v": 0.0, "omega": 0.0}
    assert call(op, "clear_estop", {"robot": ROBOT})["ok"]
    assert call(op, "drive", {"robot": ROBOT, "v": 0.2, "omega": 0, "seq": 2})["held"] is None
    call(op, "stop", {"robot": ROBOT})


def test_stale_video_holds_motion(robot_app):
    op = sio(robot_app, "operator")
    assert call(op, "acquire", {"robot": ROBOT})["ok"]
    robot_app.link.call("sim.pause_camera", {"paused": True})
    time.sleep(0.7)
    ack = call(op, "drive", {"robot": ROBOT, "v": 0.2, "omega": 0, "seq": 1})
    assert ack["held"].startswith("video is stale")
    robot_app.link.call("sim.pause_camera", {"paused": False})
    assert wait_for(lambda: robot_app.link.age("camera/front") < 0.1)
    assert call(op, "drive", {"robot": ROBOT, "v": 0.2, "omega": 0, "seq": 2})["held"] is None
    call(op, "stop", {"robot": ROBOT})


def test_camera_rest_and_socket(robot_app):
    client = robot_app.test_client()
    headers = {"Authorization": f"Bearer {robot_app.tokens['viewer']}"}
    cams = client.get("/api/camera/cameras", headers=headers).json
    assert [c["id"] for c in cams] == [f"{ROBOT}/front"] and cams[0]["state"] == "live"
    robot_app.link.call("sim.pause_camera", {"paused": True})  # hold one frame still
    time.sleep(0.1)
    snap = client.get(cams[0]["urls"]["snapshot"], headers=headers)
    frame = robot_app.link.latest["camera/front"]
    assert snap.mimetype == "image/jpeg" and snap.data == frame.payload  # the agent's bytes, unchanged
    assert abs(float(snap.headers["X-Capture-Time"]) - frame.stamp) < 1e-5
    robot_app.link.call("sim.pause_camera", {"paused": False})
    assert client.get(cams[0]["urls"]["snapshot"]).status_code == 401
    assert client.get("/api/camera/nobody/front/snapshot", headers=headers).status_code == 404
    # binary frames with stamps, one per acknowledgement
    cam = sio(robot_app, "viewer", "/camera")
    assert call(cam, "watch", {"camera": f"{ROBOT}/front"}, "/camera")["ok"]
    assert call(cam, "watch", {"camera": "bad"}, "/camera")["error"]["code"] == "invalid"
    assert wait_for(lambda: any(m["name"] == "frame" for m in cam.get_received("/camera")), 3)


def test_mjpeg_stream_passes_original_jpeg_bytes(robot_app, agent):
    client = robot_app.test_client()
    headers = {"Authorization": f"Bearer {robot_app.tokens['viewer']}"}
    robot_app.link.call("sim.pause_camera", {"paused": True})
    time.sleep(0.1)
    still = robot_app.link.latest["camera/front"].payload
    resp = client.get(f"/api/camera/{ROBOT}/front/mjpeg", headers=headers, buffered=False)
    assert resp.status_code == 200 and resp.mimetype == "multipart/x-mixed-replace"
    part = next(iter(resp.response))
    head, _, rest = part.partition(b"\r\n\r\n")
    assert head.startswith(b"--rdframe\r\nContent-Type: image/jpeg") and rest.endswith(b"\r\n")
    length = int([l for l in head.split(b"\r\n") if l.startswith(b"Content-Length")][0].split(b":")[1])
    jpeg = rest[:length]
    assert jpeg == still and len(jpeg) == length  # passed through, not re-encoded
    resp.close()
    robot_app.link.call("sim.pause_camera", {"paused": False})
    small = client.get(f"/api/camera/{ROBOT}/front/mjpeg?width=160", headers=headers, buffered=False)
    body = next(iter(small.response)).partition(b"\r\n\r\n")[2][:-2]
    import cv2
    import numpy as np

    assert cv2.imdecode(np.frombuffer(body, np.uint8), cv2.IMREAD_COLOR).shape[1] == 160
    small.close()
    assert client.get(f"/api/camera/{ROBOT}/front/mjpeg?fps=500", headers=headers).status_code == 422
    assert client.get(f"/api/camera/{ROBOT}/front/mjpeg").status_code == 401


def test_illumination_verdict_follows_the_room(robot_app):
    client = robot_app.test_client()
    headers = {"Authorization": f"Bearer {robot_app.tokens['viewer']}"}

    def verdict():
        reports = client.get("/api/diagnostics/illumination", headers=headers).json
        return reports[0]["verdict"] if reports else None

    assert wait_for(lambda: verdict() == "ok", timeout=30)
    robot_app.link.call("sim.set_illumination", {"value": 0.2})
    assert wait_for(lambda: verdict() == "too_dark", timeout=40)  # "unstable" while the window settles
    robot_app.link.call("sim.set_illumination", {"value": 3.5})
    assert wait_for(lambda: verdict() in ("too_bright", "unstable"), timeout=30)
    assert wait_for(lambda: verdict() == "too_bright", timeout=40)  # once the window has settled
    robot_app.link.call("sim.set_illumination", {"value": 1.0})
    report = client.get("/api/diagnostics/illumination", headers=headers).json[0]
    assert report["camera"] == f"{ROBOT}/front" and len(report["histogram"]) == 32
    assert client.get("/api/diagnostics/illumination").status_code == 401


def test_health_matches_psutil_and_checks_report(robot_app):
    import psutil

    client = robot_app.test_client()
    headers = {"Authorization": f"Bearer {robot_app.tokens['viewer']}"}
    health = client.get("/api/diagnostics/health", headers=headers).json
    host = health["dashboard"]["host"]
    assert host["cpu"]["count"] == psutil.cpu_count() and len(host["cpu"]["per_core"]) == psutil.cpu_count()
    assert host["memory"]["total"] == psutil.virtual_memory().total
    assert host["disk"]["total"] == psutil.disk_usage("/").total
    assert abs(host["uptime_s"] - (time.time() - psutil.boot_time())) < 5
    assert health["dashboard"]["process"]["rss"] > 10_000_000
    robot = health["robots"][0]
    assert robot["name"] == ROBOT and robot["status"] == "online"
    assert robot["host"]["memory"]["total"] == psutil.virtual_memory().total  # the agent's host: this one
    assert 0 < robot["battery"]["percentage"] <= 100
    checks = {c["id"]: c for c in client.get("/api/diagnostics/checks", headers=headers).json}
    assert checks[f"{ROBOT}.link"]["status"] == "ok" and checks[f"{ROBOT}.battery"]["status"] == "ok"
    assert checks[f"{ROBOT}.latency"]["status"] in ("ok", "unknown")
    assert "dashboard.cpu" in checks and "dashboard.disk" in checks


class AnyInt:
    """Equal to any int: the lease's read number (rev) rises with every read."""

    def __eq__(self, other):
        return isinstance(other, int) and not isinstance(other, bool)


def test_the_lease_belongs_to_a_connection(robot_app):
    """Two connections of one user (two tabs): only the one that acquired drives; closing it
    stops the robot and frees the lease, and the other tab still cannot drive until it acquires."""
    tab1, tab2 = sio(robot_app, "operator"), sio(robot_app, "operator")
    assert call(tab1, "join", {"robot": ROBOT})["state"]["lease"]["yours"] is False
    assert call(tab1, "acquire", {"robot": ROBOT})["ok"]
    assert call(tab2, "drive", {"robot": ROBOT, "v": 0.2, "omega": 0, "seq": 1})["error"]["code"] == "not_driver"
    assert call(tab2, "acquire", {"robot": ROBOT})["error"]["code"] == "lease_held"  # a request, as anyone's
    assert call(tab2, "join", {"robot": ROBOT})["state"]["lease"] == {
        "holder": "operator", "since": pytest.approx(time.time(), abs=5), "requests": ["operator"], "yours": False,
        "rev": AnyInt()}
    assert call(tab1, "drive", {"robot": ROBOT, "v": 0.2, "omega": 0, "seq": 1})["held"] is None
    assert wait_for(lambda: speed(robot_app) > 0.05, 2)
    tab1.disconnect(namespace="/teleop")
    assert wait_for(lambda: speed(robot_app) == 0.0, 1)
    assert call(tab2, "drive", {"robot": ROBOT, "v": 0.2, "omega": 0, "seq": 2})["error"]["code"] == "not_driver"
    assert call(tab2, "acquire", {"robot": ROBOT})["ok"]
    assert call(tab2, "drive", {"robot": ROBOT, "v": 0.0, "omega": 0, "seq": 3})["held"] is None


def test_grant_to_a_user_who_did_not_ask_or_does_not_exist_is_refused(robot_app):
    op, admin = sio(robot_app, "operator"), sio(robot_app, "admin")
    assert call(op, "acquire", {"robot": ROBOT})["ok"]
    for to in ("admin", "nobody-at-all"):
        refused = call(op, "grant", {"robot": ROBOT, "to": to})
        assert refused["error"]["code"] == "forbidden" and "has not asked" in refused["error"]["message"]
    assert call(admin, "drive", {"robot": ROBOT, "v": 0.1, "omega": 0, "seq": 1})["error"]["code"] == "not_driver"
    state = call(op, "join", {"robot": ROBOT})["state"]
    assert state["lease"]["holder"] == "operator" and state["lease"]["yours"]


def test_no_lease_or_state_for_a_robot_that_does_not_exist(robot_app):
    op = sio(robot_app, "operator")
    assert call(op, "acquire", {"robot": "ghost"})["error"]["code"] == "not_found"
    headers = {"Authorization": f"Bearer {robot_app.tokens['viewer']}"}
    assert robot_app.test_client().get("/api/teleop/ghost/state", headers=headers).status_code == 404


def test_override_is_dangerous_it_needs_a_recent_login(robot_app):
    from sqlalchemy import update

    from dashboard.storage.schema import sessions as sessions_table
    from helpers import login

    st = robot_app.extensions["robot_dashboard"]
    assert "teleop.override" in st.registry.dangerous_permissions
    driver = sio(robot_app, "operator")
    assert call(driver, "acquire", {"robot": ROBOT})["ok"]
    browser = robot_app.test_client()
    assert login(browser, "operator").status_code == 302
    with st.db.transaction() as conn:
        conn.execute(update(sessions_table).values(auth_at=time.time() - 3600))
    socketio = st.socketio
    late = socketio.test_client(robot_app, namespace="/teleop", flask_test_client=browser)
    for event in ("takeover", "clear_estop"):
        assert call(late, event, {"robot": ROBOT})["error"]["code"] == "reauth_required"
    assert call(late, "grant", {"robot": ROBOT, "to": "operator"})["error"]["code"] == "reauth_required"
    assert call(driver, "join", {"robot": ROBOT})["state"]["lease"]["yours"]  # nothing changed hands


def test_teleop_actions_are_audited_as_the_socket_principal(robot_app):
    """A connection authenticated by a token is audited under its user, not as anonymous."""
    from dashboard.auth import audit as audit_log

    op = sio(robot_app, "operator")
    assert call(op, "acquire", {"robot": ROBOT})["ok"]
    assert call(op, "estop", {"robot": ROBOT})["ok"]
    assert call(op, "clear_estop", {"robot": ROBOT})["ok"]
    entries = audit_log.recent(robot_app.extensions["robot_dashboard"].db, 20)
    actors = {e["action"]: e["actor"] for e in entries if e["action"].startswith("teleop_")}
    assert actors == {"teleop_acquire": "operator", "teleop_estop": "operator", "teleop_clear_estop": "operator"}


def test_with_hand_on_the_first_who_asked_is_told_it_drives_when_the_driver_releases(robot_app):
    """The teleop setting ``hand_on`` (a queue, e.g. for a course's shared robot): the driver
    releases, and the connection that asked first is pushed a state that says it drives."""
    client = robot_app.test_client()
    admin = {"Authorization": f"Bearer {robot_app.tokens['admin']}"}
    put = client.put("/api/core/settings/teleop", json={"hand_on": True}, headers=admin)
    assert put.status_code == 200, put.json
    first, second = sio(robot_app, "operator"), sio(robot_app, "admin")
    try:
        assert call(first, "acquire", {"robot": ROBOT})["ok"]
        assert call(second, "join", {"robot": ROBOT})["ok"]
        assert call(second, "acquire", {"robot": ROBOT})["error"]["code"] == "lease_held"
        second.get_received("/teleop")
        assert call(first, "release", {"robot": ROBOT})["ok"]
        pushed = [m["args"][0]["lease"] for m in second.get_received("/teleop") if m["name"] == "state"]
        assert pushed and pushed[-1]["holder"] == "admin" and pushed[-1]["yours"] is True, pushed
        assert call(second, "drive", {"robot": ROBOT, "v": 0.1, "omega": 0, "seq": 1})["held"] is None
        assert call(first, "drive", {"robot": ROBOT, "v": 0.1, "omega": 0, "seq": 1})["error"]["code"] == "not_driver"
    finally:
        client.put("/api/core/settings/teleop", json={"hand_on": False}, headers=admin)
        first.disconnect(namespace="/teleop")
        second.disconnect(namespace="/teleop")
