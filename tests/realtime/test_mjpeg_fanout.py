"""MJPEG through the real server, where one writer per camera serves every viewer: original
bytes, the newest frame per viewer, a stalled viewer that never delays the others, and a
stream that ends when the viewer's session does."""

from __future__ import annotations

import socket
import time
from concurrent.futures import ThreadPoolExecutor

import pytest
import requests
from helpers import PASSWORD, cli, csrf_from, wait_for

from packages.camera.mjpeg_fanout import INLINE_VIEWERS

ROBOT = "testbot"


def open_stream(url: str, path: str, headers: dict, rcvbuf: int | None = None) -> socket.socket:
    host, port = url[7:].split(":")
    sock = socket.socket()
    if rcvbuf:
        sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, rcvbuf)
    sock.connect((host, int(port)))
    head = "".join(f"{k}: {v}\r\n" for k, v in headers.items())
    sock.sendall(f"GET {path} HTTP/1.1\r\nHost: {host}:{port}\r\n{head}\r\n".encode())
    return sock


def read_parts(sock: socket.socket, seconds: float) -> tuple[bytes, list[tuple[float, bytes]]]:
    """The response head and the (X-Capture-Time, JPEG) parts received within ``seconds``."""
    sock.settimeout(0.5)
    buf, deadline = b"", time.monotonic() + seconds
    while time.monotonic() < deadline:
        try:
            chunk = sock.recv(65536)
        except socket.timeout:
            continue
        if not chunk:
            break
        buf += chunk
    head, _, body = buf.partition(b"\r\n\r\n")
    parts = []
    for raw in body.split(b"--rdframe\r\n")[1:]:
        headers, _, rest = raw.partition(b"\r\n\r\n")
        fields = dict(line.split(": ", 1) for line in headers.decode().split("\r\n") if ": " in line)
        length = int(fields.get("Content-Length", -1))
        if len(rest) >= length + 2:
            parts.append((float(fields["X-Capture-Time"]), rest[:length]))
    return head, parts


# up to INLINE_VIEWERS, the link thread sends each frame; beyond, the camera's writer thread
@pytest.mark.parametrize("n", [3, INLINE_VIEWERS + 2], ids=["sent-by-the-link-thread", "sent-by-the-writer-thread"])
def test_original_bytes_to_many_viewers_and_a_stalled_one_delays_nobody(live_server, agent, n):
    server = live_server("--robot", agent.address, "--robot-token-file", str(agent.token_file))
    assert cli("users", "add", "val", "--role", "viewer", data_dir=server.data_dir, input=PASSWORD + "\n").returncode == 0
    token = cli("tokens", "create", "--user", "val", data_dir=server.data_dir).stdout.strip().splitlines()[-1]
    auth = {"Authorization": f"Bearer {token}"}
    path = f"/api/camera/{ROBOT}/front/mjpeg"
    assert wait_for(lambda: requests.get(server.url + f"/api/camera/{ROBOT}/front/snapshot", headers=auth,
                                         timeout=5).status_code == 200, 15, 0.2)
    stalled = open_stream(server.url, path, auth, rcvbuf=4096)  # connects, then never reads
    viewers = [open_stream(server.url, path, auth) for _ in range(n)]
    with ThreadPoolExecutor(n) as pool:
        got = list(pool.map(lambda v: read_parts(v, 2.0), viewers))
    for head, parts in got:
        assert head.startswith(b"HTTP/1.1 200") and b"multipart/x-mixed-replace; boundary=rdframe" in head
        assert b"Cache-Control: no-store" in head
        assert len(parts) >= 45, len(parts)  # about 30 fps each, while one viewer reads nothing
        stamps = [s for s, _ in parts]
        assert stamps == sorted(stamps) and len(set(stamps)) == len(stamps)  # newest only, never twice
    # the bytes are the camera's own JPEG: the same stamp carries the same bytes for every viewer
    by_stamp = {}
    for _, parts in got:
        for stamp, jpeg in parts:
            assert jpeg[:2] == b"\xff\xd8" and jpeg[-2:] == b"\xff\xd9"
            assert by_stamp.setdefault(stamp, jpeg) == jpeg
    snapshot = requests.get(server.url + f"/api/camera/{ROBOT}/front/snapshot", headers=auth, timeout=5)
    assert snapshot.content[:2] == b"\xff\xd8"
    # the stalled viewer got at most what fits its buffers, and starts from the newest frame
    _, stalled_parts = read_parts(stalled, 1.0)
    fresh = time.time() - stalled_parts[-1][0]
    assert fresh < 1.0  # after a pause it catches up on the newest frame, not a backlog
    for s in [stalled, *viewers]:
        s.close()


def test_the_stream_ends_when_the_session_does(live_server, agent):
    server = live_server("--robot", agent.address, "--robot-token-file", str(agent.token_file))
    assert cli("users", "add", "val", "--role", "viewer", data_dir=server.data_dir, input=PASSWORD + "\n").returncode == 0
    s = requests.Session()
    page = s.get(server.url + "/login", timeout=5).text
    s.post(server.url + "/login", data={"username": "val", "password": PASSWORD, "csrf_token": csrf_from(page)}, timeout=5)
    cookie = "; ".join(f"{c.name}={c.value}" for c in s.cookies)
    stream = open_stream(server.url, f"/api/camera/{ROBOT}/front/mjpeg", {"Cookie": cookie})
    _, parts = read_parts(stream, 1.0)
    assert parts
    csrf = csrf_from(s.get(server.url + "/", timeout=5).text)
    s.post(server.url + "/logout", headers={"X-CSRFToken": csrf}, data={"csrf_token": csrf}, timeout=5)
    stream.settimeout(5)
    ended = time.monotonic()
    while True:  # the server closes the stream within its re-check interval (2 s)
        try:
            if not stream.recv(65536):
                break
        except (ConnectionResetError, socket.timeout):
            break
        assert time.monotonic() - ended < 4, "the stream outlived the session"
    assert time.monotonic() - ended < 4
    stream.close()
