"""Runs inside a private network namespace (scripts/netns-run): a real robot-agent with the ROS
backend, real rclpy test nodes (a camera publisher, a command subscriber) and a dashboard link
client. Prints one JSON line of measurements for test_ros.py to judge."""

import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import rclpy
from geometry_msgs.msg import TwistStamped
from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy
from sensor_msgs.msg import CompressedImage

sys.path.insert(0, str(Path(__file__).resolve().parents[2]))
from dashboard.robots.link import RobotLink  # noqa: E402

ROBOT = "duck"
out = {}


def wait(pred, timeout=10.0):
    deadline = time.time() + timeout
    while time.time() < deadline:
        rclpy.spin_once(node, timeout_sec=0.01)
        if pred():
            return True
    return False


folder = Path(tempfile.mkdtemp())
sock = folder / "agent.sock"
agent = subprocess.Popen([str(Path(sys.executable).parent / "robot-agent"), "--backend", "ros", "--robot", ROBOT,
                          "--ros-profile", "generic",
                          "--listen", f"unix:{sock}", "--token-file", str(folder / "token")],
                         stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
try:
    rclpy.init()
    node = rclpy.create_node("tester")
    cam_pub = node.create_publisher(CompressedImage, f"/{ROBOT}/camera_node/image/compressed",
                                    QoSProfile(depth=1, history=HistoryPolicy.KEEP_LAST,
                                               reliability=ReliabilityPolicy.BEST_EFFORT))
    received_cmds = []
    node.create_subscription(TwistStamped, f"/{ROBOT}/car_cmd_switch_node/cmd",
                             lambda m: received_cmds.append((time.time(), m.twist.linear.x, m.twist.angular.z)),
                             QoSProfile(depth=50, reliability=ReliabilityPolicy.RELIABLE))
    deadline = time.time() + 20
    while not sock.exists() and time.time() < deadline:
        time.sleep(0.05)
    link = RobotLink(f"unix:{sock}", (folder / "token").read_text().strip())
    frames = []
    link.subscribe("camera/front", frames.append)
    link.start()
    out["online"] = link.wait_online(10)
    out["describe_backend"] = link.description.get("backend")
    # wait for discovery both ways before measuring (volatile QoS drops early messages)
    out["camera_matched"] = wait(lambda: cam_pub.get_subscription_count() >= 1)
    out["cmd_matched"] = wait(lambda: node.count_publishers(f"/{ROBOT}/car_cmd_switch_node/cmd") >= 1)

    sent = []
    for i in range(30):
        msg = CompressedImage()
        msg.format = "jpeg"
        msg.header.stamp.sec, msg.header.stamp.nanosec = 1_700_000_000 + i, 123_456_000
        payload = b"\xff\xd8" + os.urandom(20_000 + i) + b"\xff\xd9"
        msg.data = payload
        cam_pub.publish(msg)
        sent.append((msg.header.stamp.sec + 0.123456, payload))
        wait(lambda: False, timeout=1 / 30)
    wait(lambda: len(frames) >= 25, timeout=5)
    by_stamp = {round(s, 6): p for s, p in sent}
    out["frames_received"] = len(frames)
    out["frames_identical"] = all(by_stamp.get(round(f.stamp, 6)) == f.payload for f in frames) and bool(frames)

    # drive at 20 Hz for 1 s
    for _ in range(20):
        link.drive(0.2, 0.5)
        wait(lambda: False, timeout=0.05)
    last_command = time.time()
    moving = [c for c in received_cmds if c[1] > 0]
    out["cmd_seen"] = bool(moving)
    out["cmd_last_values"] = moving[-1][1:] if moving else None
    wait(lambda: any(t > last_command and x == 0.0 and z == 0.0 for t, x, z in received_cmds), timeout=3)
    zero = next((t for t, x, z in received_cmds if t > last_command and x == 0 and z == 0), None)
    out["deadman_zero_after_s"] = None if zero is None else zero - last_command

    # driving, then the driving link closes
    for _ in range(10):
        link.drive(0.2, 0.0)
        wait(lambda: False, timeout=0.05)
    closed_at = time.time()
    link.stop()
    wait(lambda: any(t > closed_at and x == 0.0 for t, x, z in received_cmds), timeout=3)
    zero = next((t for t, x, z in received_cmds if t > closed_at and x == 0), None)
    out["link_loss_zero_after_s"] = None if zero is None else zero - closed_at

    # the dashboard's teleop path: a Socket.IO drive command through the dashboard to rclpy
    from dashboard.app import create_app
    from dashboard.auth import tokens as api_tokens, users
    from dashboard.config import load_config

    app = create_app(load_config(folder / "dash", robots=[f"unix:{sock}"], robot_token_file=folder / "token"))
    st = app.extensions["robot_dashboard"]
    user = users.create_user(st.db, "op", "correct horse battery", "operator")
    op_token, _ = api_tokens.create(st.db, user["id"], "operator")
    st.robots.start()
    st.robots.links[0].wait_online(10)
    st.robots.links[0].subscribe("camera/front")
    client = st.socketio.test_client(app, namespace="/teleop", auth={"token": op_token})
    acquired = client.emit("acquire", {"robot": ROBOT}, namespace="/teleop", callback=True)
    teleop_acks = []
    before_teleop = time.time()
    for i in range(10):
        frame = CompressedImage()
        frame.format = "jpeg"
        frame.data = b"\xff\xd8" + os.urandom(1000) + b"\xff\xd9"
        cam_pub.publish(frame)  # fresh video, or the dashboard holds motion
        wait(lambda: False, timeout=0.03)
        teleop_acks.append(client.emit("drive", {"robot": ROBOT, "v": 0.15, "omega": -0.3, "seq": i},
                                       namespace="/teleop", callback=True))
        wait(lambda: False, timeout=0.02)
    wait(lambda: any(t > before_teleop and abs(x - 0.15) < 1e-9 for t, x, z in received_cmds), timeout=3)
    out["teleop_acquired"] = acquired.get("ok")
    out["teleop_acks_held"] = [a.get("held") for a in teleop_acks]
    out["teleop_reached_rclpy"] = any(t > before_teleop and abs(x - 0.15) < 1e-9 and abs(z + 0.3) < 1e-9
                                      for t, x, z in received_cmds)
    client.emit("stop", {"robot": ROBOT}, namespace="/teleop", callback=True)
    client.disconnect(namespace="/teleop")

    # diagnostics through the dashboard: a 20 Hz stamped topic, its rate and latency
    import threading

    from sensor_msgs.msg import Range

    range_pub = node.create_publisher(Range, "/tester/range", 10)
    publishing = threading.Event()
    published = []

    def publish_20hz():
        next_at = time.monotonic()
        while not publishing.is_set():
            msg = Range()
            now = time.time()
            msg.header.stamp.sec, msg.header.stamp.nanosec = int(now), int((now % 1) * 1e9)
            msg.range = 0.5 + 0.01 * (len(published) % 10)
            range_pub.publish(msg)
            published.append(time.monotonic())
            next_at += 0.05
            time.sleep(max(0.0, next_at - time.monotonic()))

    threading.Thread(target=publish_20hz, daemon=True).start()
    wait(lambda: "/tester/range" in dict(node.get_topic_names_and_types()), timeout=5)
    admin = users.create_user(st.db, "viewer1", "correct horse battery", "viewer")
    view_token, _ = api_tokens.create(st.db, admin["id"], "viewer")
    http = app.test_client()
    headers = {"Authorization": f"Bearer {view_token}"}
    graph = http.get(f"/api/diagnostics/ros/graph?robot={ROBOT}", headers=headers).json
    out["diag_graph"] = {"source": graph.get("source"),
                         "topics": {t["name"]: [t["types"], t["publishers"]] for t in graph.get("topics", [])}}
    echo = http.get(f"/api/diagnostics/ros/echo?robot={ROBOT}&topic=/tester/range&seconds=3&max_samples=5",
                    headers=headers).json
    publishing.set()
    span = published[-1] - published[0] if len(published) > 1 else 0
    out["diag_echo"] = {"rate_hz": echo.get("rate_hz"), "latency_ms": echo.get("latency_ms"),
                        "bandwidth_bps": echo.get("bandwidth_bps"), "fields": sorted(echo.get("samples", [{}])[0]),
                        "published_hz": (len(published) - 1) / span if span else None, "error": echo.get("error")}
    st.robots.stop()

    link2 = RobotLink(f"unix:{sock}", (folder / "token").read_text().strip()).start()
    link2.wait_online(10)
    graph = link2.call("ros.graph")
    out["graph_topics"] = {t["name"]: t["types"] for t in graph["topics"]}
    out["graph_nodes"] = graph["nodes"]
    # a driver holding a constant command: the command topic carries the 10 Hz keep-alive
    driving = threading.Event()

    def drive_20hz():
        while not driving.is_set():
            link2.drive(0.1, 0.0)
            time.sleep(0.05)

    driver = threading.Thread(target=drive_20hz, daemon=True)
    driver.start()
    time.sleep(0.5)  # past the acceleration ramp, whose every step is a change (published at once)
    echo = link2.call("ros.echo", {"topic": f"/{ROBOT}/car_cmd_switch_node/cmd", "seconds": 1.0, "max_samples": 3},
                      timeout=5)
    out["echo"] = {"type": echo["type"], "rate_hz": echo["rate_hz"], "samples": echo["samples"][:1]}
    # shutdown of the agent while someone drives publishes a zero
    before_stop = time.time()
    driving.set()
    driver.join()
    agent.terminate()
    agent.wait(timeout=10)
    wait(lambda: False, timeout=0.5)
    link2.stop()
    out["zero_on_shutdown"] = any(t > before_stop and x == 0 for t, x, z in received_cmds)
finally:
    if agent.poll() is None:
        agent.kill()
    out["agent_log_tail"] = agent.stdout.read()[-2000:] if agent.stdout else ""
print("RESULT " + json.dumps(out, default=str))
