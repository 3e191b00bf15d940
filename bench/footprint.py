"""Idle memory of the robot-side processes: the dashboard with one viewer, the simulated
agent, and the ROS-backed agent (issue 18: dashboard <= 80 MiB, ROS agent <= 60 MiB).

Starts everything on loopback / Unix sockets, lets it settle, then samples RSS, PSS and USS
(/proc/PID/smaps_rollup) once a second, of each process and its children: the dashboard is
gunicorn's master and its one worker (both counted; each listed). The viewer is real Chromium
(Debian's) on the home page, logged in. The ROS agent runs inside scripts/netns-run (needs root
and rclpy).

Which figure is "the dashboard's memory": the PSS of master and worker summed. A page the two
share (the worker is forked from the master) is counted once between them, and a library page
shared with other programs by its share: that is what the robot loses to the dashboard. The
sum of their RSS counts the shared pages twice (an upper bound); USS summed (pages only one of
them maps) is the lower bound, what stopping the dashboard would surely give back. All are
printed, and each process's RSS (the worker's alone is what `ps` shows for the app).

With --robot-install the dashboard rows are measured a second time with the libraries that only
the bench, scale and test extras install (aiohttp, redis, websocket-client) made unimportable
(bench/footprint_site), as on a robot installed without them: python-socketio imports redis
whenever it is present (python-engineio's clients would import aiohttp and websocket-client, but
the dashboard imports Socket.IO without them: dashboard/web/socketio_import.py; requests, which
the Docker SDK installs on a robot too, likewise).

    .venv/bin/python bench/footprint.py [--settle 15] [--samples 10] [--no-ros] [--robot-install]
        [--only TEXT] [--tree DIR ... --rounds N]

Side by side (PSS depends on what else runs, so compare only runs of the same minutes): each
--tree is a checkout (e.g. `git worktree add --detach /tmp/base COMMIT`, with .venv,
node_modules and static/vendor linked from this one) whose dashboard is run instead of this
one's, alternated with the other trees, --rounds times; --only keeps the variants whose name
contains TEXT (e.g. --only "robot install, all").
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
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
PASSWORD = "footprint-bench-password-1"
CHROMIUM_ARGS = ["--headless", "--no-sandbox", "--disable-gpu", "--no-first-run",
                 "--disable-background-networking", "--disable-component-update", "--disable-sync"]


def tree(pid: int) -> list[int]:
    """The process and its children: `dashboard serve` is gunicorn's master and its worker."""
    import psutil

    proc = psutil.Process(pid)
    return [pid, *(c.pid for c in proc.children(recursive=True))]


def process_memory_mib(pid: int) -> tuple[float, float, float]:
    """(RSS, PSS, USS) of one process in MiB; USS: the pages no other process maps."""
    values = {}
    for line in Path(f"/proc/{pid}/smaps_rollup").read_text().splitlines()[1:]:
        key, _, rest = line.partition(":")
        values[key] = int(rest.split()[0])
    return values["Rss"] / 1024, values["Pss"] / 1024, (values["Private_Clean"] + values["Private_Dirty"]) / 1024


def memory_mib(pid: int) -> tuple[float, float, float]:
    """(RSS, PSS, USS) in MiB of the process and its children, summed (PSS splits what they share)."""
    each = [process_memory_mib(member) for member in tree(pid)]
    return tuple(sum(values) for values in zip(*each))


EXTRAS_ONLY = "aiohttp,redis,websocket"  # [bench], [scale], [test]: not on a robot
HEAVY = {"numpy": "/numpy/", "OpenCV": "/cv2/", "rerun": "/rerun_bindings/", "cryptography": "/cryptography/",
         "rclpy": "/rclpy/"}


def heavy_loaded(pid: int) -> list[str]:
    """Which heavy native libraries the process (or a child) has mapped (imported at some point)."""
    maps = "".join(Path(f"/proc/{member}/maps").read_text() for member in tree(pid))
    return [name for name, marker in HEAVY.items() if marker in maps]


def sample(pid: int, settle: float, samples: int) -> dict:
    time.sleep(settle)
    members = tree(pid)
    each: list[list[tuple[float, float, float]]] = []  # per sample, per process: (RSS, PSS, USS)
    for _ in range(samples):
        each.append([process_memory_mib(m) for m in members])
        time.sleep(1)

    def median(process: int | None, kind: int) -> float:
        values = [sum(p[kind] for p in s) if process is None else s[process][kind] for s in each]
        return round(statistics.median(values), 1)

    return {"rss_mib": median(None, 0), "rss_max_mib": round(max(sum(p[0] for p in s) for s in each), 1),
            "pss_mib": median(None, 1), "uss_mib": median(None, 2), "loaded": heavy_loaded(pid),
            "processes": len(members),
            "rss_per_process_mib": [median(k, 0) for k in range(len(members))],
            "pss_per_process_mib": [median(k, 1) for k in range(len(members))],
            "uss_per_process_mib": [median(k, 2) for k in range(len(members))]}


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


class Proc:
    """A child in its own process group, its output kept for waiting on and for errors."""

    def __init__(self, argv: list[str], env: dict | None = None, ready: str | None = None, timeout: float = 30):
        self.lines: list[str] = []
        self.proc = subprocess.Popen(argv, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
                                     start_new_session=True, env={**os.environ, **(env or {})})
        threading.Thread(target=lambda: [self.lines.append(l.rstrip()) for l in self.proc.stdout], daemon=True).start()
        deadline = time.time() + timeout
        while ready and not any(ready in line for line in list(self.lines)):
            if self.proc.poll() is not None or time.time() > deadline:
                self.stop()
                raise RuntimeError(f"{argv[0]} did not start:\n" + "\n".join(self.lines[-30:]))
            time.sleep(0.05)

    @property
    def pid(self) -> int:
        return self.proc.pid

    def stop(self) -> None:
        if self.proc.poll() is None:
            os.killpg(self.proc.pid, signal.SIGTERM)
            try:
                self.proc.wait(timeout=15)
            except subprocess.TimeoutExpired:
                os.killpg(self.proc.pid, signal.SIGKILL)
                self.proc.wait()


def sim_agent(folder: Path) -> Proc:
    return Proc([str(BIN / "robot-agent"), "--backend", "sim", "--robot", "duckiebot", "--listen",
                 f"unix:{folder / 'agent.sock'}", "--token-file", str(folder / "agent.token")], ready=" ready on ")


def in_tree(env: dict, tree: Path | None) -> dict:
    """The environment that runs the dashboard of another checkout (its modules first on the path)."""
    if tree is None:
        return env
    return {**env, "PYTHONPATH": os.pathsep.join(filter(None, [str(tree), env.get("PYTHONPATH")]))}


def dashboard_with_viewer(folder: Path, agent_folder: Path, settle: float, samples: int, env: dict) -> dict:
    import requests
    from playwright.sync_api import sync_playwright

    data, port = folder / "data", free_port()
    url = f"http://127.0.0.1:{port}"
    server = Proc([str(BIN / "dashboard"), "serve", "--data-dir", str(data), "--port", str(port),
                   "--robot", f"unix:{agent_folder / 'agent.sock'}", "--robot-token-file",
                   str(agent_folder / "agent.token")], env=env, ready="listening on")
    try:
        subprocess.run([str(BIN / "dashboard"), "users", "add", "viewer", "--role", "viewer", "--data-dir", str(data)],
                       input=PASSWORD + "\n", text=True, check=True, capture_output=True)
        assert requests.get(url + "/healthz", timeout=5).ok
        at_start = memory_mib(server.pid)[0]  # RSS summed
        with sync_playwright() as p:
            browser = p.chromium.launch(executable_path=shutil.which("chromium") or "/usr/bin/chromium",
                                        args=CHROMIUM_ARGS)
            page = browser.new_page()
            page.goto(url + "/login")
            page.fill('input[name="username"]', "viewer")
            page.fill('input[name="password"]', PASSWORD)
            page.click('button[type="submit"]')
            page.wait_for_url(url + "/")
            result = sample(server.pid, settle, samples)
            browser.close()
        packages = requests.get(url + "/healthz", timeout=5).json().get("packages_active")
        return {**result, "rss_at_start_mib": round(at_start, 1), "packages_active": packages}
    finally:
        server.stop()


def ros_agent(folder: Path, settle: float, samples: int) -> dict:
    """The ROS-backed agent in a private network namespace, with one link client connected."""
    sys.path.insert(0, str(ROOT))
    from dashboard.robots.link import RobotLink

    env = {"ROS_DOMAIN_ID": "42", "ROS_AUTOMATIC_DISCOVERY_RANGE": "LOCALHOST", "ROS_STATIC_PEERS": "127.0.0.1"}
    sock, token = folder / "ros.sock", folder / "ros.token"
    agent = Proc([str(ROOT / "scripts" / "netns-run"), str(BIN / "robot-agent"), "--backend", "ros", "--robot", "duck",
                  "--listen", f"unix:{sock}", "--token-file", str(token)], env=env, ready=" ready on ", timeout=60)
    link = RobotLink(f"unix:{sock}", token.read_text().strip(), "footprint-bench")
    try:
        link.subscribe("telemetry")
        link.start()
        if not link.wait_online(15):
            raise RuntimeError(f"the ROS agent did not answer: {link.last_error}")
        return sample(agent.pid, settle, samples)
    finally:
        link.stop()
        agent.stop()


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--settle", type=float, default=15, help="seconds idle before sampling")
    parser.add_argument("--samples", type=int, default=10, help="one per second")
    parser.add_argument("--no-ros", action="store_true", help="skip the ROS-backed agent")
    parser.add_argument("--robot-install", action="store_true",
                        help="also measure the dashboard without the extras' libraries (as on a robot)")
    parser.add_argument("--only", default="", help="measure only the dashboard variants whose name contains this")
    parser.add_argument("--tree", type=Path, action="append", default=[],
                        help="a checkout whose dashboard to measure, alternated with the other --tree (repeatable)")
    parser.add_argument("--rounds", type=int, default=1, help="with --tree: how many times each tree is measured")
    args = parser.parse_args()
    trees = [tree.resolve() for tree in args.tree] or [None]
    for tree in trees:
        if tree is not None and not (tree / "dashboard" / "server.py").is_file():
            parser.error(f"--tree {tree}: not a checkout of the dashboard")
    results = {}
    with tempfile.TemporaryDirectory(prefix="footprint-") as tmp:
        tmp = Path(tmp)
        (tmp / "agent").mkdir()
        agent = sim_agent(tmp / "agent")
        try:
            results["sim agent, idle (no client)"] = sample(agent.pid, args.settle, args.samples)
            variants = {"dashboard, all bundled packages, one viewer": {},
                        "dashboard without autolab, one viewer": {"DASHBOARD_DISABLED_PACKAGES": '["autolab"]'},
                        "dashboard without autolab and diagnostics, one viewer":
                            {"DASHBOARD_DISABLED_PACKAGES": '["autolab", "diagnostics"]'}}
            if args.robot_install:
                robot = {"PYTHONPATH": str(ROOT / "bench" / "footprint_site"), "FOOTPRINT_UNINSTALLED": EXTRAS_ONLY}
                variants.update({f"{name}, robot install (no {EXTRAS_ONLY})": {**env, **robot}
                                 for name, env in list(variants.items())})
            variants = {name: env for name, env in variants.items() if args.only in name}
            k = 0
            for name, env in variants.items():
                for round_ in range(args.rounds if args.tree else 1):
                    for tree in trees:
                        label = name if tree is None else f"{name} [{tree}, round {round_ + 1}]"
                        results[label] = dashboard_with_viewer(tmp / f"dash{k}", tmp / "agent", args.settle,
                                                               args.samples, in_tree(env, tree))
                        k += 1
            results["sim agent, dashboard linked"] = sample(agent.pid, 0, args.samples)
        finally:
            agent.stop()
        if not args.no_ros:
            if os.geteuid() != 0:
                results["ros agent"] = {"skipped": "needs root for scripts/netns-run"}
            else:
                results["ros agent, one link client"] = ros_agent(tmp, args.settle, args.samples)
    print(json.dumps(results, indent=2))
    print("\nMedians in MiB. PSS summed is each process's memory (for the dashboard: gunicorn's master\n"
          "and worker) counted once; RSS summed counts twice what the worker shares with the master;\n"
          "USS summed is what only they map. Targets (issue 18): dashboard PSS <= 80, ROS agent <= 60.\n")
    print("| process | PSS (the process's memory) | RSS summed | RSS per process | PSS per process | "
          "USS summed | heavy libraries loaded |\n|---|---|---|---|---|---|---|")
    for name, r in results.items():
        if "rss_mib" in r:
            rss = " + ".join(str(v) for v in r["rss_per_process_mib"])
            pss = " + ".join(str(v) for v in r["pss_per_process_mib"])
            print(f"| {name} | {r['pss_mib']} | {r['rss_mib']} (max {r['rss_max_mib']}) | {rss} | {pss} | "
                  f"{r['uss_mib']} | {', '.join(r['loaded']) or '-'} |")
    return 0


if __name__ == "__main__":
    sys.exit(main())
