"""Diagnostics against a real app linked to the simulated robot: history, checks, the event
log, alerts, the agent's stream list, thresholds per camera, and the support bundle."""

import io
import json
import logging
import time
import zipfile
from types import SimpleNamespace

from helpers import wait_for

ROBOT = "testbot"
CAMERA = f"{ROBOT}/front"


def get(app, url, role="viewer"):
    return app.test_client().get(url, headers={"Authorization": f"Bearer {app.tokens[role]}"})


def test_history_has_latency_frame_age_and_luminance(robot_app):
    get(robot_app, "/api/diagnostics/checks")  # first use starts the monitor (already running with a robot)
    keys = lambda: set().union(*(p["values"] for p in get(robot_app, "/api/diagnostics/history").json or [{"values": {}}]))  # noqa: E731
    assert wait_for(lambda: {f"{ROBOT}.latency_ms", f"{CAMERA}.frame_age_ms", f"{CAMERA}.luminance",
                             "dashboard.cpu"} <= keys(), 10, 0.2), keys()
    points = get(robot_app, "/api/diagnostics/history").json
    last = points[-1]
    assert 0 < last["values"][f"{CAMERA}.frame_age_ms"] < 500  # 30 fps camera on this machine
    assert all(p["t"] > last["t"] for p in get(robot_app, f"/api/diagnostics/history?since={last['t']}").json)
    assert get(robot_app, "/api/diagnostics/history?since=abc").status_code == 422


def test_frame_age_is_corrected_by_the_clock_offset(robot_app):
    """An agent whose clock runs 100 s ahead: the frame age stays the real, small one."""
    from dashboard.state import EXTENSION

    monitor = _monitor(robot_app)
    now = time.time()
    fake = SimpleNamespace(name="skewed", online=True, rtts=[0.002], clock_offset=lambda: 100.0,
                           description={"name": "skewed", "cameras": [{"id": "front", "stream": "camera/front"}]},
                           latest={"camera/front": SimpleNamespace(stamp=now + 100.0 - 0.040, seq=1)},
                           age=lambda stream: 0.04)
    st = robot_app.extensions[EXTENSION]
    real_links = st.robots.links
    st.robots.links = [fake]
    try:
        with robot_app.app_context():
            point = monitor.record_point()
    finally:
        st.robots.links = real_links
    assert 35 <= point["values"]["skewed/front.frame_age_ms"] <= 200
    assert point["values"]["skewed.clock_offset_ms"] == 100_000.0


def _monitor(app):
    """This app's diagnostics monitor (the package's hooks module keeps them by package id)."""
    from dashboard.state import EXTENSION

    module = app.extensions[EXTENSION].registry.packages["diagnostics"].module
    return module._monitors["diagnostics"]


def test_a_dark_room_raises_an_alert_and_an_event(robot_app):
    robot_app.link.call("sim.set_illumination", {"value": 0.05})
    try:
        # first "unstable" (the window holds both rooms), then "too_dark" once it is all dark
        assert wait_for(lambda: any(a["id"] == f"{CAMERA}.illumination" and "too_dark" in a["message"]
                                    for a in get(robot_app, "/api/alerts").json), 30, 0.3)
        alert = next(a for a in get(robot_app, "/api/alerts").json if a["id"] == f"{CAMERA}.illumination")
        assert alert["package"] == "diagnostics" and "too_dark" in alert["message"]
        assert alert["url"] == "/diagnostics/overview"
        events = get(robot_app, "/api/diagnostics/events").json
        dark = [e for e in events if e["check_id"] == f"{CAMERA}.illumination"]
        assert dark and dark[0]["status"] == "fail" and dark[0]["value"] == "too_dark"
    finally:
        robot_app.link.call("sim.set_illumination", {"value": 1.0})
    assert wait_for(lambda: not any(a["id"] == f"{CAMERA}.illumination" for a in get(robot_app, "/api/alerts").json), 30, 0.3)
    back = [e for e in get(robot_app, "/api/diagnostics/events").json if e["check_id"] == f"{CAMERA}.illumination"]
    assert back[0]["status"] == "ok" and back[0]["previous"] == "fail"


def test_the_sim_agent_lists_its_own_streams(robot_app):
    graph = get(robot_app, f"/api/diagnostics/ros/graph?robot={ROBOT}").json
    assert graph["source"] == "agent"
    topics = {t["name"]: t for t in graph["topics"]}
    assert topics["camera/front"]["types"] == ["jpeg"] and topics["camera/front"]["subscribers"] == 1
    cam = topics["camera/front"]  # the sim camera runs at 30 fps: measured as received, within 10%
    assert 27 <= cam["rate_hz"] <= 33 and cam["bandwidth_bps"] > 27 * 10_000, cam
    assert get(robot_app, "/api/diagnostics/ros/graph?robot=nope").status_code == 404
    echo = get(robot_app, f"/api/diagnostics/ros/echo?robot={ROBOT}&topic=/camera")
    assert echo.status_code == 409 and "no ROS backend" in echo.json["error"]["message"]
    assert get(robot_app, f"/api/diagnostics/ros/echo?robot={ROBOT}&topic=nope").status_code == 422


def test_thresholds_per_camera():
    from packages.diagnostics.settings import Settings

    s = Settings(dark_mean=50, cameras={"bot/front": {"dark_mean": 120}, "bot/rear": {"max_over": 0.5}})
    assert s.thresholds_for("bot/front").dark_mean == 120 and s.thresholds_for("bot/front").bright_mean == 200
    assert s.thresholds_for("bot/rear").max_over == 0.5 and s.thresholds_for("bot/rear").dark_mean == 50
    assert s.thresholds_for("other/cam").dark_mean == 50


def test_support_bundle_holds_no_secret(robot_app, tmp_path):
    from dashboard.state import EXTENSION

    st = robot_app.extensions[EXTENSION]
    planted = {"secret key": st.secret_key, "robot token": st.config.robot_token_file.read_text().strip(),
               "settings password": "PLANTED-pass-6a1f93", "settings token": "PLANTED-tok-77c2e0",
               "api token in a log": "rdt_PLANTEDlogtoken0123456789", "saved password": "PLANTED-saved-90b1"}
    from dashboard.storage.package_settings import PackageSettings

    # what an admin saved is in the database, not the file (a package that is not installed here)
    PackageSettings(st.db).save_settings("bundle-probe", {"relay": {"url": "https://relay.example.org",
                                                                     "password": planted["saved password"]}}, "test")
    settings_file = st.config.settings_file
    settings_file.write_text(settings_file.read_text() if settings_file.exists() else "")
    with settings_file.open("a") as f:
        f.write(f'\n[webhook]\nurl = "https://example.org/hook"\npassword = "{planted["settings password"]}"\n'
                f'api_token = "{planted["settings token"]}"\n')
    logging.getLogger("dashboard.test").warning("client sent %s as bearer with %s", planted["api token in a log"],
                                                planted["robot token"])
    assert get(robot_app, "/api/diagnostics/bundle", role="operator").status_code == 403  # admins only
    resp = get(robot_app, "/api/diagnostics/bundle", role="admin")
    assert resp.status_code == 200 and resp.mimetype == "application/zip"
    assert "attachment" in resp.headers["Content-Disposition"]
    archive = zipfile.ZipFile(io.BytesIO(resp.data))
    assert {"versions.json", "settings.json", "checks.json", "health.json", "events.json", "logs.txt",
            "README.txt"} <= set(archive.namelist())
    everything = b"".join(archive.read(n) for n in archive.namelist()).decode()
    leaked = [what for what, secret in planted.items() if secret in everything]
    assert leaked == []
    logs = archive.read("logs.txt").decode()
    assert "client sent <redacted> as bearer with <redacted>" in logs  # the line is there, its secrets are not
    settings = json.loads(archive.read("settings.json"))
    assert settings["settings_file"]["webhook"] == {"url": "https://example.org/hook", "password": "<redacted>",
                                                     "api_token": "<redacted>"}
    assert settings["saved_settings"]["bundle-probe"] == {
        "settings": {"relay": {"url": "https://relay.example.org", "password": "<redacted>"}}, "disabled": False}
    versions = json.loads(archive.read("versions.json"))
    assert {p["id"]: p["state"] for p in versions["packages"]}["diagnostics"] == "active"
    checks = json.loads(archive.read("checks.json"))
    assert any(c["id"] == f"{ROBOT}.link" for c in checks)


def test_the_monitor_streams_a_camera_only_while_someone_looks(agent, make_app, accounts_for):
    """Nobody watching: the monitor does not keep the camera streaming (the sim renders only for
    a wanted stream); the diagnostics API used: frames flow and the illumination is judged."""
    app = make_app(robots=[agent.address], robot_token_file=agent.token_file)
    st = app.extensions["robot_dashboard"]
    st.robots.start()
    try:
        link = st.robots.links[0]
        assert link.wait_online(10)
        app.tokens = accounts_for(app)
        time.sleep(3)  # the monitor runs from the start on a robot's dashboard
        assert link.rate("camera/front") is None  # no frames: nobody asked for them
        assert get(app, "/api/diagnostics/checks").status_code == 200  # someone looks
        assert wait_for(lambda: link.rate("camera/front") is not None, 5, 0.1)
        verdict = lambda: ([*get(app, "/api/diagnostics/illumination").json, {}])[0].get("verdict", "unknown")  # noqa: E731
        assert wait_for(lambda: verdict() != "unknown", 10, 0.2)
    finally:
        st.robots.stop()


def test_the_checks_read_the_dashboards_disk_not_its_whole_health_record(robot_app, monkeypatch):
    """The monitor evaluates every 2 s: the dashboard's disk is all its checks read of the
    dashboard's health; the whole record (temperatures, network, sockets) costs ~1.5 ms a call."""
    import psutil

    from dashboard import health

    def whole_record(*args, **kwargs):
        raise AssertionError("the checks read the whole health record")

    monkeypatch.setattr(health, "server_health", whole_record)
    with robot_app.app_context():
        checks = {c["id"]: c for c in _monitor(robot_app).evaluate()}
    assert abs(checks["dashboard.disk"]["value"] - psutil.disk_usage("/").percent) < 1
    assert checks["dashboard.disk"]["status"] in ("ok", "warn", "fail")
    assert get(robot_app, "/api/diagnostics/health").status_code == 500  # the API still reads the whole record
