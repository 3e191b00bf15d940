"""Runs inside a private network namespace (scripts/netns-run): real robot-agents with the ROS
backend's duckietown profile, a Duckietown-like robot written from the message definitions
(duckietown_robot.py), the dashboard with its Drive page in real Chromium, and an unmodified
AIDO agent. Prints one JSON line of observations for test_ros_duckietown.py to judge.

Robots: ``duckie`` (stock profile, drives Twist2DStamped), ``wheelie`` (drives WheelsCmdStamped),
``wrongbot`` (its car_cmd subscriber takes another type) and ``lonely`` (alone in its ROS domain).
"""

import json
import os
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

import rclpy
from rclpy.executors import SingleThreadedExecutor

ROOT = Path(__file__).resolve().parents[2]
sys.path[:0] = [str(ROOT), str(ROOT / "tests"), str(ROOT / "tests" / "integration")]
from dashboard.robots.link import RobotLink  # noqa: E402
from duckietown_robot import STORE, DuckiebotDrivers  # noqa: E402
from helpers import PASSWORD, cli  # noqa: E402
from servers import AgentProcess, LiveServer  # noqa: E402

AIDO_PYTHON = ROOT / ".venv-aido" / "bin" / "python"
out: dict = {}
folder = Path(tempfile.mkdtemp())
token_file = folder / "agent.token"


def wait_for(predicate, timeout=10.0, step=0.02):
    deadline = time.time() + timeout
    while time.time() < deadline:
        if predicate():
            return True
        time.sleep(step)
    return False


def agent(robot, *args, env=None):
    old = dict(os.environ)
    os.environ.update(env or {})
    try:
        return AgentProcess(folder / robot, "--backend", "ros", "--token-file", str(token_file), *args, robot=robot)
    finally:
        os.environ.clear()
        os.environ.update(old)


def link_to(proc):
    link = RobotLink(proc.address, token_file.read_text().strip())
    link.subscribe("telemetry")
    link.start()
    assert link.wait_online(10)
    return link


def count(records, start, end):
    return sum(1 for r in records if start <= r[0] <= end)


rclpy.init()
node = rclpy.create_node("duckiebot_drivers")
duckie = DuckiebotDrivers(node, "duckie")
wheelie = DuckiebotDrivers(node, "wheelie")
wrongbot = DuckiebotDrivers(node, "wrongbot", drive_type="geometry_msgs/msg/TwistStamped")
executor = SingleThreadedExecutor()
executor.add_node(node)
done = threading.Event()


def spin():
    while not done.is_set():
        executor.spin_once(timeout_sec=0.05)


spinning = threading.Thread(target=spin, daemon=True)
spinning.start()
agents = []
try:
    fifos = folder / "fifos"
    agents.append(a := agent("duckie", "--ros-topic", "battery=battery/state", "--aido-fifos", str(fifos),
                             "--aido-steps", "60", "--aido-timeout", "5"))
    agents.append(b := agent("wheelie", "--ros-topic", "drive=wheels_driver_node/wheels_cmd"))
    agents.append(c := agent("wrongbot"))
    agents.append(d := agent("lonely", env={"ROS_DOMAIN_ID": str(int(os.environ.get("ROS_DOMAIN_ID", "42")) + 1)}))
    started = time.time()
    link = link_to(a)

    # the types on the wire: the bridge's publishers carry rosbags' type names and RIHS01 hashes
    def bridge_endpoint(topic):
        infos = [i for i in node.get_subscriptions_info_by_topic(topic) + node.get_publishers_info_by_topic(topic)
                 if i.node_name == "robot_agent_bridge"]
        return infos[0] if infos else None

    out["matched"] = wait_for(lambda: all(bridge_endpoint(t) for t in (
        "/duckie/joy_mapper_node/car_cmd", "/duckie/wheels_driver_node/emergency_stop",
        "/duckie/led_driver_node/led_pattern", "/duckie/left_wheel_encoder_node/tick",
        "/wheelie/wheels_driver_node/wheels_cmd")), 15)
    hashes = {}
    for topic, type_name in (("/duckie/joy_mapper_node/car_cmd", "duckietown_msgs/msg/Twist2DStamped"),
                             ("/wheelie/wheels_driver_node/wheels_cmd", "duckietown_msgs/msg/WheelsCmdStamped"),
                             ("/duckie/wheels_driver_node/emergency_stop", "duckietown_msgs/msg/BoolStamped"),
                             ("/duckie/led_driver_node/led_pattern", "duckietown_msgs/msg/LEDPattern"),
                             ("/duckie/left_wheel_encoder_node/tick", "duckietown_msgs/msg/WheelEncoderStamped")):
        info = bridge_endpoint(topic)
        hashes[topic] = {"type": info.topic_type if info else None,
                         "hash": str(info.topic_type_hash) if info else None,
                         "expected_type": type_name, "expected_hash": STORE.hash_rihs01(type_name)}
    out["hashes"] = hashes
    wait_for(lambda: "telemetry" in link.latest and link.latest["telemetry"].payload.get("encoders"), 10)

    # silence before anyone drives
    time.sleep(1.0)
    out["car_cmds_before_driving"] = len(duckie.car_cmds)

    # drive at 20 Hz for 1 s: Twist2DStamped on joy_mapper_node/car_cmd
    acks = []
    distance_before = duckie.distance()
    for _ in range(20):
        acks.append(link.wait_ack(link.drive(0.3, 0.5), 2))
        time.sleep(0.05)
    out["drive_held"] = [ack.held for ack in acks if ack is not None and ack.held]
    moving = [cmd for cmd in duckie.car_cmds if cmd[1] > 0]
    out["car_cmd_last"] = [round(moving[-1][1], 4), round(moving[-1][2], 4)] if moving else None
    telemetry = link.latest["telemetry"].payload
    out["measured_while_driving"] = telemetry.get("velocity")
    out["state_measured"] = link.call("state")["measured"]
    out["encoders_while_driving"] = telemetry.get("encoders")
    out["robot_distance"] = duckie.distance() - distance_before
    # release: an explicit stop; the final zeros, then nothing for 5 s
    released = time.time()
    link.drive(0.0, 0.0)
    wait_for(lambda: any(t > released and v == 0 and w == 0 for t, v, w in duckie.car_cmds), 2)
    first_zero = next((t for t, v, w in duckie.car_cmds if t > released and v == 0 and w == 0), None)
    out["release_zero_after_s"] = None if first_zero is None else first_zero - released
    time.sleep(6.0)
    # the final zeros last 0.25 s; 1 s leaves room for a loaded machine's delivery, then 5 s of silence
    out["final_zeros"] = sum(1 for t, v, w in duckie.car_cmds if released <= t <= released + 1.0)
    out["after_release_5s"] = count(duckie.car_cmds, released + 1.0, released + 6.0)
    out["measured_after_release"] = link.latest["telemetry"].payload.get("velocity")
    out["tof"] = link.latest["telemetry"].payload.get("tof")
    out["imu"] = link.latest["telemetry"].payload.get("imu")
    # the IMU's fixed-size covariances would be numpy arrays in rclpy's message: read as bytes
    out["agent_maps_numpy"] = any("numpy" in line for line in open(f"/proc/{a.proc.pid}/maps"))
    health = link.call("health")
    out["battery_health"] = health.get("battery")
    out["sensor_health"] = health.get("sensors")

    # deadman: the driver stops sending; zeros within 0.6 s, then silence
    for _ in range(10):
        link.drive(0.2, 0.0)
        time.sleep(0.05)
    last = time.time()
    wait_for(lambda: any(t > last and v == 0 for t, v, w in duckie.car_cmds), 2)
    zero = next((t for t, v, w in duckie.car_cmds if t > last and v == 0), None)
    out["deadman_zero_after_s"] = None if zero is None else zero - last
    time.sleep(2.5)
    out["after_deadman_2s"] = count(duckie.car_cmds, last + 1.0, last + 3.0)

    # e-stop: the robot's own emergency stop follows the agent's
    link.estop("test")
    wait_for(lambda: duckie.estops and duckie.estops[-1][1] is True, 3)
    out["estop_engaged"] = [e for _, e in duckie.estops]
    link.clear_estop()
    wait_for(lambda: duckie.estops and duckie.estops[-1][1] is False, 3)
    out["estop_after_clear"] = [e for _, e in duckie.estops]

    # LEDs through the robot.set_leds call
    link.call("robot.set_leds", {"leds": {"front_left": {"r": 1.0, "g": 0.0, "b": 0.0},
                                          "center": {"r": 0.0, "g": 0.0, "b": 1.0}}})
    out["leds_result"] = link.call("robot.set_leds", {"leds": {"center": {"r": 0.0, "g": 0.0, "b": 1.0}}})
    wait_for(lambda: duckie.led_patterns, 3)
    out["led_pattern"] = duckie.led_patterns[-1] if duckie.led_patterns else None
    patterns_before_bad = len(duckie.led_patterns)
    for key, leds in (("bad_leds_error", {"nose": {"r": 1}}),
                      ("bad_led_value_error", {"front_left": {"r": 2, "g": 0, "b": 0}, "center": {"r": 1, "g": 1, "b": 1}})):
        try:
            link.call("robot.set_leds", {"leds": leds})
            out[key] = None
        except Exception as exc:  # the call's error comes back as an exception
            out[key] = str(exc)
    time.sleep(0.5)
    out["patterns_after_bad"] = len(duckie.led_patterns) - patterns_before_bad
    out["leds_in_telemetry"] = link.latest["telemetry"].payload.get("leds")
    out["status"] = link.call("ros.status")
    # the ToF driver stops: after 2 s without data the health says so, the IMU is still fine
    duckie.tof_paused = True
    time.sleep(3.0)
    out["sensor_health_tof_stopped"] = link.call("health").get("sensors")
    duckie.tof_paused = False
    link.stop()

    # wheelie: WheelsCmdStamped on wheels_driver_node/wheels_cmd
    link_b = link_to(b)
    wait_for(lambda: next(t for t in link_b.call("ros.status")["topics"] if t["role"] == "drive")["problem"] is None, 10)
    for _ in range(10):
        link_b.drive(0.3, 0.0)
        time.sleep(0.05)
    out["wheels_cmd_last"] = [round(x, 4) for x in wheelie.wheels_cmds[-1][1:]] if wheelie.wheels_cmds else None
    out["wheelie_car_cmds"] = len(wheelie.car_cmds)
    link_b.stop()

    # wrongbot: its car_cmd subscriber takes geometry_msgs/msg/TwistStamped
    link_c = link_to(c)
    wait_for(lambda: node.count_subscribers("/wrongbot/joy_mapper_node/car_cmd") >= 1, 5)
    time.sleep(0.5)
    ack = link_c.wait_ack(link_c.drive(0.3, 0.0), 2)
    out["wrong_type_ack"] = {"held": ack.held, "v": ack.v} if ack else None
    out["wrong_type_status_drive"] = next(t for t in link_c.call("ros.status")["topics"] if t["role"] == "drive")
    link_c.stop()

    # lonely: only the bridge in its ROS domain
    link_d = link_to(d)
    ack = link_d.wait_ack(link_d.drive(0.3, 0.0), 2)
    out["lonely_ack_held"] = ack.held if ack else None
    out["lonely_graph_warning"] = link_d.call("ros.graph").get("warning")
    out["lonely_status_problem"] = link_d.call("ros.status").get("problem")
    out["lonely_sensor_health"] = link_d.call("health").get("sensors")
    # the diagnostics package's checks of this robot, from its real link
    import importlib.util
    from types import SimpleNamespace

    def diagnostics_module(name):
        spec = importlib.util.spec_from_file_location(f"diagnostics_{name}", ROOT / "packages" / "diagnostics" / f"{name}.py")
        module = importlib.util.module_from_spec(spec)
        spec.loader.exec_module(module)
        return module

    settings = SimpleNamespace(latency_warn_ms=50, latency_fail_ms=200, battery_warn_pct=20, battery_fail_pct=10,
                               temperature_warn_c=70, temperature_fail_c=80)
    robots_health = diagnostics_module("health").robot_health(SimpleNamespace(links=[link_d]))
    lonely_checks = diagnostics_module("checks").evaluate(settings, {"host": {"disk": {"percent": 1.0}}},
                                                          robots_health, [], [])
    out["lonely_checks"] = {c["id"]: {"status": c["status"], "message": c["message"]} for c in lonely_checks}
    link_d.stop()

    # the Drive page of the dashboard, in real Chromium, for wrongbot
    data = folder / "dash"
    server = LiveServer(data, "--robot", c.address, "--robot-token-file", str(token_file))
    try:
        assert cli("users", "add", "ada", "--role", "operator", data_dir=data, input=PASSWORD + "\n").returncode == 0
        from playwright.sync_api import expect, sync_playwright

        with sync_playwright() as p:
            browser = p.chromium.launch(executable_path="/usr/bin/chromium",
                                        args=["--headless", "--no-sandbox", "--disable-gpu"])
            page = browser.new_page()
            page.goto(server.url + "/login")
            page.fill('input[name="username"]', "ada")
            page.fill('input[name="password"]', PASSWORD)
            page.click('button[type="submit"]')
            page.wait_for_url(server.url + "/")
            page.goto(f"{server.url}/teleop/drive")
            page.wait_for_selector('#drive-camera[data-offline="0"]', timeout=15_000)
            page.click("#acquire")
            expect(page.locator("#lease-text")).to_have_text("You are driving.", timeout=5000)
            page.keyboard.down("KeyW")
            shown = ""
            deadline = time.time() + 5
            while time.time() < deadline and "Twist2DStamped" not in shown:
                page.wait_for_timeout(100)
                shown = page.locator("#hold-reason").inner_text()
            page.keyboard.up("KeyW")
            out["drive_page_hold_reason"] = shown
            # the diagnostics page shows the same reason as a check, with what to do
            page.goto(f"{server.url}/diagnostics/overview")
            row = page.locator('#checks tr[data-check="wrongbot.drive"]')
            row.wait_for(timeout=15_000)
            out["diagnostics_drive_check"] = {"status": row.get_attribute("data-status"),
                                              "text": row.inner_text()}
            out["diagnostics_checks_api"] = {c["id"]: c for c in page.request.get(
                f"{server.url}/api/diagnostics/checks").json() if c["id"].startswith("wrongbot.")}
            browser.close()
    finally:
        server.stop()

    # an unmodified AIDO agent drives duckie through the FIFOs
    if AIDO_PYTHON.exists():
        env = {**os.environ, "AIDONODE_DATA_IN": str(fifos / "duckie-in"),
               "AIDONODE_DATA_OUT": f"fifo:{fifos / 'duckie-out'}"}
        env.pop("PYTHONPATH", None)
        distance_before = duckie.distance()
        result = subprocess.run([str(AIDO_PYTHON), str(ROOT / "tests" / "data" / "aido" / "agent.py")], env=env,
                                capture_output=True, text=True, timeout=90, cwd=fifos)
        out["aido_returncode"] = result.returncode
        out["aido_stderr"] = result.stderr[-1500:] if result.returncode else ""
        out["aido_robot_distance"] = duckie.distance() - distance_before
        from robot_agent.aido.endpoint import read_log

        wait_for(lambda: list((fifos / "logs").glob("*.cbor")), 5)
        logs = sorted((fifos / "logs").glob("*.cbor"))
        odometry = [e["data"]["odometry"] for e in read_log(logs[0]) if e["topic"] == "observations"] if logs else []
        out["aido_observations"] = len(odometry)
        out["aido_last_odometry"] = odometry[-1] if odometry else None
        out["aido_episode"] = [line for line in a.lines if "AIDO episode" in line]
    else:
        out["aido_returncode"] = "no .venv-aido (make test creates it)"

    # shutdown while nobody drives publishes nothing (after the AIDO run's final zeros, 0.25 s)
    time.sleep(1.0)
    before_stop = time.time()
    a.stop()
    time.sleep(0.5)
    out["car_cmds_at_shutdown"] = count(duckie.car_cmds, before_stop, time.time())
finally:
    for proc in agents:
        proc.stop()
    out["agent_log_tail"] = {p.args[p.args.index("--robot") + 1]: p.lines[-8:] for p in agents}
    done.set()
    spinning.join(timeout=5)
    executor.shutdown()
    node.destroy_node()
    rclpy.try_shutdown()
print("RESULT " + json.dumps(out, default=str))
