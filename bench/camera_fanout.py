#!/usr/bin/env python3
"""Camera fan-out: frame age at the client (capture stamp -> fully received; p50/p99 pooled over
viewers), frames per viewer and server CPU per delivered frame, for N concurrent viewers over
MJPEG and over Socket.IO, and in the same run the foxglove-sdk WebSocket server serving the
same frames. Plus two slow-viewer cases beside 10 normal viewers. Loopback only, bounded in
count and time. Needs: pip install -e '.[bench]'.

    scripts/netns-run .venv/bin/python bench/camera_fanout.py --viewers 1,10,50,200 --seconds 6 --slow --repeat 3

(--slow shapes loopback with tc, so it runs in a private network namespace.) --server werkzeug
serves the dashboard on the development server (`dashboard serve --dev`) instead of gunicorn,
the default, for the two side by side; the server's CPU counts the gunicorn worker too.
"""

from __future__ import annotations

import argparse
import asyncio
import json
import os
import platform
import signal
import socket
import statistics
import struct
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import psutil

ROOT = Path(__file__).resolve().parent.parent
BIN = Path(sys.executable).parent
ROBOT = "benchbot"
PASSWORD = "bench password 123"
MAX_VIEWERS = 250
MAX_SECONDS = 30


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def pct(values, q):
    if not values:
        return None
    values = sorted(values)
    return values[min(len(values) - 1, int(round(q / 100 * (len(values) - 1))))]


class Stack:
    """robot-agent (sim camera, ~28 KB JPEGs at 30 fps) and dashboard serve, as make run does
    (``server``: "gunicorn", or "werkzeug" for ``--dev``)."""

    def __init__(self, work: Path, server: str = "gunicorn"):
        self.work = work
        self.port = free_port()
        sock = work / "agent.sock"
        self.agent = subprocess.Popen([str(BIN / "robot-agent"), "--robot", ROBOT, "--listen", f"unix:{sock}",
                                       "--token-file", str(work / "agent.token"), "--jpeg-quality", "95",
                                       "--log-level", "warning"], start_new_session=True,
                                      stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
        for _ in range(100):
            if sock.exists():
                break
            time.sleep(0.1)
        data = work / "dash"
        self.dashboard = subprocess.Popen([str(BIN / "dashboard"), "serve", "--data-dir", str(data), "--port",
                                           str(self.port), "--robot", f"unix:{sock}", "--robot-token-file",
                                           str(work / "agent.token"), "--log-level", "warning",
                                           *(["--dev"] if server == "werkzeug" else [])],
                                          start_new_session=True, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
        import requests

        for _ in range(200):
            try:
                if requests.get(f"http://127.0.0.1:{self.port}/healthz", timeout=1).ok:
                    break
            except requests.RequestException:  # not listening yet, or gunicorn's worker still starting
                time.sleep(0.1)
        run = lambda *a, **k: subprocess.run([str(BIN / "dashboard"), *a, "--data-dir", str(data)],  # noqa: E731
                                             capture_output=True, text=True, check=True, **k)
        run("users", "add", "viewer", "--role", "viewer", input=PASSWORD + "\n")
        self.token = run("tokens", "create", "--user", "viewer").stdout.strip().splitlines()[-1]
        for _ in range(100):  # wait for the robot and its camera
            r = requests.get(f"http://127.0.0.1:{self.port}/api/camera/cameras", timeout=2,
                             headers={"Authorization": f"Bearer {self.token}"}).json()
            if r and r[0]["state"] in ("live", "waiting"):
                break
            time.sleep(0.1)
        self.server_pid = self.dashboard.pid

    def stop(self):
        for proc in (self.dashboard, self.agent):
            try:
                os.killpg(proc.pid, signal.SIGTERM)
                proc.wait(timeout=10)
            except (ProcessLookupError, subprocess.TimeoutExpired):
                os.killpg(proc.pid, signal.SIGKILL)


# -- viewers ---------------------------------------------------------------------------------

class Viewer:
    def __init__(self):
        self.ages: list[float] = []
        self.frames = 0
        self.recording = False

    def got(self, capture_stamp: float):
        if self.recording:
            self.ages.append(time.time() - capture_stamp)
            self.frames += 1


async def mjpeg_viewer(viewer: Viewer, port: int, token: str, stop: asyncio.Event, local_port: int = 0):
    sock = socket.socket()
    sock.bind(("127.0.0.1", local_port))  # a given port: the weak-link case shapes what reaches it
    sock.setblocking(False)
    await asyncio.get_running_loop().sock_connect(sock, ("127.0.0.1", port))
    reader, writer = await asyncio.open_connection(sock=sock, limit=2**20)
    writer.write(f"GET /api/camera/{ROBOT}/front/mjpeg HTTP/1.1\r\nHost: 127.0.0.1\r\n"
                 f"Authorization: Bearer {token}\r\n\r\n".encode())
    await writer.drain()
    await reader.readuntil(b"\r\n\r\n")  # response headers
    try:
        while not stop.is_set():
            await reader.readuntil(b"--rdframe\r\n")
            head = await reader.readuntil(b"\r\n\r\n")
            fields = dict(l.split(": ", 1) for l in head.decode().strip().split("\r\n") if ": " in l)
            await reader.readexactly(int(fields["Content-Length"]))
            viewer.got(float(fields["X-Capture-Time"]))
    except (asyncio.IncompleteReadError, ConnectionError):
        pass
    finally:
        writer.close()


def require_private_netns() -> None:
    """Only a loopback interface here (the private network namespace of scripts/netns-run), or
    exit: the weak-link case changes the loopback interface."""
    if [name for _, name in socket.if_nameindex()] != ["lo"]:
        sys.exit("--slow shapes loopback with tc for its weak-link case: run under scripts/netns-run")


class WeakLink:
    """Loopback traffic to one local TCP port limited to ``rate`` (tc: an htb class and a u32
    filter; everything else bypasses the shaping), as a learner's weak Wi-Fi. Only inside a
    private network namespace: this changes the loopback interface."""

    def __init__(self, port: int, rate: str = "3mbit"):
        require_private_netns()
        self._tc("qdisc", "add", "dev", "lo", "root", "handle", "1:", "htb")  # unclassified: not shaped
        self._tc("class", "add", "dev", "lo", "parent", "1:", "classid", "1:1", "htb", "rate", rate, "ceil", rate)
        self._tc("filter", "add", "dev", "lo", "parent", "1:", "protocol", "ip", "prio", "1", "u32",
                 "match", "ip", "dport", str(port), "0xffff", "flowid", "1:1")

    @staticmethod
    def _tc(*args: str) -> None:
        subprocess.run(["tc", *args], check=True, capture_output=True)

    def close(self) -> None:
        self._tc("qdisc", "del", "dev", "lo", "root")


async def messages(ws, stop: asyncio.Event):
    """A WebSocket's messages until ``stop`` is set."""
    while not stop.is_set():
        try:
            yield await asyncio.wait_for(ws.recv(), 0.5)
        except asyncio.TimeoutError:
            continue


async def socketio_viewer(viewer: Viewer, port: int, token: str, stop: asyncio.Event, consume_s: float = 0.0):
    """A Socket.IO client as lean as the foxglove one (the `websockets` library, the protocol by
    hand: Engine.IO 4 / Socket.IO 5 text packets): it acknowledges each frame as the browser's
    camera view does, after ``consume_s`` of the viewer's own work."""
    import websockets

    async with websockets.connect(f"ws://127.0.0.1:{port}/socket.io/?EIO=4&transport=websocket",
                                  max_size=2**24) as ws:  # offers permessage-deflate, as browsers do
        assert (await ws.recv()).startswith("0{")  # engine.io open
        await ws.send("40/camera," + json.dumps({"token": token}))
        await ws.send('42/camera,1["watch",' + json.dumps({"camera": f"{ROBOT}/front"}) + "]")
        head = "451-/camera,"
        ack, stamp = None, None
        async for msg in messages(ws, stop):
            if isinstance(msg, str):
                if msg == "2":
                    await ws.send("3")  # engine.io ping -> pong
                elif msg.startswith(head):  # a frame event; its binary attachment comes next
                    body = msg[len(head):]
                    ack = int(body[:body.index("[")])
                    meta = json.loads(body[body.index("["):])[1]
                    stamp = meta["stamp"] - meta["clock_offset"]  # agent clock -> dashboard clock (same host)
                continue
            if ack is None:
                continue
            viewer.got(stamp)
            if consume_s:
                await asyncio.sleep(consume_s)  # the viewer's code is slow
            await ws.send(f"43/camera,{ack}[true]")
            ack = None


async def foxglove_viewer(viewer: Viewer, port: int, stop: asyncio.Event):
    import websockets

    async with websockets.connect(f"ws://127.0.0.1:{port}", subprotocols=["foxglove.sdk.v1"],
                                  max_size=2**24) as ws:
        subscribed = False
        async for msg in messages(ws, stop):
            if isinstance(msg, str):
                data = json.loads(msg)
                if data.get("op") == "advertise" and not subscribed:
                    chan = next(c for c in data["channels"] if c["topic"] == "/camera")
                    await ws.send(json.dumps({"op": "subscribe", "subscriptions": [{"id": 1, "channelId": chan["id"]}]}))
                    subscribed = True
            elif msg[0] == 0x01:  # message data: op, subscription id, log time (ns), payload
                _, _, log_time = struct.unpack_from("<BIQ", msg)
                viewer.got(log_time / 1e9)


class FoxglovePeer:
    """foxglove-sdk's WebSocket server, fed the same frames: a link client republishes each
    camera frame unchanged with its capture time as log time."""

    def __init__(self, stack: Stack):
        self.port = free_port()
        code = f"""
import sys, time, foxglove
sys.path.insert(0, {str(ROOT)!r})
from dashboard.robots.link import RobotLink
server = foxglove.start_server(host="127.0.0.1", port={self.port})
channel = foxglove.Channel("/camera", message_encoding="jpeg", schema=foxglove.Schema(name="jpeg", encoding="", data=b""))
link = RobotLink("unix:{stack.work / 'agent.sock'}", open({str(stack.work / 'agent.token')!r}).read().strip())
link.subscribe("camera/front", lambda d: channel.log(d.payload, log_time=int(d.stamp * 1e9)))
link.start()
print("ready", flush=True)
while True:
    time.sleep(1)
"""
        self.proc = subprocess.Popen([sys.executable, "-c", code], stdout=subprocess.PIPE, text=True,
                                     start_new_session=True)
        assert self.proc.stdout.readline().strip() == "ready"
        time.sleep(1.0)
        self.server_pid = self.proc.pid

    def stop(self):
        os.killpg(self.proc.pid, signal.SIGTERM)
        self.proc.wait(timeout=10)


def cpu_seconds(pid: int) -> float:
    """CPU time of the process and its children, to the nanosecond: the kernel's per-process CPU
    clock (Linux's clock_getcpuclockid(pid)), where psutil counts in 10 ms ticks: at 1 viewer,
    180 frames in 6 s, a tick is 55 µs per frame."""
    total = 0.0
    proc = psutil.Process(pid)
    for p in [proc, *proc.children(recursive=True)]:
        try:
            total += time.clock_gettime(((~p.pid) << 3) | 2)  # MAKE_PROCESS_CPUCLOCK(pid, CPUCLOCK_SCHED)
        except OSError:  # not Linux
            t = p.cpu_times()
            total += t.user + t.system
    return total


async def run_case(kind: str, n: int, seconds: float, stack: Stack, fox: FoxglovePeer | None,
                   slow: str | None = None) -> dict:
    stop = asyncio.Event()
    weak_link = None
    viewers = [Viewer() for _ in range(n)]
    slow_viewer = Viewer() if slow else None
    tasks = []
    for v in viewers:
        if kind == "mjpeg":
            tasks.append(asyncio.create_task(mjpeg_viewer(v, stack.port, stack.token, stop)))
        elif kind == "socketio":
            tasks.append(asyncio.create_task(socketio_viewer(v, stack.port, stack.token, stop)))
        else:
            tasks.append(asyncio.create_task(foxglove_viewer(v, fox.port, stop)))
    if slow == "socketio-10fps":
        tasks.append(asyncio.create_task(socketio_viewer(slow_viewer, stack.port, stack.token, stop, consume_s=0.1)))
    elif slow == "mjpeg-3mbit":
        port = free_port()
        weak_link = WeakLink(port, "3mbit")
        tasks.append(asyncio.create_task(mjpeg_viewer(slow_viewer, stack.port, stack.token, stop, local_port=port)))
    await asyncio.sleep(2.0)  # connect and warm up
    pid = fox.server_pid if kind == "foxglove" else stack.server_pid
    cpu0 = cpu_seconds(pid)
    for v in viewers + ([slow_viewer] if slow_viewer else []):
        v.recording = True
    await asyncio.sleep(seconds)
    for v in viewers + ([slow_viewer] if slow_viewer else []):
        v.recording = False
    cpu = cpu_seconds(pid) - cpu0
    stop.set()
    await asyncio.wait(tasks, timeout=10)
    for t in tasks:
        t.cancel()
    if weak_link:
        weak_link.close()
    ages = [a for v in viewers for a in v.ages]
    delivered = sum(v.frames for v in viewers) + (slow_viewer.frames if slow_viewer else 0)
    result = {
        "transport": kind, "viewers": n, "seconds": seconds,
        "connected_and_served": sum(1 for v in viewers if v.frames > 0),
        "age_p50_ms": round(pct(ages, 50) * 1000, 2) if ages else None,
        "age_p99_ms": round(pct(ages, 99) * 1000, 2) if ages else None,
        "fps_per_viewer_median": round(statistics.median(v.frames / seconds for v in viewers), 2),
        "server_cpu_us_per_frame": round(cpu / delivered * 1e6, 1) if delivered else None,
    }
    if slow_viewer:
        result["slow"] = slow
        result["slow_fps"] = round(slow_viewer.frames / seconds, 2)
        result["slow_age_max_ms"] = round(max(slow_viewer.ages) * 1000, 1) if slow_viewer.ages else None
        result["slow_age_p50_ms"] = round(pct(slow_viewer.ages, 50) * 1000, 1) if slow_viewer.ages else None
    return result


def _interrupt(signum, frame):
    raise KeyboardInterrupt  # so that finally blocks stop the servers


def main() -> int:
    signal.signal(signal.SIGTERM, _interrupt)
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--viewers", default="1,10,50,200")
    ap.add_argument("--seconds", type=float, default=8)
    ap.add_argument("--transports", default="mjpeg,socketio,foxglove")
    ap.add_argument("--slow", action="store_true", help="also run the two slow-viewer cases")
    ap.add_argument("--repeat", type=int, default=1, help="run the whole matrix this many times (median, spread)")
    ap.add_argument("--server", choices=["gunicorn", "werkzeug"], default="gunicorn",
                    help="the dashboard's server: gunicorn (dashboard serve) or werkzeug (dashboard serve --dev)")
    ap.add_argument("--out", type=Path, default=None, help="default bench/out/camera_fanout[-werkzeug].json")
    args = ap.parse_args()
    suffix = "" if args.server == "gunicorn" else f"-{args.server}"
    args.out = args.out or ROOT / "bench" / "out" / f"camera_fanout{suffix}.json"
    counts = [int(x) for x in args.viewers.split(",") if x]  # "": only the slow-viewer cases
    if args.slow:
        require_private_netns()  # now, not ten minutes in
    if max(counts, default=0) > MAX_VIEWERS or args.seconds > MAX_SECONDS or not 1 <= args.repeat <= 5:
        sys.exit(f"bounded: at most {MAX_VIEWERS} viewers, {MAX_SECONDS} s per case and 5 repeats")
    results = []
    with tempfile.TemporaryDirectory(prefix="fanout-") as tmp:
        stack, fox = None, None
        try:
            stack = Stack(Path(tmp), args.server)
            fox = FoxglovePeer(stack) if "foxglove" in args.transports else None
            kinds = args.transports.split(",")
            for run in range(args.repeat):  # whole matrices in turn: drift affects every transport alike
                order = kinds[run % len(kinds):] + kinds[:run % len(kinds)]  # and each goes first in turn
                for n in counts:
                    for kind in order:
                        r = {"run": run, "server": args.server if kind != "foxglove" else None,
                             **asyncio.run(run_case(kind, n, args.seconds, stack, fox))}
                        print(json.dumps(r), flush=True)
                        results.append(r)
                if args.slow:
                    for kind, slow in (("socketio", "socketio-10fps"), ("mjpeg", "mjpeg-3mbit")):
                        r = {"run": run, "server": args.server,
                             **asyncio.run(run_case(kind, 10, args.seconds, stack, fox, slow=slow))}
                        print(json.dumps(r), flush=True)
                        results.append(r)
        finally:
            if fox:
                fox.stop()
            if stack:
                stack.stop()
    args.out.parent.mkdir(parents=True, exist_ok=True)
    meta = {"date": time.strftime("%Y-%m-%d %H:%M UTC", time.gmtime()), "machine": platform.platform(),
            "cpus": os.cpu_count(), "python": platform.python_version(), "command": " ".join(sys.argv),
            "server": args.server}
    summary = summarize(results)
    for row in summary:
        print(json.dumps(row), flush=True)
    args.out.write_text(json.dumps({"meta": meta, "summary": summary, "results": results}, indent=2))
    return 0


def summarize(results: list[dict]) -> list[dict]:
    """Per case: the median of each measure over the runs, with its [min, max], and the ratios
    to foxglove-sdk's medians at the same viewer count."""
    cases: dict[tuple, list[dict]] = {}
    for r in results:
        cases.setdefault((r["transport"], r["viewers"], r.get("slow")), []).append(r)
    rows = []
    for (kind, n, slow), runs in cases.items():
        row = {"transport": kind, "server": runs[0].get("server"), "viewers": n, "slow": slow, "runs": len(runs),
               "served_min": min(r["connected_and_served"] for r in runs)}
        for key in ("age_p50_ms", "age_p99_ms", "fps_per_viewer_median", "server_cpu_us_per_frame",
                    "slow_fps", "slow_age_p50_ms", "slow_age_max_ms"):
            values = [r[key] for r in runs if r.get(key) is not None]
            if values:
                row[key] = round(statistics.median(values), 2)
                row[key + "_spread"] = [min(values), max(values)]
        rows.append(row)
    fox = {r["viewers"]: r for r in rows if r["transport"] == "foxglove" and not r["slow"]}
    for row in rows:
        peer = fox.get(row["viewers"])
        if peer and row["transport"] != "foxglove" and not row["slow"]:
            row["p99_vs_foxglove"] = round(row["age_p99_ms"] / peer["age_p99_ms"], 2)
            row["cpu_vs_foxglove"] = round(row["server_cpu_us_per_frame"] / peer["server_cpu_us_per_frame"], 2)
    return rows


if __name__ == "__main__":
    sys.exit(main())
