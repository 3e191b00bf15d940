#!/usr/bin/env python3
"""A long run of the dashboard under a steady mix of use, to see whether its memory or CPU grows.

`robot-agent --lab 3 --fps 15` -> `dashboard serve` (the production server) linked to the three
robots, and for the whole run:
- three MJPEG viewers, one per camera, each reconnecting every `--churn` seconds;
- the Lab page's poll (`GET /api/autolab/lab`, 100 ms) and the Fleet page's (`GET /api/fleet/robots`, 1 s);
- a driver on Socket.IO (`/teleop`) that connects, takes control of one robot, drives it at
  20 Hz for half a churn period, releases and disconnects, again and again.

Every `--every` seconds it samples the RSS of the dashboard (gunicorn's master and worker,
summed) and of the agent, and their CPU over the interval. It prints JSON with every sample, the
RSS growth after the warm-up (a least-squares slope in MiB per hour, and last minus first), and
with `--plot FILE.svg` draws RSS and CPU over time.

With `--memtrace DIR` the dashboard's worker runs with bench/memtrace/sitecustomize.py
(tracemalloc, glibc's malloc totals and arenas, SQLite's allocations, sampled into DIR), and
the result adds that series and what tracemalloc saw grow after the warm-up (it slows the
worker: for finding what holds memory, not for the figures of record).

    .venv/bin/python bench/soak.py [--minutes 30] [--warmup-minutes 5] [--plot bench/soak.svg] [--memtrace DIR]
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import sys
import threading
import time
from pathlib import Path

import psutil
import requests

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT / "bench"))
from lab_page import LabDashboard, MjpegViewer  # noqa: E402  (the same start-up)
from sim_lab import NAMES  # noqa: E402

DRIVEN = NAMES[0]


def tree_rss_mib(proc: psutil.Process) -> float:
    return sum(p.memory_info().rss for p in [proc, *proc.children(recursive=True)]) / 2**20


def tree_cpu_s(proc: psutil.Process) -> float:
    return sum(t.user + t.system for t in (p.cpu_times() for p in [proc, *proc.children(recursive=True)]))


def slope_per_hour(points: list[tuple[float, float]]) -> float:
    """Least-squares slope of (seconds, MiB), in MiB per hour."""
    n = len(points)
    if n < 2:
        return 0.0
    mx = sum(t for t, _ in points) / n
    my = sum(v for _, v in points) / n
    var = sum((t - mx) ** 2 for t, _ in points)
    return 3600 * sum((t - mx) * (v - my) for t, v in points) / var if var else 0.0


class Load:
    """The steady use of the run; counts what it did and what failed (a failure is a finding)."""

    def __init__(self, url: str, token: str, cameras: dict, churn: float, stop: threading.Event):
        self.url, self.token, self.cameras, self.churn, self.stop = url, token, cameras, churn, stop
        self.headers = {"Authorization": f"Bearer {token}"}
        self.counts = {"mjpeg_frames": 0, "lab_polls": 0, "fleet_polls": 0, "drive_commands": 0, "drive_sessions": 0}
        self.errors: list[str] = []
        self._lock = threading.Lock()

    def count(self, key: str, n: int = 1) -> None:
        with self._lock:
            self.counts[key] += n

    def error(self, what: str, exc: Exception) -> None:
        with self._lock:
            if len(self.errors) < 50:
                self.errors.append(f"{time.strftime('%H:%M:%S')} {what}: {exc}")

    def start(self) -> None:
        for name in NAMES:
            threading.Thread(target=self.viewer, args=(name,), daemon=True).start()
        threading.Thread(target=self.poller, args=("/api/autolab/lab", 0.1, "lab_polls"), daemon=True).start()
        threading.Thread(target=self.poller, args=("/api/fleet/robots", 1.0, "fleet_polls"), daemon=True).start()
        threading.Thread(target=self.driver, daemon=True).start()

    def viewer(self, name: str) -> None:
        while not self.stop.is_set():
            inner = threading.Event()
            v = MjpegViewer(f"{self.url}/api/camera/{name}/{self.cameras[name]}/mjpeg", self.headers, inner)
            v.start()
            self.stop.wait(self.churn)
            inner.set()
            v.join(10)
            self.count("mjpeg_frames", v.frames)

    def poller(self, path: str, period: float, key: str) -> None:
        session = requests.Session()
        while not self.stop.is_set():
            t0 = time.time()
            try:
                session.get(self.url + path, headers=self.headers, timeout=10).raise_for_status()
                self.count(key)
            except requests.RequestException as exc:
                self.error(path, exc)
            self.stop.wait(max(0.0, t0 + period - time.time()))

    def driver(self) -> None:
        import socketio

        seq = 0
        while not self.stop.is_set():
            client = socketio.Client(reconnection=False)
            try:
                client.connect(self.url, namespaces=["/teleop"], transports=["websocket"], auth={"token": self.token})
                if not client.call("acquire", {"robot": DRIVEN}, namespace="/teleop", timeout=5).get("ok"):
                    raise RuntimeError("take control was refused")
                self.count("drive_sessions")
                until = time.time() + self.churn / 2
                while time.time() < until and not self.stop.is_set():
                    seq += 1
                    client.call("drive", {"robot": DRIVEN, "v": 0.1, "omega": 0.5, "seq": seq},
                                namespace="/teleop", timeout=5)
                    self.count("drive_commands")
                    time.sleep(0.05)
                client.call("stop", {"robot": DRIVEN}, namespace="/teleop", timeout=5)
                client.call("release", {"robot": DRIVEN}, namespace="/teleop", timeout=5)
            except Exception as exc:  # noqa: BLE001  (any failure of a session is recorded, the run goes on)
                self.error("drive session", exc)
            finally:
                try:
                    client.disconnect()
                except Exception:  # noqa: BLE001
                    pass
            self.stop.wait(self.churn / 2)


def memtrace_report(folder: Path, warmup_s: float, top: int = 25) -> dict:
    """The worker's own series (bench/memtrace) and the tracemalloc allocation sites that grew
    most from the first snapshot after the warm-up to the last one."""
    import tracemalloc

    series = [json.loads(line) for line in (folder / "worker.jsonl").read_text().splitlines() if line.strip()]
    snaps = sorted(folder.glob("snap-*.tracemalloc"))
    after = [p for p in snaps if int(p.stem.split("-")[1]) >= warmup_s] or snaps
    growth = []
    if len(after) >= 2:
        first, last = tracemalloc.Snapshot.load(str(after[0])), tracemalloc.Snapshot.load(str(after[-1]))
        ignore = [tracemalloc.Filter(False, tracemalloc.__file__), tracemalloc.Filter(False, "<frozen importlib._bootstrap*>")]
        first, last = first.filter_traces(ignore), last.filter_traces(ignore)
        for stat in last.compare_to(first, "traceback")[:top]:
            growth.append({"kib": round(stat.size_diff / 1024, 1), "count": stat.count_diff,
                           "where": [f"{f.filename.replace(str(ROOT) + '/', '')}:{f.lineno}" for f in stat.traceback][-8:]})
    keys = ("t_s", "rss_mib", "anon_mib", "threads", "malloc_in_use_mib", "malloc_free_in_heap_mib", "malloc_arenas",
            "sqlite_mib", "tracemalloc_traced_mib", "tracemalloc_own_mib")
    return {"series": [{k: s.get(k) for k in keys} for s in series],
            "snapshots_compared": [p.name for p in (after[0], after[-1])] if len(after) >= 2 else [],
            "tracemalloc_growth_after_warmup": growth}


def plot_svg(samples: list[dict], warmup_s: float, path: Path) -> None:
    """RSS (MiB) and CPU (% of a core) over minutes, the dashboard and the agent: a plain SVG."""
    w, h, pad = 760, 260, 48
    t_max = max(s["t_s"] for s in samples) or 1
    series = [("dashboard RSS (MiB)", "rss_dashboard_mib", "#1f6feb", 0), ("agent RSS (MiB)", "rss_agent_mib", "#2b8a3e", 0),
              ("dashboard CPU (%)", "cpu_dashboard_percent", "#e8590c", 1), ("agent CPU (%)", "cpu_agent_percent", "#9c36b5", 1)]
    parts = [f'<svg xmlns="http://www.w3.org/2000/svg" width="{w}" height="{2 * h}" font-family="sans-serif" font-size="12">']
    for panel, title in ((0, "RSS, MiB"), (1, "CPU, % of one core")):
        top = panel * h
        keys = [s for s in series if s[3] == panel]
        v_max = max(max(x[k[1]] for x in samples) for k in keys) * 1.15 or 1
        x = lambda t: pad + (w - 2 * pad) * t / t_max  # noqa: E731
        y = lambda v: top + h - pad + -(h - 2 * pad) * v / v_max  # noqa: E731
        parts.append(f'<text x="{pad}" y="{top + 20}" font-weight="bold">{title}</text>')
        parts.append(f'<line x1="{pad}" y1="{y(0)}" x2="{w - pad}" y2="{y(0)}" stroke="#888"/>')
        parts.append(f'<line x1="{pad}" y1="{y(0)}" x2="{pad}" y2="{y(v_max)}" stroke="#888"/>')
        for frac in (0.5, 1.0):
            parts.append(f'<text x="4" y="{y(v_max * frac / 1.15) + 4}">{v_max * frac / 1.15:.0f}</text>')
        for minute in range(0, int(t_max / 60) + 1, 5):
            parts.append(f'<text x="{x(minute * 60) - 6}" y="{y(0) + 16}">{minute}</text>')
        parts.append(f'<line x1="{x(warmup_s)}" y1="{y(0)}" x2="{x(warmup_s)}" y2="{y(v_max)}" stroke="#bbb" '
                     'stroke-dasharray="4 3"/>')
        for i, (label, key, colour, _) in enumerate(keys):
            points = " ".join(f"{x(s['t_s']):.1f},{y(s[key]):.1f}" for s in samples)
            parts.append(f'<polyline points="{points}" fill="none" stroke="{colour}" stroke-width="1.5"/>')
            parts.append(f'<text x="{w - pad - 170}" y="{top + 20 + 14 * i}" fill="{colour}">{label}</text>')
    parts.append(f'<text x="{w / 2 - 40}" y="{2 * h - 8}">minutes (dashed: end of warm-up)</text></svg>')
    path.write_text("\n".join(parts))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--minutes", type=float, default=30)
    ap.add_argument("--warmup-minutes", type=float, default=5)
    ap.add_argument("--every", type=float, default=10, help="seconds between samples")
    ap.add_argument("--churn", type=float, default=30, help="seconds between a viewer's reconnects")
    ap.add_argument("--plot", type=Path, help="write RSS and CPU over time as an SVG")
    ap.add_argument("--memtrace", type=Path, help="trace the worker's memory into this (new) folder")
    args = ap.parse_args()
    stop = threading.Event()
    if args.memtrace:  # inherited by the processes LabDashboard starts; only `dashboard serve` acts on it
        args.memtrace.mkdir(parents=True)
        os.environ["PYTHONPATH"] = os.pathsep.join(filter(None, [str(ROOT / "bench" / "memtrace"),
                                                                 os.environ.get("PYTHONPATH")]))
        os.environ["MEMTRACE_DIR"] = str(args.memtrace.resolve())
    with LabDashboard("soak-bench-", 15, lambda r: bool(r.get("camera")), "cameras") as stack:
        url, token, cameras = stack.url, stack.token, stack.cameras()
        agent, dashboard = stack.agent, stack.dashboard
        load = Load(url, token, cameras, args.churn, stop)
        load.start()
        procs = {"dashboard": psutil.Process(dashboard.pid), "agent": psutil.Process(agent.pid)}
        samples, t_start = [], time.time()
        cpu_before = {k: tree_cpu_s(p) for k, p in procs.items()}
        t_before = t_start
        while time.time() - t_start < args.minutes * 60:
            time.sleep(args.every)
            now = time.time()
            cpu_now = {k: tree_cpu_s(p) for k, p in procs.items()}
            samples.append({"t_s": round(now - t_start, 1),
                            **{f"rss_{k}_mib": round(tree_rss_mib(p), 1) for k, p in procs.items()},
                            **{f"cpu_{k}_percent": round(100 * (cpu_now[k] - cpu_before[k]) / (now - t_before), 1)
                               for k in procs}})
            cpu_before, t_before = cpu_now, now
            print(json.dumps(samples[-1]), file=sys.stderr, flush=True)
        stop.set()
        warm = [s for s in samples if s["t_s"] >= args.warmup_minutes * 60] or samples
        summary = {}
        for k in procs:
            rss = [(s["t_s"], s[f"rss_{k}_mib"]) for s in warm]
            cpu = sorted(s[f"cpu_{k}_percent"] for s in warm)
            summary[k] = {"rss_after_warmup_first_mib": rss[0][1], "rss_last_mib": rss[-1][1],
                          "rss_max_mib": max(v for _, v in rss), "rss_slope_mib_per_hour": round(slope_per_hour(rss), 2),
                          "cpu_percent_median": cpu[len(cpu) // 2], "cpu_percent_max": cpu[-1]}
        if args.plot:
            plot_svg(samples, args.warmup_minutes * 60, args.plot)
        print(json.dumps({
            "date": time.strftime("%Y-%m-%d %H:%M UTC", time.gmtime()), "machine": platform.platform(),
            "cores": psutil.cpu_count(), "load_avg_1m_at_end": round(os.getloadavg()[0], 2),
            "minutes": args.minutes, "warmup_minutes": args.warmup_minutes, "churn_s": args.churn,
            "malloc_arena_max": os.environ.get("MALLOC_ARENA_MAX"),
            "summary": summary, "load": load.counts, "errors": load.errors, "samples": samples,
            **({"memtrace": memtrace_report(args.memtrace, args.warmup_minutes * 60)} if args.memtrace else {})},
            indent=1))


if __name__ == "__main__":
    main()
