#!/usr/bin/env python3
"""Teleop command latency: a Socket.IO client -> dashboard -> robot link -> robot-agent (ROS
backend) -> an rclpy subscriber, p50/p99 over N commands at 20 Hz. Must run inside a private
network namespace (DDS): scripts/netns-run .venv/bin/python bench/teleop_latency.py [--server werkzeug]

--server werkzeug serves the dashboard on the development server (`dashboard serve --dev`)
instead of gunicorn, the default, for the two side by side. --viewers 50 has 50 MJPEG viewers of
the robot's camera (30 fps) served by the same dashboard while the commands are measured. The
viewers run in a process of their own: in the probe's, their 50 threads competed for its GIL
with the ROS subscription whose callback time-stamps each command's arrival, and that wait was
counted as the dashboard's (--viewers-in-probe measures the old way).
N=<commands> in the environment."""

from __future__ import annotations

import argparse
import json
import os
import platform
import signal
import socket
import statistics
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
BIN = Path(sys.executable).parent
ROBOT = "latbot"
N = int(os.environ.get("N", "300"))  # at most 340: the speed steps down 1 mm/s per command from 0.35


def free_port():
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def start_viewers(url: str, token: str, n: int, stop: threading.Event) -> list[int]:
    """``n`` threads reading the camera's MJPEG stream as fast as it comes; frames seen by each."""
    import requests

    frames = [0] * n

    def viewer(k: int):
        with requests.get(f"{url}/api/camera/{ROBOT}/front/mjpeg", stream=True, timeout=10,
                          headers={"Authorization": f"Bearer {token}"}) as resp:
            for chunk in resp.iter_content(65536):
                frames[k] += chunk.count(b"Content-Type: image/jpeg")
                if stop.is_set():
                    return

    for k in range(n):
        threading.Thread(target=viewer, args=(k,), daemon=True).start()
    return frames


def serve_viewers(url: str, n: int) -> None:
    """The viewers' own process: a line on stdin asks for the frames so far (printed as one line
    of JSON), end of input ends it. The token comes in the environment."""
    stop = threading.Event()
    frames = start_viewers(url, os.environ["LATENCY_VIEWER_TOKEN"], n, stop)
    for _ in sys.stdin:
        print(json.dumps(sum(frames)), flush=True)
    stop.set()


class ViewerProcess:
    """The viewers in a process of their own, and their frame count when asked."""

    def __init__(self, url: str, token: str, n: int):
        self.proc = subprocess.Popen([sys.executable, __file__, "--serve-viewers", url, str(n)],
                                     env={**os.environ, "LATENCY_VIEWER_TOKEN": token}, text=True,
                                     stdin=subprocess.PIPE, stdout=subprocess.PIPE, start_new_session=True)

    def frames(self) -> int:
        self.proc.stdin.write("\n")
        self.proc.stdin.flush()
        return json.loads(self.proc.stdout.readline())

    def stop(self) -> None:
        self.proc.stdin.close()
        try:
            self.proc.wait(timeout=10)
        except subprocess.TimeoutExpired:
            os.killpg(self.proc.pid, signal.SIGKILL)
            self.proc.wait()


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--server", choices=["gunicorn", "werkzeug"], default="gunicorn",
                    help="the dashboard's server: gunicorn (dashboard serve) or werkzeug (dashboard serve --dev)")
    ap.add_argument("--viewers", type=int, default=0,
                    help="MJPEG viewers of the robot's camera served by the same dashboard during the run")
    ap.add_argument("--viewers-in-probe", action="store_true",
                    help="run the viewers as threads of this process, as before (they then slow its time stamps)")
    ap.add_argument("--serve-viewers", nargs=2, metavar=("URL", "N"), help=argparse.SUPPRESS)  # the viewers' process
    args = ap.parse_args()
    if args.serve_viewers:
        return serve_viewers(args.serve_viewers[0], int(args.serve_viewers[1]))
    os.environ.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
    os.environ.setdefault("ROS_STATIC_PEERS", "127.0.0.1")
    os.environ.setdefault("ROS_DOMAIN_ID", "43")
    import rclpy
    import requests
    import socketio
    from geometry_msgs.msg import TwistStamped
    from rclpy.qos import QoSProfile, ReliabilityPolicy
    from sensor_msgs.msg import CompressedImage

    work = Path(tempfile.mkdtemp(prefix="teleop-lat-"))
    port = free_port()
    procs = []
    try:
        procs.append(subprocess.Popen([str(BIN / "robot-agent"), "--backend", "ros", "--ros-profile", "generic", "--robot", ROBOT, "--listen",
                                       f"unix:{work}/a.sock", "--token-file", str(work / "a.token"),
                                       "--log-level", "warning"], start_new_session=True))
        for _ in range(100):
            if (work / "a.sock").exists():
                break
            time.sleep(0.1)
        data = work / "dash"
        procs.append(subprocess.Popen([str(BIN / "dashboard"), "serve", "--data-dir", str(data), "--port", str(port),
                                       "--robot", f"unix:{work}/a.sock", "--robot-token-file", str(work / "a.token"),
                                       "--log-level", "warning", *(["--dev"] if args.server == "werkzeug" else [])],
                                      start_new_session=True, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL))
        url = f"http://127.0.0.1:{port}"
        for _ in range(200):
            try:
                if requests.get(url + "/healthz", timeout=1).ok:
                    break
            except requests.RequestException:  # not listening yet, or gunicorn's worker still starting
                time.sleep(0.1)
        cli = lambda *a, **k: subprocess.run([str(BIN / "dashboard"), *a, "--data-dir", str(data)],  # noqa: E731
                                             capture_output=True, text=True, check=True, **k)
        cli("users", "add", "op", "--role", "operator", input="bench password 123\n")
        token = cli("tokens", "create", "--user", "op").stdout.strip().splitlines()[-1]

        rclpy.init()
        node = rclpy.create_node("latency_probe")
        arrivals = {}
        node.create_subscription(TwistStamped, f"/{ROBOT}/car_cmd_switch_node/cmd",
                                 lambda m: arrivals.setdefault(round(m.twist.linear.x, 4), time.perf_counter()),
                                 QoSProfile(depth=100, reliability=ReliabilityPolicy.RELIABLE))
        cam = node.create_publisher(CompressedImage, f"/{ROBOT}/camera_node/image/compressed", 1)
        stop = threading.Event()

        def camera():  # fresh video, or teleop holds motion
            msg = CompressedImage()
            msg.format = "jpeg"
            msg.data = b"\xff\xd8" + bytes(20_000) + b"\xff\xd9"
            while not stop.is_set():
                cam.publish(msg)
                time.sleep(1 / 30)

        def spin():
            while not stop.is_set():
                rclpy.spin_once(node, timeout_sec=0.01)

        threading.Thread(target=camera, daemon=True).start()
        threading.Thread(target=spin, daemon=True).start()
        client = socketio.Client(reconnection=False)
        client.connect(url, namespaces=["/teleop"], transports=["websocket"], auth={"token": token})
        for _ in range(100):
            if node.count_publishers(f"/{ROBOT}/car_cmd_switch_node/cmd") and cam.get_subscription_count():
                break
            time.sleep(0.1)
        if args.viewers_in_probe:
            in_probe = start_viewers(url, token, args.viewers, stop)
            frames_seen = lambda: sum(in_probe)  # noqa: E731
        else:
            viewers = ViewerProcess(url, token, args.viewers)
            procs.append(viewers.proc)
            frames_seen = viewers.frames
        time.sleep(1.5)
        assert client.call("acquire", {"robot": ROBOT}, namespace="/teleop")["ok"]
        frames_before, t_drive = frames_seen(), time.perf_counter()
        sent, held = {}, 0
        # Speed-ups are acceleration-limited by design (a step that arrives just after a control
        # tick is published at the next tick, 20 ms later), so the measured commands slow down
        # by 1 mm/s each, which the agent applies at once; 20 warm-up commands reach the start speed.
        start_v = 0.35
        for w in range(20):  # seq rises: the dashboard drops a command not newer than one it sent
            client.call("drive", {"robot": ROBOT, "v": start_v, "omega": 0.0, "seq": w - 20}, namespace="/teleop")
            time.sleep(0.05)
        for i in range(N):
            v = round(start_v - (i + 1) * 0.001, 4)
            t = time.perf_counter()
            ack = client.call("drive", {"robot": ROBOT, "v": v, "omega": 0.0, "seq": i}, namespace="/teleop")
            if ack.get("held"):
                held += 1
            sent[v] = t
            time.sleep(max(0.0, 0.05 - (time.perf_counter() - t)))
        time.sleep(0.5)
        lat = sorted((arrivals[v] - t) * 1000 for v, t in sent.items() if v in arrivals)
        viewer_fps = (frames_seen() - frames_before) / (time.perf_counter() - t_drive) / max(1, args.viewers)
        client.call("stop", {"robot": ROBOT}, namespace="/teleop")
        client.disconnect()
        stop.set()
        result = {
            "date": time.strftime("%Y-%m-%d %H:%M UTC", time.gmtime()), "machine": platform.platform(),
            "server": args.server, "camera_viewers": args.viewers,
            "viewers_in": "probe" if args.viewers_in_probe else "own process",
            "viewer_fps": round(viewer_fps, 1) if args.viewers else None, "commands": N, "delivered": len(lat), "held": held,
            "p50_ms": round(statistics.median(lat), 3), "p99_ms": round(lat[int(0.99 * (len(lat) - 1))], 3),
            "max_ms": round(lat[-1], 3), "over_8ms": sum(1 for x in lat if x > 8),
        }
        print(json.dumps(result))
        name = "teleop_latency" + ("" if args.server == "gunicorn" else "-werkzeug") + \
            (f"-{args.viewers}viewers" if args.viewers else "")
        out = ROOT / "bench" / "out" / f"{name}.json"
        out.parent.mkdir(parents=True, exist_ok=True)
        out.write_text(json.dumps(result, indent=2))
    finally:
        for p in procs:
            try:
                os.killpg(p.pid, signal.SIGTERM)
                p.wait(timeout=10)
            except Exception:
                pass


if __name__ == "__main__":
    main()
