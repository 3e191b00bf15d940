#!/usr/bin/env python3
"""The three-robot lab as the Autolab Lab page sees it: `robot-agent --lab 3` (30 fps per
camera) -> `dashboard serve` linked to the three robots -> one MJPEG viewer per camera and a
poller of `GET /api/autolab/lab` at the page's own rate (its `page_poll_ms` setting, 100 ms by
default), with an operator's API token, as the page does. Per 5 s window: CPU of the agent and
of the dashboard process, and per robot the MJPEG fps a viewer receives, how often the page
sees a new pose, and the pose's age when the page receives it (the snapshot's `age_s`, which
the dashboard computes on its clock, plus the half round trip of the request). Prints JSON.

    .venv/bin/python bench/lab_page.py [--seconds 30] [--poll-ms 100]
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
import requests

ROOT = Path(__file__).resolve().parent.parent
BIN = ROOT / ".venv" / "bin"
sys.path.insert(0, str(ROOT / "bench"))
from sim_lab import NAMES, WINDOW_S, spread  # noqa: E402  (the same lab, the same statistics)

PASSWORD = "bench lab page password 42"


def free_port() -> int:
    import socket

    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def cli(data_dir: Path, *args: str, stdin: str | None = None) -> str:
    done = subprocess.run([str(BIN / "dashboard"), *args, "--data-dir", str(data_dir)], input=stdin,
                          capture_output=True, text=True, timeout=60)
    if done.returncode:
        raise SystemExit(f"dashboard {' '.join(args)}: {done.stderr}")
    return done.stdout


def start(cmd: list[str]) -> subprocess.Popen:
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, start_new_session=True)
    threading.Thread(target=lambda: [None for _ in proc.stdout], daemon=True).start()
    return proc


class LabDashboard:
    """`robot-agent --lab N` (the robots ``names``, three by default) and a `dashboard serve`
    linked to its robots, with an API token per account of ``accounts`` (``tokens``; ``token``
    and ``headers`` are the first's, an operator by default); ``lab`` is the first snapshot of
    ``snapshot_path`` that lists every robot and satisfies ``ready`` for each. Both ended on exit."""

    def __init__(self, prefix: str, fps: float, ready, what: str, *, names: list[str] = NAMES,
                 agent_args: list[str] = (), accounts: list[tuple[str, str]] = (("benchop", "operator"),),
                 snapshot_path: str = "/api/autolab/lab", wait_s: float = 30, server: str = "gunicorn"):
        self.prefix, self.fps, self.ready, self.what = prefix, fps, ready, what
        self.dev = ["--dev"] if server == "werkzeug" else []  # the development server, for a side-by-side run
        self.names, self.agent_args, self.accounts = list(names), list(agent_args), list(accounts)
        self.snapshot_path, self.wait_s = snapshot_path, wait_s
        self.agent = self.dashboard = None

    def __enter__(self) -> "LabDashboard":
        self.folder = folder = Path(tempfile.mkdtemp(prefix=self.prefix))
        data = folder / "data"
        self.token_file = folder / "lab.token"
        self.agent = start([str(BIN / "robot-agent"), "--lab", str(len(self.names)), *self.agent_args,
                            "--fps", str(self.fps), "--listen", f"unix:{folder}/{{robot}}.sock",
                            "--token-file", str(self.token_file), "--log-level", "warning"])
        try:
            deadline = time.time() + self.wait_s
            while not all((folder / f"{n}.sock").exists() for n in self.names):
                if time.time() > deadline or self.agent.poll() is not None:
                    raise SystemExit("the lab did not start")
                time.sleep(0.1)
            self.tokens = []
            for name, role in self.accounts:
                cli(data, "users", "add", name, "--role", role, stdin=PASSWORD + "\n")
                self.tokens.append(cli(data, "tokens", "create", "--user", name, "--name", "bench").split()[-1])
            self.token = self.tokens[0]
            port = free_port()
            self.url = f"http://127.0.0.1:{port}"
            self.dashboard = start([str(BIN / "dashboard"), "serve", *self.dev, "--data-dir", str(data), "--port", str(port),
                                    "--robot", ",".join(f"unix:{folder}/{n}.sock" for n in self.names),
                                    "--robot-token-file", str(self.token_file), "--log-level", "warning"])
            self.headers = {"Authorization": f"Bearer {self.token}"}
            self.lab = None
            deadline = time.time() + self.wait_s
            while time.time() < deadline:
                try:
                    self.lab = requests.get(self.url + self.snapshot_path, headers=self.headers, timeout=5).json()
                    robots = self.lab["robots"]
                    if {r["name"] for r in robots} >= set(self.names) and all(self.ready(r) for r in robots):
                        return self
                except (requests.RequestException, ValueError, KeyError):  # also while gunicorn's worker starts
                    pass
                time.sleep(0.2)
            raise SystemExit(f"the dashboard does not show the lab's {self.what}: {self.lab}")
        except BaseException:
            self.__exit__()
            raise

    def sockets(self) -> dict[str, str]:
        """robot name -> the address of its link (``unix:...``)."""
        return {n: f"unix:{self.folder}/{n}.sock" for n in self.names}

    def cameras(self) -> dict[str, str]:
        return {r["name"]: r["camera"].split("/", 1)[1] for r in self.lab["robots"]}  # "robot/camera"

    def __exit__(self, *exc) -> None:
        for proc in (self.dashboard, self.agent):
            if proc is not None and proc.poll() is None:
                os.killpg(proc.pid, signal.SIGTERM)
                try:
                    proc.wait(timeout=15)
                except subprocess.TimeoutExpired:
                    os.killpg(proc.pid, signal.SIGKILL)


class MjpegViewer(threading.Thread):
    """Reads one camera's MJPEG stream as fast as it comes and counts its frames."""

    def __init__(self, url: str, headers: dict, stop: threading.Event):
        super().__init__(daemon=True)
        self.url, self.headers, self.stop, self.frames = url, headers, stop, 0

    def run(self):
        with requests.get(self.url, headers=self.headers, stream=True, timeout=10) as resp:
            resp.raise_for_status()
            for chunk in resp.iter_content(65536):
                self.frames += chunk.count(b"Content-Type: image/jpeg")
                if self.stop.is_set():
                    return


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--seconds", type=float, default=30)
    ap.add_argument("--poll-ms", type=float, default=100, help="the Lab page's poll period (its default setting)")
    args = ap.parse_args()
    stop = threading.Event()
    with LabDashboard("lab-page-bench-", 30, lambda r: (r.get("pose") or {}).get("age_s") is not None,
                      "poses") as stack:
        url, headers, cameras = stack.url, stack.headers, stack.cameras()
        agent, dashboard = stack.agent, stack.dashboard
        viewers = {}
        for name in NAMES:
            viewers[name] = MjpegViewer(f"{url}/api/camera/{name}/{cameras[name]}/mjpeg", headers, stop)
            viewers[name].start()
        samples = {n: [] for n in NAMES}  # (received at, pose tuple, age in ms)
        lock = threading.Lock()

        def poll():
            session = requests.Session()
            while not stop.is_set():
                t0 = time.time()
                snapshot = session.get(f"{url}/api/autolab/lab", headers=headers, timeout=5).json()
                t1 = time.time()
                with lock:
                    for robot in snapshot["robots"]:
                        pose = robot.get("pose") or {}
                        if pose.get("age_s") is not None:
                            samples[robot["name"]].append(
                                (t1, (pose["x"], pose["y"], pose["yaw"]), pose["age_s"] * 1000 + (t1 - t0) * 500))
                time.sleep(max(0.0, t0 + args.poll_ms / 1000 - time.time()))

        threading.Thread(target=poll, daemon=True).start()
        # each with its children: `dashboard serve` is gunicorn's master and its worker
        procs = {"agent": psutil.Process(agent.pid), "dashboard": psutil.Process(dashboard.pid)}

        def cpu_s(proc) -> float:
            return sum(t.user + t.system for t in (p.cpu_times() for p in [proc, *proc.children(recursive=True)]))

        time.sleep(3)  # warm up
        windows = []
        for _ in range(max(1, int(args.seconds / WINDOW_S))):
            frames = {n: viewers[n].frames for n in NAMES}
            cpu0 = {k: cpu_s(p) for k, p in procs.items()}
            t0 = time.time()
            time.sleep(WINDOW_S)
            t1 = time.time()
            cpu = {k: 100 * (cpu_s(p) - cpu0[k]) / (t1 - t0) for k, p in procs.items()}
            with lock:
                seen = {n: [s for s in samples[n] if t0 <= s[0] < t1] for n in NAMES}
            windows.append({"cpu": cpu, "fps": {n: (viewers[n].frames - frames[n]) / (t1 - t0) for n in NAMES},
                            "new_pose_hz": {n: len({s[1] for s in seen[n]}) / (t1 - t0) for n in NAMES},
                            "age_ms": {n: statistics.median(s[2] for s in seen[n]) for n in NAMES},
                            "age_p95_ms": {n: sorted(s[2] for s in seen[n])[int(0.95 * len(seen[n]))] for n in NAMES}})
        print(json.dumps({
            "date": time.strftime("%Y-%m-%d %H:%M UTC", time.gmtime()), "machine": platform.platform(),
            "cores": psutil.cpu_count(), "load_avg_1m_at_end": round(os.getloadavg()[0], 2),
            "poll_ms": args.poll_ms, "window_s": WINDOW_S, "windows": len(windows),
            "agent_cpu_percent": spread([w["cpu"]["agent"] for w in windows]),
            "dashboard_cpu_percent": spread([w["cpu"]["dashboard"] for w in windows]),
            "robots": {n: {"mjpeg_fps": spread([w["fps"][n] for w in windows]),
                           "new_pose_hz_on_page": spread([w["new_pose_hz"][n] for w in windows]),
                           "pose_age_ms_median": spread([w["age_ms"][n] for w in windows]),
                           "pose_age_ms_p95": spread([w["age_p95_ms"][n] for w in windows])} for n in NAMES},
        }, indent=2))
        stop.set()


if __name__ == "__main__":
    main()
