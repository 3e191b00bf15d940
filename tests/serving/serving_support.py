"""What the serving tests share: a viewer's token, raw HTTP, and a hand-driven Socket.IO camera
watcher (the browser's camera view: it acknowledges each frame)."""

from __future__ import annotations

import json
import socket
import threading
import time

import websocket
from helpers import PASSWORD, cli, wait_for

ROBOT = "testbot"
CAMERA = f"{ROBOT}/front"


def viewer_token(server, name: str = "val", role: str = "viewer") -> str:
    assert cli("users", "add", name, "--role", role, data_dir=server.data_dir, input=PASSWORD + "\n").returncode == 0
    return cli("tokens", "create", "--user", name, data_dir=server.data_dir).stdout.strip().splitlines()[-1]


def raw_request(server, request: bytes, timeout: float = 10) -> bytes:
    """The server's answer to ``request`` (bytes as sent) on a connection of its own."""
    host, port = server.url[7:].split(":")
    with socket.create_connection((host, int(port)), timeout=timeout) as c:
        c.sendall(request)
        got = b""
        while b"\r\n\r\n" not in got:
            chunk = c.recv(65536)
            if not chunk:
                break
            got += chunk
        return got


def first_mjpeg_part(server, token: str, timeout: float = 10) -> bytes:
    """The first JPEG of the camera's MJPEG stream (served by the fan-out, on the raw socket)."""
    host, port = server.url[7:].split(":")
    with socket.create_connection((host, int(port)), timeout=timeout) as c:
        c.sendall(f"GET /api/camera/{ROBOT}/front/mjpeg HTTP/1.1\r\nHost: {host}\r\n"
                  f"Authorization: Bearer {token}\r\n\r\n".encode())
        got, deadline = b"", time.monotonic() + timeout
        while time.monotonic() < deadline:
            got += c.recv(65536)
            start = got.find(b"\xff\xd8")
            end = got.find(b"\xff\xd9", start)
            if start >= 0 and end >= 0:
                assert got.startswith(b"HTTP/1.1 200")
                return got[start:end + 2]
    raise AssertionError("no MJPEG frame")


class Watcher:
    """A Socket.IO 5 client of /camera over a WebSocket from the start, acknowledging frames."""

    HEAD = "451-/camera,"

    def __init__(self, server, token: str):
        self.frames: list[dict] = []
        self.replies: list[str] = []
        url = server.url.replace("http://", "ws://") + "/socket.io/?EIO=4&transport=websocket"
        # offered as a browser does: the direct writes' WebSocket class declines it
        self.ws = websocket.create_connection(url, timeout=10, header=["Sec-WebSocket-Extensions: permessage-deflate"])
        self.handshake_headers = {k.lower(): v for k, v in (self.ws.getheaders() or {}).items()}
        assert self.ws.recv().startswith("0{")  # engine.io open
        self.ws.send("40/camera," + json.dumps({"token": token}))
        assert self.ws.recv().startswith("40/camera,{")
        self.ws.send('42/camera,1["watch",' + json.dumps({"camera": CAMERA}) + "]")
        self._thread = threading.Thread(target=self._read, daemon=True)
        self._thread.start()
        assert wait_for(lambda: any(r.startswith("43/camera,1[") for r in self.replies), 10), self.replies

    def _read(self):
        ack_id, meta = None, None
        while True:
            try:
                msg = self.ws.recv()
                if msg == "2":
                    self.ws.send("3")
                elif isinstance(msg, str) and msg.startswith(self.HEAD):
                    body = msg[len(self.HEAD):]
                    ack_id, meta = int(body[:body.index("[")]), json.loads(body[body.index("["):])[1]
                elif isinstance(msg, str):
                    self.replies.append(msg)
                elif meta is not None:
                    self.frames.append({**meta, "data": bytes(msg)})
                    self.ws.send(f"43/camera,{ack_id}[true]")
                    ack_id, meta = None, None
            except (OSError, websocket.WebSocketException):  # closed by the test (close()) or the server
                return

    def close(self):
        self.ws.close()
        self._thread.join(5)
