#!/usr/bin/env python3
"""Twenty robots and a hundred viewers on one operator machine (issue 18): `robot-agent --lab
20` (one process, one world, a 12 x 3 loop with room for them) -> `dashboard serve` (gunicorn,
the default) linked to the twenty -> VIEWERS Fleet pages, each polling `GET
/api/fleet/robots` at the page's own rate (its `page_poll_s` setting, 2 s by default), from
USERS viewer accounts (the REST budget is per user: a hundred people are not one user), and
optionally MJPEG viewers spread over the robots' cameras.

Per window (5 s): the dashboard's CPU (every `dashboard serve` process: gunicorn's master and
worker) and RSS, the agent's CPU, the snapshot's latency as viewers see it (request to
response, p50/p99), how fresh the states are (a snapshot's age when a viewer receives it:
received minus `generated_at`, p50/p99), the requests served and failed, and how long an
e-stop takes to reach a viewer (one robot's e-stop toggled per window by the bench's own link;
the first viewer that sees it). Prints JSON: medians and spreads over the
windows, as bench/sim_lab.py does. Counts and time are bounded (at most 500 viewers, 100
MJPEG viewers, 600 s).

    .venv/bin/python bench/fleet.py [--seconds 30] [--viewers 100] [--mjpeg 0] [--fps 10] [--server werkzeug]
"""

import argparse
import json
import os
import platform
import random
import sys
import tempfile
import threading
import time
from pathlib import Path

import psutil
import requests

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "bench"))
from dashboard.robots.link import RobotLink  # noqa: E402
from lab_page import LabDashboard, MjpegViewer  # noqa: E402  (the same start-up and teardown)
from sim_lab import WINDOW_S, spread  # noqa: E402  (the same statistics)

ROBOTS = 20
NAMES = ["fleetbot"] + [f"fleetbot{i}" for i in range(2, ROBOTS + 1)]
TOGGLED = "fleetbot7"  # the robot whose e-stop the bench toggles once per window


def long_loop(path: Path, straights: int = 10) -> None:
    """A 12 x 3 loop: 22 straight tiles, room for twenty robots (the bundled loop has six)."""
    rows = [["floor"] * (straights + 4),
            ["floor", "curve_left/W"] + ["straight/W"] * straights + ["curve_left/N", "floor"],
            ["floor", "straight/S"] + ["grass"] * straights + ["straight/N", "floor"],
            ["floor", "curve_left/S"] + ["straight/E"] * straights + ["curve_left/E", "floor"],
            ["floor"] * (straights + 4)]
    path.write_text("tile_size: 0.585\ntiles:\n" + "".join(f"  - [{', '.join(r)}]\n" for r in rows))


def percentile(values: list[float], q: float) -> float | None:
    if not values:
        return None
    values = sorted(values)
    return values[min(len(values) - 1, int(q * len(values)))]


class Viewer(threading.Thread):
    """One Fleet page: GET the snapshot every poll_s (one at a time, as the page does)."""

    def __init__(self, url: str, token: str, poll_s: float, stop: threading.Event, samples: list, lock):
        super().__init__(daemon=True)
        self.url, self.poll_s, self.stop, self.samples, self.lock = url, poll_s, stop, samples, lock
        self.session = requests.Session()
        self.session.headers["Authorization"] = f"Bearer {token}"

    def run(self):
        self.stop.wait(random.uniform(0, self.poll_s))  # pages are not opened in the same millisecond
        while not self.stop.is_set():
            t0 = time.time()
            try:
                resp = self.session.get(self.url, timeout=30)
                t1 = time.time()
                if resp.status_code == 200:
                    snap = resp.json()
                    toggled = next((r["state"] for r in snap["robots"] if r["name"] == TOGGLED), None)
                    sample = (t1, (t1 - t0) * 1000, (t1 - snap["generated_at"]) * 1000, toggled, None)
                else:
                    sample = (t1, (t1 - t0) * 1000, None, None, resp.status_code)
            except requests.RequestException as exc:
                t1 = time.time()
                sample = (t1, (t1 - t0) * 1000, None, None, type(exc).__name__)
            with self.lock:
                self.samples.append(sample)
            self.stop.wait(max(0.0, t0 + self.poll_s - time.time()))


def group_processes(leader: psutil.Process) -> list[psutil.Process]:
    try:
        return [leader, *leader.children(recursive=True)]
    except psutil.NoSuchProcess:
        return []


def cpu_seconds(procs: list[psutil.Process]) -> float:
    total = 0.0
    for proc in procs:
        try:
            t = proc.cpu_times()
            total += t.user + t.system
        except psutil.NoSuchProcess:
            pass
    return total


def rss_mib(procs: list[psutil.Process]) -> float:
    total = 0
    for proc in procs:
        try:
            total += proc.memory_info().rss
        except psutil.NoSuchProcess:
            pass
    return total / 2**20


def measure(stack: LabDashboard, args, stop: threading.Event) -> dict:
    """The viewers, the MJPEG viewers and the bench's own link on the running lab; the windows' figures."""
    url, tokens, snap = stack.url, stack.tokens, stack.lab  # snap: the twenty robots online, none e-stopped
    snapshot_url = f"{url}/api/fleet/robots"
    link = None
    try:
        mjpeg = []
        cameras = [r["camera"]["camera"] for r in snap["robots"]]
        for k in range(args.mjpeg):  # spread over the robots: viewer k watches robot k mod 20
            robot = snap["robots"][k % ROBOTS]["name"]
            mjpeg.append(MjpegViewer(f"{url}/api/camera/{robot}/{cameras[k % ROBOTS]}/mjpeg",
                                     {"Authorization": f"Bearer {tokens[k % len(tokens)]}"}, stop))
            mjpeg[-1].start()
        samples: list = []
        lock = threading.Lock()
        viewers = [Viewer(snapshot_url, tokens[k % len(tokens)], args.poll_s, stop, samples, lock)
                   for k in range(args.viewers)]
        for v in viewers:
            v.start()
        link = RobotLink(stack.sockets()[TOGGLED], stack.token_file.read_text().strip(), "bench").start()
        if not link.wait_online(10):
            raise SystemExit("the bench's own link to the lab did not come up")
        leader = psutil.Process(stack.dashboard.pid)
        agent_proc = psutil.Process(stack.agent.pid)
        time.sleep(3)  # warm up: every page has polled at least once at the default rate
        windows, engaged = [], False
        for _ in range(max(1, int(args.seconds / WINDOW_S))):
            procs = group_processes(leader)
            frames = sum(m.frames for m in mjpeg)
            cpu0, agent0, t0 = cpu_seconds(procs), cpu_seconds([agent_proc]), time.time()
            engaged = not engaged  # toggle the e-stop; the viewers' snapshots show when it arrives
            link.estop("bench") if engaged else link.clear_estop()
            toggled_at, wanted = time.time(), "estop" if engaged else "online"
            time.sleep(WINDOW_S)
            t1 = time.time()
            cpu = 100 * (cpu_seconds(procs) - cpu0) / (t1 - t0)
            agent_cpu = 100 * (cpu_seconds([agent_proc]) - agent0) / (t1 - t0)
            with lock:
                seen = [s for s in samples if t0 <= s[0] < t1]
            ok = [s for s in seen if s[4] is None]
            arrivals = sorted(s[0] for s in ok if s[0] >= toggled_at and s[3] == wanted)
            windows.append({
                "cpu": cpu, "agent_cpu": agent_cpu, "rss_mib": rss_mib(procs),
                "requests_per_s": len(seen) / (t1 - t0), "failed": len(seen) - len(ok),
                "latency_p50_ms": percentile([s[1] for s in ok], 0.5),
                "latency_p99_ms": percentile([s[1] for s in ok], 0.99),
                "age_p50_ms": percentile([s[2] for s in ok], 0.5), "age_p99_ms": percentile([s[2] for s in ok], 0.99),
                "estop_first_seen_ms": (arrivals[0] - toggled_at) * 1000 if arrivals else None,
                "mjpeg_fps_per_viewer": (sum(m.frames for m in mjpeg) - frames) / (t1 - t0) / len(mjpeg) if mjpeg else None,
                "failures": sorted({str(s[4]) for s in seen if s[4] is not None}),
            })

        def over(key):
            values = [w[key] for w in windows if w[key] is not None]
            return spread(values) if values else None

        return {
            "date": time.strftime("%Y-%m-%d %H:%M UTC", time.gmtime()), "machine": platform.platform(),
            "cores": psutil.cpu_count(), "load_avg_1m_at_end": round(os.getloadavg()[0], 2),
            "robots": ROBOTS, "viewers": args.viewers, "users": args.users, "poll_s": args.poll_s,
            "mjpeg_viewers": args.mjpeg, "camera_fps": args.fps, "window_s": WINDOW_S, "windows": len(windows),
            "dashboard_cpu_percent": over("cpu"), "dashboard_rss_mib": over("rss_mib"),
            "agent_cpu_percent": over("agent_cpu"), "requests_per_s": over("requests_per_s"),
            "failed_requests": sum(w["failed"] for w in windows),
            "failures": sorted({f for w in windows for f in w["failures"]}),
            "snapshot_latency_ms_p50": over("latency_p50_ms"), "snapshot_latency_ms_p99": over("latency_p99_ms"),
            "snapshot_age_ms_p50": over("age_p50_ms"), "snapshot_age_ms_p99": over("age_p99_ms"),
            "estop_first_seen_ms": over("estop_first_seen_ms"),
            "mjpeg_fps_per_viewer": over("mjpeg_fps_per_viewer"),
        }
    finally:
        stop.set()
        if link is not None:
            link.stop()


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--seconds", type=float, default=30, help="measured time (after a 3 s warm-up), at most 600")
    ap.add_argument("--viewers", type=int, default=100, help="Fleet pages polling the snapshot (at most 500)")
    ap.add_argument("--users", type=int, default=10, help="viewer accounts the pages are spread over")
    ap.add_argument("--poll-s", type=float, default=2.0, help="each page's poll period (the page_poll_s default)")
    ap.add_argument("--mjpeg", type=int, default=0, help="MJPEG viewers spread over the robots (at most 100)")
    ap.add_argument("--fps", type=float, default=10, help="each robot camera's frame rate (robot-agent --fps)")
    ap.add_argument("--server", choices=["gunicorn", "werkzeug"], default="gunicorn",
                    help="the dashboard's server: gunicorn (dashboard serve) or werkzeug (dashboard serve --dev)")
    args = ap.parse_args()
    if not (0 < args.seconds <= 600 and 1 <= args.viewers <= 500 and 0 <= args.mjpeg <= 100
            and 1 <= args.users <= 50 and 0.2 <= args.poll_s <= 60 and 0 < args.fps <= 30):
        raise SystemExit("out of bounds: 0 < seconds <= 600, 1 <= viewers <= 500, 0 <= mjpeg <= 100, "
                         "1 <= users <= 50, 0.2 <= poll-s <= 60, 0 < fps <= 30")
    map_file = Path(tempfile.mkdtemp(prefix="fleet-bench-")) / "long_loop.yaml"
    long_loop(map_file)
    with LabDashboard("fleet-bench-", args.fps, lambda r: r["online"] and r["estop"] is False,
                      "twenty robots online", names=NAMES, agent_args=["--robot", "fleetbot", "--map", str(map_file)],
                      accounts=[(f"viewer{i}", "viewer") for i in range(args.users)],
                      snapshot_path="/api/fleet/robots", wait_s=60, server=args.server) as stack:
        print(json.dumps({"server": args.server, **measure(stack, args, threading.Event())}, indent=2))


if __name__ == "__main__":
    main()
