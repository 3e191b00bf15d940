#!/usr/bin/env python3
"""A slow-loris style attack (issue 18): CONNECTIONS connections that each send one more byte of
a request head every second, against `dashboard serve` (gunicorn, the default) or `--server
werkzeug` (`dashboard serve --dev`), linked to a sim robot. Before and during the attack a normal
user asks, twice a second, for the login page and for one camera frame (MJPEG, a viewer's API
token); per phase: how many of those were served, and their time to answer (p50, p99, max).
Loopback only, bounded in count (at most 2000 connections) and time (at most 60 s a phase).

    .venv/bin/python bench/slow_loris.py [--connections 200,600] [--seconds 15] [--server werkzeug]

gthread gives each slow connection a thread while it sends its head, so below the thread limit
(`--threads`, 512) the others are served; above it, new requests wait for a free thread: that is
what a reverse proxy in front is for (docs/deploy.md)."""

from __future__ import annotations

import argparse
import json
import platform
import socket
import sys
import threading
import time
from pathlib import Path

import requests

sys.path.insert(0, str(Path(__file__).resolve().parent))
from lab_page import LabDashboard  # noqa: E402  (the same start-up as the other benches)

HEAD = b"GET /login HTTP/1.1\r\nHost: 127.0.0.1\r\nX-Slow: " + b"a" * 4000


class SlowLoris:
    """``n`` connections, each sending one more byte of ``HEAD`` every second."""

    def __init__(self, url: str, n: int):
        host, port = url.removeprefix("http://").split(":")
        self.socks, self.failed_connects = [], 0
        for _ in range(n):
            try:
                s = socket.create_connection((host, int(port)), timeout=5)
            except OSError:
                self.failed_connects += 1
                continue
            s.setblocking(False)
            self.socks.append(s)
        self.closed_by_server = 0
        self.stop = threading.Event()
        self.thread = threading.Thread(target=self._run, daemon=True)
        self.thread.start()

    def _run(self):
        sent = 0
        while not self.stop.is_set() and sent < len(HEAD):
            for s in list(self.socks):
                try:
                    s.send(HEAD[sent:sent + 1])
                except OSError:
                    self.closed_by_server += 1
                    self.socks.remove(s)
            sent += 1
            self.stop.wait(1.0)

    def close(self):
        self.stop.set()
        self.thread.join(5)
        for s in self.socks:
            s.close()


def first_frame(url: str, token: str, timeout: float) -> bool:
    """One JPEG from the robot's MJPEG stream, then the stream closed."""
    with requests.get(url, headers={"Authorization": f"Bearer {token}"}, stream=True, timeout=timeout) as r:
        if r.status_code != 200:
            return False
        data = b""
        for chunk in r.iter_content(4096):
            data += chunk
            if b"\xff\xd9" in data[data.find(b"\xff\xd8"):]:
                return True
    return False


def pct(values: list[float], q: float) -> float | None:
    if not values:
        return None
    values = sorted(values)
    return round(values[min(len(values) - 1, int(round(q / 100 * (len(values) - 1))))], 1)


def user_phase(stack, mjpeg_url: str, seconds: float) -> dict:
    """A normal user's requests for ``seconds``: the login page and a camera frame, twice a second."""
    login, frame, failed = [], [], 0
    end = time.monotonic() + seconds
    while time.monotonic() < end:
        for kind, times in (("login", login), ("frame", frame)):
            t0 = time.monotonic()
            try:
                if kind == "login":
                    ok = requests.get(stack.url + "/login", timeout=10).status_code == 200
                else:
                    ok = first_frame(mjpeg_url, stack.tokens[-1], timeout=10)
            except requests.RequestException:
                ok = False
            if ok:
                times.append((time.monotonic() - t0) * 1000)
            else:
                failed += 1
        time.sleep(0.5)
    return {"asked": len(login) + len(frame) + failed, "failed": failed,
            **{f"{name}_ms": {"p50": pct(t, 50), "p99": pct(t, 99), "max": round(max(t), 1) if t else None}
               for name, t in (("login", login), ("frame", frame))}}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--connections", default="200,600", help="slow connections per attack, comma-separated")
    ap.add_argument("--seconds", type=float, default=15, help="each phase's length (at most 60)")
    ap.add_argument("--server", choices=["gunicorn", "werkzeug"], default="gunicorn",
                    help="the dashboard's server: gunicorn (dashboard serve) or werkzeug (dashboard serve --dev)")
    args = ap.parse_args()
    counts = [int(n) for n in args.connections.split(",")]
    if not (0 < args.seconds <= 60 and all(0 < n <= 2000 for n in counts)):
        raise SystemExit("out of bounds: 0 < seconds <= 60, 0 < connections <= 2000")
    out = {"date": time.strftime("%Y-%m-%d %H:%M UTC", time.gmtime()), "machine": platform.platform(),
           "server": args.server, "phases": []}
    with LabDashboard("slow-loris-", 30, lambda r: r["online"], "the robot online", names=["lorisbot"],
                      agent_args=["--robot", "lorisbot"],
                      accounts=[("benchop", "operator"), ("benchviewer", "viewer")], server=args.server) as stack:
        camera = stack.cameras()["lorisbot"]
        mjpeg_url = f"{stack.url}/api/camera/lorisbot/{camera}/mjpeg"
        first_frame(mjpeg_url, stack.tokens[-1], timeout=15)  # warm: the camera is up
        out["phases"].append({"slow_connections": 0, **user_phase(stack, mjpeg_url, args.seconds)})
        for n in counts:
            loris = SlowLoris(stack.url, n)
            try:
                time.sleep(2.0)  # every slow connection has sent its first bytes
                phase = user_phase(stack, mjpeg_url, args.seconds)
            finally:
                loris.close()
            out["phases"].append({"slow_connections": n, "connected": len(loris.socks) + loris.closed_by_server,
                                  "closed_by_server": loris.closed_by_server, **phase})
            time.sleep(2.0)  # the server frees the slow connections' threads
    print(json.dumps(out, indent=2))


if __name__ == "__main__":
    main()
