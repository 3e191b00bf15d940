#!/usr/bin/env python3
"""A three-robot simulated lab (`robot-agent --lab 3`, 30 fps per camera): the agent process's
CPU with nobody watching, then with every robot's camera and localization subscribed by link
clients (the dashboard's RobotLink, as the Lab page's dashboard sees them): per 5 s window the
process CPU, and per robot the camera fps, the pose rate and the pose age (arrival minus the
pose's time). Prints JSON: medians and spreads over the windows.

    .venv/bin/python bench/sim_lab.py [--seconds 50] [--idle 10]
"""

import argparse
import json
import os
import platform
import signal
import statistics
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

import psutil

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))
from dashboard.robots.link import RobotLink  # noqa: E402

NAMES = ["duckiebot", "duckiebot2", "duckiebot3"]
WINDOW_S = 5.0


def spread(values):
    values = sorted(values)
    return {"median": round(statistics.median(values), 3), "min": round(values[0], 3), "max": round(values[-1], 3)}


def cpu_percent(proc: psutil.Process, seconds: float) -> float:
    before, t0 = proc.cpu_times(), time.monotonic()
    time.sleep(seconds)
    after, t1 = proc.cpu_times(), time.monotonic()
    return 100 * (after.user + after.system - before.user - before.system) / (t1 - t0)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--seconds", type=float, default=50, help="measured time with everything subscribed")
    ap.add_argument("--idle", type=float, default=10, help="measured time with nobody subscribed")
    args = ap.parse_args()
    folder = Path(tempfile.mkdtemp(prefix="sim-lab-bench-"))
    agent = subprocess.Popen([str(ROOT / ".venv" / "bin" / "robot-agent"), "--lab", "3", "--fps", "30",
                              "--listen", f"unix:{folder}/{{robot}}.sock", "--token-file", str(folder / "lab.token"),
                              "--log-level", "warning"], stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
                             start_new_session=True)
    links: dict[str, RobotLink] = {}
    try:
        for line in agent.stdout:
            if "lab ready" in line:
                break
        else:
            raise SystemExit("the lab did not start")
        threading.Thread(target=lambda: [None for _ in agent.stdout], daemon=True).start()
        proc = psutil.Process(agent.pid)
        token = (folder / "lab.token").read_text().strip()
        time.sleep(2)
        idle = [cpu_percent(proc, WINDOW_S) for _ in range(max(1, int(args.idle / WINDOW_S)))]

        ages = {n: [] for n in NAMES}  # (arrival time, age in ms)
        lock = threading.Lock()

        def on_pose(name):
            def record(msg):
                now = time.time()
                with lock:
                    ages[name].append((now, (now - msg.payload["t"]) * 1000))
            return record

        for name in NAMES:
            link = RobotLink(f"unix:{folder}/{name}.sock", token, "bench")
            link.subscribe("camera/front")
            link.subscribe("localization", on_pose(name))
            links[name] = link.start()
        assert all(link.wait_online(10) for link in links.values())
        time.sleep(3)  # warm up
        windows = []
        for _ in range(max(1, int(args.seconds / WINDOW_S))):
            seqs = {n: links[n].latest["camera/front"].seq for n in NAMES}
            t0 = time.time()
            cpu = cpu_percent(proc, WINDOW_S)
            t1 = time.time()
            with lock:
                poses = {n: [a for at, a in ages[n] if t0 <= at < t1] for n in NAMES}
            windows.append({"cpu": cpu,
                            "fps": {n: (links[n].latest["camera/front"].seq - seqs[n]) / (t1 - t0) for n in NAMES},
                            "pose_hz": {n: len(poses[n]) / (t1 - t0) for n in NAMES},
                            "pose_age_ms": {n: statistics.median(poses[n]) for n in NAMES},
                            "pose_age_p95_ms": {n: sorted(poses[n])[int(0.95 * len(poses[n]))] for n in NAMES}})
        out = {
            "date": time.strftime("%Y-%m-%d %H:%M UTC", time.gmtime()), "machine": platform.platform(),
            "cpu_model": next((l.split(":", 1)[1].strip() for l in open("/proc/cpuinfo") if l.startswith("model name")), "?"),
            "cores": psutil.cpu_count(), "load_avg_1m_at_end": round(os.getloadavg()[0], 2),
            "window_s": WINDOW_S, "windows": len(windows),
            "idle_cpu_percent": spread(idle),
            "watched_cpu_percent": spread([w["cpu"] for w in windows]),
            "robots": {n: {"camera_fps": spread([w["fps"][n] for w in windows]),
                           "pose_hz": spread([w["pose_hz"][n] for w in windows]),
                           "pose_age_ms_median": spread([w["pose_age_ms"][n] for w in windows]),
                           "pose_age_ms_p95": spread([w["pose_age_p95_ms"][n] for w in windows])} for n in NAMES},
        }
        print(json.dumps(out, indent=2))
    finally:
        for link in links.values():
            link.stop()
        os.killpg(agent.pid, signal.SIGTERM)
        agent.wait(timeout=15)


if __name__ == "__main__":
    main()
