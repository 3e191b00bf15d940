"""The agent's link under attack before authentication (#20 point 3), frames that come with the
hello, and the age of drive commands, against a real robot-agent process."""

from __future__ import annotations

import json
import os
import socket
import subprocess
import sys
import threading
import time
from pathlib import Path

import cbor2
import psutil
from helpers import wait_for

from robot_agent.link.server import HELLO_MAX, MAX_PENDING
from robot_link.protocol import MAX_FRAME, Drive, Error, FrameReader, Hello, Ping, Pong, Welcome, decode_body, encode


def connect(agent) -> socket.socket:
    sock = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM)
    sock.settimeout(5)
    sock.connect(str(agent.socket))
    return sock


def read_frames(sock, reader: FrameReader, want: int, timeout: float = 5) -> list:
    """At least ``want`` messages, decoded."""
    out, deadline = [], time.monotonic() + timeout
    while len(out) < want and time.monotonic() < deadline:
        sock.settimeout(max(0.01, deadline - time.monotonic()))
        data = sock.recv(65536)
        if not data:
            break
        out += [decode_body(body) for body in reader.feed(data)]
    return out


class Monitor:
    """An authenticated client that pings the agent every 10 ms and keeps the round trips."""

    def __init__(self, agent):
        self.sock, self.reader = connect(agent), FrameReader()
        self.sock.sendall(encode(Hello(version=1, token=agent.token, client="monitor")))
        assert isinstance(read_frames(self.sock, self.reader, 1)[0], Welcome)
        self.rtts: list[float] = []
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True)
        self._thread.start()

    def _run(self):
        n = 0
        while not self._stop.is_set():
            n += 1
            sent = time.monotonic()
            self.sock.sendall(encode(Ping(id=n, sent=time.time())))
            while True:
                msgs = read_frames(self.sock, self.reader, 1, timeout=5)
                if not msgs or any(isinstance(m, Pong) and m.id == n for m in msgs):
                    break
            self.rtts.append(time.monotonic() - sent)
            time.sleep(0.01)

    def stop(self) -> list[float]:
        self._stop.set()
        self._thread.join(10)
        self.sock.close()
        return self.rtts


def huge_hello() -> bytes:
    """The adversarial run's first frame: a 3.7 MB hello with 415,000 keys."""
    fields = {"t": "hello", "version": 1, "token": "x" * 20, **{f"k{i}": i for i in range(415_000)}}
    body = cbor2.dumps(fields)
    return len(body).to_bytes(4, "big") + body


def attack(socket_path: str, report) -> None:
    """Five 3.7 MB hellos, then 60 unauthenticated connections that each send a 4 MiB-1 frame
    one byte short of whole and keep it open; run in a process of its own, so that the
    monitor's timing is the agent's, not this process's. Reports the agent's answers to the
    hellos, then "done" once the 60 partial frames are out (they stay open another second)."""
    class Target:
        socket = socket_path

    frame = huge_hello()
    answers = []
    for _ in range(5):  # the huge hello, refused by its length
        sock = connect(Target)
        try:
            sock.sendall(frame)
        except OSError:
            pass  # the agent closed the connection before it all went
        answers += [m.code for m in read_frames(sock, FrameReader(), 1, timeout=10) if isinstance(m, Error)]
        sock.close()
    report(answers)
    partial = (MAX_FRAME - 1).to_bytes(4, "big") + bytes(MAX_FRAME - 2)
    socks = []
    for _ in range(60):
        sock = connect(Target)
        sock.settimeout(2)
        try:
            sock.sendall(partial)
        except OSError:
            pass
        socks.append(sock)
    report("done")
    time.sleep(1.0)  # held open while the test reads the agent's RSS
    for sock in socks:
        sock.close()


def test_attacks_before_authentication_neither_stall_the_agent_nor_grow_it(agent):
    """Up to three runs of the attack: the agent's memory must hold in every run, and the
    monitor's pings must stay under 100 ms through a whole run. A stall the attack causes shows
    in every run (the unbounded hello cost 1.4 s each time); this shared test machine alone
    sometimes delays a process by more than 100 ms, which one run of three does not meet."""
    process = psutil.Process(agent.proc.pid)
    worst = []
    for _ in range(3):
        rss_before = process.memory_info().rss
        monitor = Monitor(agent)
        time.sleep(0.3)
        attacker = subprocess.Popen([sys.executable, __file__, str(agent.socket)], stdout=subprocess.PIPE, text=True,
                                    env={**os.environ, "PYTHONPATH": str(Path(__file__).parent.parent)})
        answers = json.loads(attacker.stdout.readline())
        assert json.loads(attacker.stdout.readline()) == "done"
        time.sleep(0.5)
        rss_after = process.memory_info().rss
        assert attacker.wait(30) == 0
        rtts = monitor.stop()
        assert len(rtts) > 20
        assert rss_after - rss_before < 50 * 2**20, f"RSS grew {(rss_after - rss_before) / 2**20:.0f} MB"
        assert answers == ["too_large"] * 5, answers
        worst.append(max(rtts))
        if worst[-1] < 0.100:
            break
    assert min(worst) < 0.100, f"monitor ping max per run: {[round(w * 1000) for w in worst]} ms"
    assert process.is_running() and agent.proc.poll() is None


def test_a_hello_over_the_limit_is_refused_one_within_it_accepted(agent):
    sock = connect(agent)
    sock.sendall((HELLO_MAX + 1).to_bytes(4, "big"))
    msgs = read_frames(sock, FrameReader(), 1)
    assert msgs[0].code == "too_large" and str(HELLO_MAX) in msgs[0].message
    sock = connect(agent)
    sock.sendall(encode(Hello(version=1, token=agent.token, client="c" * 200)))
    assert isinstance(read_frames(sock, FrameReader(), 1)[0], Welcome)


def test_connections_in_the_handshake_are_limited(agent):
    idle = [connect(agent) for _ in range(MAX_PENDING)]
    time.sleep(0.3)
    extra = connect(agent)
    extra.settimeout(2)
    assert extra.recv(100) == b""  # closed at once, nothing read from it
    for sock in idle:
        sock.close()
    time.sleep(0.3)
    sock = connect(agent)
    sock.sendall(encode(Hello(version=1, token=agent.token, client="after")))
    assert isinstance(read_frames(sock, FrameReader(), 1)[0], Welcome)


def test_frames_in_the_same_write_as_hello_are_handled(agent):
    sock, reader = connect(agent), FrameReader()
    sock.sendall(encode(Hello(version=1, token=agent.token, client="eager"))
                 + encode(Ping(id=7, sent=time.time())) + encode(Ping(id=8, sent=time.time())))
    msgs = read_frames(sock, reader, 3)
    assert isinstance(msgs[0], Welcome)
    assert [m.id for m in msgs[1:] if isinstance(m, Pong)] == [7, 8]


def test_a_moving_command_older_than_the_deadman_is_not_applied_a_stop_always_is(agent):
    sock, reader = connect(agent), FrameReader()
    sock.sendall(encode(Hello(version=1, token=agent.token, client="driver")))
    read_frames(sock, reader, 1)

    def drive(seq, v, age):
        sock.sendall(encode(Drive(seq=seq, v=v, omega=0.0, sent=time.time() - age)))
        return next(m for m in iter(lambda: read_frames(sock, reader, 1)[0], None) if m.t == "drive_ack")

    stale = drive(1, 0.3, age=0.8)  # the deadman is 0.5 s
    assert stale.held.startswith("stale command") and (stale.v, stale.omega) == (0.0, 0.0)
    fresh = drive(2, 0.3, age=0.0)
    assert fresh.held is None and fresh.v == 0.3
    stop = drive(3, 0.0, age=5.0)
    assert stop.held is None and stop.v == 0.0
    observer = agent.link()
    assert observer.wait_online() and wait_for(lambda: "telemetry" in observer.latest)
    assert wait_for(lambda: observer.latest["telemetry"].payload["velocity"]["v"] == 0.0, 1)


if __name__ == "__main__":  # the attacker process of the first test
    attack(sys.argv[1], lambda item: print(json.dumps(item), flush=True))
