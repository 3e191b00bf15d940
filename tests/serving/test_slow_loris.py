"""A slow-loris style client (many connections, each sending its request head one byte a
second) against the production server's default settings: meanwhile a normal client still
gets the login page and a camera frame. gthread gives each such connection a thread while it
sends its head (it has no header timeout), so what protects the others is the thread limit
(``--threads``, 512 by default) staying above the slow connections; beyond, a reverse proxy
in front (docs/deploy.md)."""

from __future__ import annotations

import socket
import threading
import time

import requests
from serving_support import first_mjpeg_part, viewer_token

SLOW_CONNECTIONS = 200
ATTACK_S = 10.0


class SlowLoris:
    """``n`` connections that each send one more byte of a request head every second."""

    HEAD = b"GET /login HTTP/1.1\r\nHost: 127.0.0.1\r\nX-Slow: " + b"a" * 4000

    def __init__(self, url: str, n: int):
        host, port = url[7:].split(":")
        self.socks = []
        for _ in range(n):
            s = socket.create_connection((host, int(port)), timeout=5)
            s.setblocking(False)
            self.socks.append(s)
        self.sent = 0  # bytes per connection so far
        self.refused = 0  # connections the server closed
        self.stop = threading.Event()
        self.thread = threading.Thread(target=self._run, daemon=True)
        self.thread.start()

    def _run(self):
        while not self.stop.is_set() and self.sent < len(self.HEAD):
            byte = self.HEAD[self.sent:self.sent + 1]
            for s in self.socks:
                try:
                    s.send(byte)
                except OSError:
                    self.refused += 1
            self.sent += 1
            self.stop.wait(1.0)

    def close(self):
        self.stop.set()
        self.thread.join(5)
        for s in self.socks:
            s.close()


def test_a_slow_loris_does_not_stop_others_being_served(live_server, agent):
    server = live_server("--robot", agent.address, "--robot-token-file", str(agent.token_file))
    token = viewer_token(server)
    first_mjpeg_part(server, token, timeout=15)  # the camera is up before the attack
    loris = SlowLoris(server.url, SLOW_CONNECTIONS)
    served, started = [], time.monotonic()
    try:
        time.sleep(2.0)  # every slow connection has sent its first bytes: each holds a thread
        while time.monotonic() - started < ATTACK_S:
            t0 = time.monotonic()
            page = requests.get(server.url + "/login", timeout=10)
            login_s = time.monotonic() - t0
            t0 = time.monotonic()
            jpeg = first_mjpeg_part(server, token, timeout=10)
            frame_s = time.monotonic() - t0
            assert page.status_code == 200 and b"<form" in page.content
            assert jpeg[:2] == b"\xff\xd8"
            served.append((login_s, frame_s))
            time.sleep(0.5)
        # the attack went on the whole time (a byte a second; on a loaded machine its own pace
        # slips: 7 of 10 in one clean-clone run)
        assert loris.sent >= 5 and loris.refused == 0
    finally:
        loris.close()
    print(f"{SLOW_CONNECTIONS} slow connections: login page / camera frame in "
          + ", ".join(f"{a * 1000:.0f}/{b * 1000:.0f} ms" for a, b in served))
    assert len(served) >= 5
    assert max(a for a, _ in served) < 3.0 and max(b for _, b in served) < 3.0, served  # generous: a loaded machine
    assert requests.get(server.url + "/healthz", timeout=5).status_code == 200
