"""Socket.IO camera frames through a real Werkzeug server, where one writer per camera writes
each frame, encoded once, straight to every watcher's WebSocket: original bytes, the newest
frame per watcher after its acknowledgement, watchers that never acknowledge or barely read
delay nobody, and a partly sent frame never interleaves with the connection's other messages."""

from __future__ import annotations

import json
import socket
import sys
import threading
import time

import pytest
import websocket
from helpers import wait_for
from werkzeug.serving import make_server

from dashboard.cms.loader import MODULE_ROOT

# a watcher thread that dies of an exception fails its test, not only warns (the reader must end
# quietly however its WebSocket is closed)
pytestmark = pytest.mark.filterwarnings("error::pytest.PytestUnhandledThreadExceptionWarning")

ROBOT = "testbot"
CAMERA = f"{ROBOT}/front"


@pytest.fixture(params=["sent-by-the-link-thread", "sent-by-the-writer-thread"])
def served(robot_app, request, monkeypatch):
    """robot_app behind a real threaded Werkzeug server on loopback; a few watchers get each
    frame from the link thread, many from the camera's writer thread: both ways are tested."""
    if request.param == "sent-by-the-writer-thread":
        monkeypatch.setattr(sys.modules[f"{MODULE_ROOT}.camera.socket_fanout"], "INLINE_WATCHERS", 0)
    server = make_server("127.0.0.1", 0, robot_app, threaded=True)
    thread = threading.Thread(target=server.serve_forever, daemon=True)
    thread.start()
    robot_app.url = f"http://127.0.0.1:{server.server_port}"
    yield robot_app
    server.shutdown()
    thread.join(5)


class Watcher:
    """A hand-driven Engine.IO 4 / Socket.IO 5 client, as the browser's camera view behaves: it
    records every frame and acknowledges it, unless told not to. (python-socketio's own sync
    client handles each message in a new thread, so there a frame's attachment can overtake its
    header: upstream issue #403.)"""

    HEAD = "451-/camera,"

    def __init__(self, app, ack: bool = True):
        self.frames: list[dict] = []
        self.replies: list[str] = []
        self.errors: list[str] = []
        self.ack = ack
        ws_url = app.url.replace("http://", "ws://") + "/socket.io/?EIO=4&transport=websocket"
        self.ws = websocket.create_connection(ws_url, timeout=10)
        assert self.ws.recv().startswith("0{")  # engine.io open
        self.ws.send("40/camera," + json.dumps({"token": app.tokens["viewer"]}))
        connected = self.ws.recv()
        assert connected.startswith("40/camera,{"), connected
        self.sid = json.loads(connected[len("40/camera,"):])["sid"]
        self.ws.send('42/camera,1["watch",' + json.dumps({"camera": CAMERA}) + "]")
        self._thread = threading.Thread(target=self._read, daemon=True)
        self._thread.start()
        watched = "43/camera,1["  # the reply to watch (id 1); frames may overtake it
        assert wait_for(lambda: any(r.startswith(watched) for r in self.replies), 10), self.replies
        reply = next(r for r in self.replies if r.startswith(watched))
        assert json.loads(reply[len(watched) - 1:])[0]["ok"], reply

    def _read(self):
        ack_id, meta = None, None
        while True:
            try:
                msg = self.ws.recv()
                if msg == "2":
                    self.ws.send("3")  # engine.io ping -> pong
                elif isinstance(msg, str) and msg.startswith(self.HEAD):  # a frame; its attachment comes next
                    if meta is not None:
                        self.errors.append("a frame event without its attachment")
                    body = msg[len(self.HEAD):]
                    ack_id, meta = int(body[:body.index("[")]), json.loads(body[body.index("["):])[1]
                elif isinstance(msg, str):
                    self.replies.append(msg)
                elif meta is None:
                    self.errors.append("an attachment without its frame event")
                else:
                    self.frames.append({**meta, "data": bytes(msg), "received": time.time()})
                    if self.ack:
                        self.ws.send(f"43/camera,{ack_id}[true]")
                    ack_id, meta = None, None
            except (OSError, websocket.WebSocketException):  # closed by the test (close()) or the server
                return

    def close(self):
        self.ws.close()
        self._thread.join(5)


class ClosedAtAck(Watcher):
    """A watcher whose WebSocket's socket is closed between a frame (once it watches) and that
    frame's acknowledgement: where a test's close() can land (a clean-clone run logged EBADF
    from that send)."""

    watching = closed_at_ack = False

    def __init__(self, app):
        super().__init__(app)
        self.watching = True

    @property
    def ack(self) -> bool:
        if self.watching and not self.closed_at_ack:
            self.closed_at_ack = True
            self.ws.sock.close()
        return True

    @ack.setter
    def ack(self, value: bool) -> None:
        pass


class SlowReader:
    """A hand-driven Engine.IO/Socket.IO client on a tiny receive buffer that reads slowly,
    so the server's writes of each 28 KB frame are only partly taken by the kernel."""

    def __init__(self, app):
        ws_url = app.url.replace("http://", "ws://") + "/socket.io/?EIO=4&transport=websocket"
        self.ws = websocket.create_connection(ws_url, timeout=10,
                                              sockopt=[(socket.SOL_SOCKET, socket.SO_RCVBUF, 4096)])
        opened = self.ws.recv()
        assert opened.startswith("0{")  # engine.io open
        self.eio_sid = json.loads(opened[1:])["sid"]
        self.ws.send("40/camera," + json.dumps({"token": app.tokens["viewer"]}))
        assert self.recv_text().startswith("40/camera,{")
        self.ws.send('42/camera,1["watch",' + json.dumps({"camera": CAMERA}) + "]")

    def recv_text(self) -> str:
        while True:
            msg = self.ws.recv()
            if isinstance(msg, str) and msg != "2":
                return msg
            if msg == "2":
                self.ws.send("3")  # engine.io ping -> pong

    def close(self):
        self.ws.close()


def fanout_watchers(app) -> int:
    """Watchers the camera's writer serves (the package is loaded afresh for each app)."""
    socket_fanout = sys.modules[f"{MODULE_ROOT}.camera.socket_fanout"]
    return sum(len(f.watchers) for f in socket_fanout._fanouts.values() if f.link is app.link)


def test_direct_frames_reach_every_watcher_and_silent_ones_delay_nobody(served):
    st = served.extensions["robot_dashboard"]
    silent = Watcher(served, ack=False)  # reads, never acknowledges
    watchers = [Watcher(served) for _ in range(3)]
    for w in [silent, *watchers]:
        assert st.direct.channel("/camera", w.sid) is not None  # served directly
    assert wait_for(lambda: fanout_watchers(served) == 4, 5)
    time.sleep(2.0)
    counts = [len(w.frames) for w in watchers]
    for w in watchers:
        assert len(w.frames) >= 45, counts  # about 30 fps each over 2 s
        seqs = [f["seq"] for f in w.frames]
        assert seqs == sorted(seqs) and len(set(seqs)) == len(seqs)  # newest only, never twice
        assert all(f["camera"] == CAMERA and isinstance(f["clock_offset"], float) for f in w.frames)
    by_seq = {}
    for w in watchers:
        for f in w.frames:
            assert f["data"][:2] == b"\xff\xd8" and f["data"][-2:] == b"\xff\xd9"  # the camera's own JPEG
            assert by_seq.setdefault(f["seq"], f["data"]) == f["data"]
    # the silent watcher got its first frame, then one more only when its acknowledgement timed out
    assert 1 <= len(silent.frames) <= 2, len(silent.frames)
    assert all(w.errors == [] for w in [silent, *watchers]), [w.errors for w in [silent, *watchers]]  # whole frames
    for w in [silent, *watchers]:
        w.close()
    assert wait_for(lambda: fanout_watchers(served) == 0, 5)  # disconnected watchers are dropped


def test_a_watcher_closed_while_it_acknowledges_ends_quietly(served):
    watcher = ClosedAtAck(served)
    assert wait_for(lambda: watcher.closed_at_ack, 10), "no frame came"
    watcher._thread.join(10)
    assert not watcher._thread.is_alive()  # and it did not die of the send (pytestmark)
    assert wait_for(lambda: fanout_watchers(served) == 0, 10)  # the server dropped it too


def test_a_partly_sent_frame_never_interleaves_with_other_messages(served):
    slow = SlowReader(served)
    fast = Watcher(served)
    # a weak link: the kernel takes only part of each 28 KB frame at once (8 KB of send buffer)
    sock = served.extensions["robot_dashboard"].direct._sockets[slow.eio_sid]
    sock.setsockopt(socket.SOL_SOCKET, socket.SO_SNDBUF, 4096)
    frames, acks, ack_id, replies = 0, 0, None, []
    deadline = time.monotonic() + 3.0
    while time.monotonic() < deadline:
        msg = slow.ws.recv()
        if msg == "2":
            slow.ws.send("3")
            continue
        if isinstance(msg, str):
            if msg.startswith("451-/camera,"):  # a frame event; its attachment comes next
                head = msg[len("451-/camera,"):]
                ack_id = int(head[:head.index("[")])
                meta = json.loads(head[head.index("["):])[1]
                assert meta["data"] == {"_placeholder": True, "num": 0}
                continue
            replies.append(msg)  # the reply to an event, sent by the connection's own writer
            continue
        assert ack_id is not None, "an attachment without its event"
        assert msg[:2] == b"\xff\xd8" and msg[-2:] == b"\xff\xd9"
        frames += 1
        slow.ws.send(f"43/camera,{ack_id}[true]")
        acks, ack_id = acks + 1, None
        time.sleep(0.03)  # the next frame is written while this reader is not reading: only partly
        # ask for a reply meanwhile: the connection's writer must finish the frame first
        slow.ws.send(f'42/camera,{100 + frames}["watch",' + json.dumps({"camera": CAMERA}) + "]")
        time.sleep(0.02)
    assert frames >= 10, frames  # about 15 fps: a frame per 50 ms pause plus the transfer
    assert any(r.startswith("43/camera,1") for r in replies)
    assert sum(r.startswith("43/camera,1") and '"ok":true' in r for r in replies) >= frames - 1
    assert len(fast.frames) >= 60, len(fast.frames)  # the other watcher kept its 30 fps
    assert fast.errors == []
    slow.close()
    fast.close()
