#!/usr/bin/env python3
"""A teleop session's recording (the Drive page's Record button): a simulated Duckiebot
(robot-agent --backend sim --fps 30) and a dashboard; an operator's Socket.IO client drives at
20 Hz for --seconds without recording, then for --seconds while recording (record_start ...
record_stop, as the page does). Reports

- the .rrd's size over the sum of the JPEG frames it holds (the same frames, counted by a link
  of the bench's own to the agent over the recording's time span; target <= 1.5x), and
- the recording's CPU cost: the dashboard's CPU (every process of `dashboard serve`: the
  gunicorn master and worker) while recording minus while not, in % of one core (target < 10 %).

    .venv/bin/python bench/teleop_recording.py --seconds 60      # the recorded run
    .venv/bin/python bench/teleop_recording.py --seconds 3       # a smoke run
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

import psutil
import requests
import socketio

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))
from dashboard.robots.link import RobotLink  # noqa: E402  (the bench's own view of the camera)

sys.path.insert(0, str(ROOT / "bench"))
from lab_page import cli, free_port, start  # noqa: E402  (the benches' one way to start things)

BIN = Path(sys.executable).parent
ROBOT = "duckiebot"
PASSWORD = "bench-password-1234"
NS = "/teleop"


def cpu_seconds(root: psutil.Process) -> float:
    """User + system CPU of ``root`` and every process under it (gunicorn's master and workers)."""
    total = 0.0
    for p in [root, *root.children(recursive=True)]:
        try:
            t = p.cpu_times()
            total += t.user + t.system
        except psutil.NoSuchProcess:
            pass
    return total


class Driver(threading.Thread):
    """Drives forward and back at 20 Hz (as a held key does), so commands flow all the time."""

    def __init__(self, client: socketio.Client, stop: threading.Event):
        super().__init__(daemon=True)
        self.client, self.stop, self.sent = client, stop, 0

    def run(self):
        seq, t0 = 0, time.monotonic()
        while not self.stop.is_set():
            seq += 1
            v = 0.2 if int(time.monotonic() - t0) % 4 < 2 else -0.2  # stay near the start
            self.client.emit("drive", {"robot": ROBOT, "v": v, "omega": 0.3, "seq": seq}, namespace=NS)
            self.sent += 1
            time.sleep(0.05)


class FrameSizes:
    """The JPEG frames the agent sends (stamp, size), from a link of the bench's own."""

    def __init__(self, link: RobotLink):
        self.link, self.frames, self._lock = link, [], threading.Lock()
        link.subscribe("camera/front", self._on, every=True)

    def _on(self, msg):
        with self._lock:
            self.frames.append((float(msg.stamp) - self.link.clock_offset(), len(msg.payload)))

    def between(self, t0: float, t1: float) -> tuple[int, int]:
        with self._lock:
            sizes = [n for t, n in self.frames if t0 <= t <= t1]
        return len(sizes), sum(sizes)


def window(dashboard: psutil.Process, seconds: float) -> float:
    c0, t0 = cpu_seconds(dashboard), time.monotonic()
    time.sleep(seconds)
    return 100 * (cpu_seconds(dashboard) - c0) / (time.monotonic() - t0)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--seconds", type=float, default=60, help="each window: without, then with recording")
    ap.add_argument("--out", type=Path, help="write the result as JSON here too")
    args = ap.parse_args()
    folder = Path(tempfile.mkdtemp(prefix="teleop-recording-bench-"))
    data = folder / "data"
    agent = start([str(BIN / "robot-agent"), "--backend", "sim", "--fps", "30", "--robot", ROBOT,
                   "--listen", f"unix:{folder}/agent.sock", "--token-file", str(folder / "agent.token"),
                   "--log-level", "warning"])
    dashboard = link = client = None
    stop = threading.Event()
    try:
        deadline = time.time() + 30
        while not (folder / "agent.sock").exists():
            if time.time() > deadline or agent.poll() is not None:
                raise SystemExit("the agent did not start")
            time.sleep(0.1)
        cli(data, "users", "add", "benchop", "--role", "operator", stdin=PASSWORD + "\n")
        token = cli(data, "tokens", "create", "--user", "benchop", "--name", "bench").split()[-1]
        port = free_port()
        url = f"http://127.0.0.1:{port}"
        dashboard = start([str(BIN / "dashboard"), "serve", "--data-dir", str(data), "--port", str(port),
                           "--robot", f"unix:{folder}/agent.sock", "--robot-token-file", str(folder / "agent.token"),
                           "--log-level", "warning"])
        headers = {"Authorization": f"Bearer {token}"}
        deadline = time.time() + 30
        while True:
            try:
                if requests.get(f"{url}/api/teleop/{ROBOT}/state", headers=headers, timeout=2).json().get("online"):
                    break
            except (requests.RequestException, ValueError):
                pass
            if time.time() > deadline:
                raise SystemExit("the dashboard does not show the robot online")
            time.sleep(0.2)
        link = RobotLink(f"unix:{folder}/agent.sock", (folder / "agent.token").read_text().strip(),
                         client_name="bench").start()
        if not link.wait_online(10):
            raise SystemExit("the bench's own link did not come up")
        frames = FrameSizes(link)

        client = socketio.Client()
        client.connect(url, namespaces=[NS], auth={"token": token}, transports=["websocket"])
        assert client.call("join", {"robot": ROBOT}, namespace=NS)["ok"]
        acquired = client.call("acquire", {"robot": ROBOT}, namespace=NS)
        if not acquired.get("ok"):
            raise SystemExit(f"could not take control: {acquired}")
        driver = Driver(client, stop)
        driver.start()
        time.sleep(2)  # warm-up: the camera and the state loop are flowing
        proc = psutil.Process(dashboard.pid)
        without = window(proc, args.seconds)

        started = client.call("record_start", {"robot": ROBOT}, namespace=NS, timeout=30)
        if not started.get("ok"):
            raise SystemExit(f"record_start: {started}")
        with_recording = window(proc, args.seconds)
        stopped = client.call("record_stop", {"robot": ROBOT}, namespace=NS, timeout=60)["recording"]
        stop.set()
        driver.join(timeout=2)

        listed = requests.get(f"{url}/api/teleop/{ROBOT}/recordings", headers=headers, timeout=10).json()
        info = next(r for r in listed if r["id"] == stopped["id"])
        rrd = requests.get(url + info["urls"]["file"], headers=headers, timeout=120).content
        n_frames, jpeg_bytes = frames.between(info["started"], info["ended"])
        result = {
            "bench": "teleop_recording", "seconds_per_window": args.seconds,
            "host": {"cores": psutil.cpu_count(), "python": platform.python_version(),
                     "load_avg_1m_at_end": round(os.getloadavg()[0], 2)},
            "recording": {"frames": info["frames"], "poses": info["poses"], "commands": info["commands"],
                          "duration_s": info["duration_s"], "rrd_bytes": len(rrd)},
            "jpeg_frames_seen_by_bench": n_frames, "jpeg_bytes": jpeg_bytes,
            "size_ratio": round(len(rrd) / jpeg_bytes, 3) if jpeg_bytes else None,
            "size_target": "<= 1.5",
            "dashboard_cpu_percent": {"without_recording": round(without, 2), "recording": round(with_recording, 2),
                                      "cost": round(with_recording - without, 2)},
            "cpu_target": "cost < 10 % of one core",
            "drive_commands_sent": driver.sent,
        }
        print(json.dumps(result, indent=2))
        if args.out:
            args.out.write_text(json.dumps(result, indent=2) + "\n")
    finally:
        stop.set()
        if client is not None:
            client.disconnect()
        if link is not None:
            link.stop()
        for proc in (dashboard, agent):
            if proc is not None and proc.poll() is None:
                os.killpg(proc.pid, 15)
                try:
                    proc.wait(timeout=15)
                except subprocess.TimeoutExpired:
                    os.killpg(proc.pid, 9)


if __name__ == "__main__":
    main()
