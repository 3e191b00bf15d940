"""A slow-loris style client (many connections, each sending its request head one byte a
second) against the production server: meanwhile a normal client still gets the login page and
a camera frame, even with more slow connections than the server has threads, because a
connection gets a thread only once its head has arrived whole (dashboard/gunicorn_worker.py;
plain gthread holds a thread per slow head, and with as many of them as threads nobody else is
served); a head still incomplete after HEAD_TIMEOUT_S is answered 408 and closed."""

from __future__ import annotations

import socket
import threading
import time

import requests
from helpers import wait_for
from serving_support import first_mjpeg_part, viewer_token

from dashboard.gunicorn_worker import HEAD_TIMEOUT_S

THREADS = 48  # the server's request threads, well below the slow connections (it keeps 2x as many connections)
SLOW_CONNECTIONS = 80
ATTACK_S = HEAD_TIMEOUT_S - 3.0  # within the head timeout: the slow connections stay open meanwhile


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
        self.answers = [b""] * n  # what the server sent on each
        self.refused = 0  # sends that failed: the server closed the connection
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


    def timed_out(self) -> int:
        """How many connections the server has answered with 408 so far."""
        for i, s in enumerate(self.socks):
            try:
                self.answers[i] += s.recv(200)
            except OSError:  # nothing yet (or reset: then no 408 comes)
                pass
        return sum(a.startswith(b"HTTP/1.1 408 ") for a in self.answers)


def test_a_slow_loris_does_not_stop_others_being_served(live_server, agent):
    server = live_server("--robot", agent.address, "--robot-token-file", str(agent.token_file),
                         "--threads", str(THREADS))
    token = viewer_token(server)
    first_mjpeg_part(server, token, timeout=15)  # the camera is up before the attack
    loris = SlowLoris(server.url, SLOW_CONNECTIONS)
    served, started = [], time.monotonic()
    try:
        time.sleep(2.0)  # every slow connection has sent its first bytes (with plain gthread: each holds a thread)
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
        assert loris.sent >= 4 and loris.refused == 0
        # past the head timeout every slow connection is answered 408 and closed
        assert wait_for(lambda: loris.timed_out() == SLOW_CONNECTIONS, timeout=HEAD_TIMEOUT_S + 15), \
            f"{loris.timed_out()} of {SLOW_CONNECTIONS} answered 408"
        # and their closing does not hold up the others (gthread's own close lingers up to 2 s each)
        t0 = time.monotonic()
        assert requests.get(server.url + "/login", timeout=10).status_code == 200
        assert time.monotonic() - t0 < 3.0
    finally:
        loris.close()
    print(f"{SLOW_CONNECTIONS} slow connections: login page / camera frame in "
          + ", ".join(f"{a * 1000:.0f}/{b * 1000:.0f} ms" for a, b in served))
    assert len(served) >= 5
    assert max(a for a, _ in served) < 3.0 and max(b for _, b in served) < 3.0, served  # generous: a loaded machine
    assert requests.get(server.url + "/healthz", timeout=5).status_code == 200
