"""MJPEG fan-out: one writer per camera serves every plain MJPEG viewer of it.

Each new frame becomes one multipart part (built once, original JPEG bytes), sent with one
non-blocking ``send`` to each viewer that has received everything sent before (SIOCOUTQ is 0):
a slow viewer gets the newest frame when it is ready, never a queue, and never delays the
others. Viewers hand over their socket (the server's ``gunicorn.socket`` or ``werkzeug.socket``,
``dashboard.api.client_socket``); their request thread only waits, and re-checks the viewer's
credentials.

With a few viewers the robot link's thread sends a new frame itself, as it arrives: a thread
hand-off per frame costs more than the sends. The camera's writer thread does the rest (many
viewers, the rest of partial sends, viewers still receiving the previous part, rate caps)."""

from __future__ import annotations

import os
import selectors
import socket
import threading
import time
from dataclasses import dataclass, field

from .outq import unpack_outq
from .pacing import INLINE_MAX, FramePacer, send_from_stream_thread

ACK_POLL_S = 0.004  # how often viewers with bytes in flight are looked at again
# A viewer is ready for the newest frame once at most this much of the previous part is still
# unacknowledged: waiting for the very last ACK (delayed up to 40 ms by the peer) only ages it.
READY_OUTQ = 2048
IDLE_S = 0.5
INLINE_VIEWERS = INLINE_MAX


@dataclass(eq=False)
class Viewer:
    sock: socket.socket
    min_interval: float = 0.0
    done: threading.Event = field(default_factory=threading.Event)  # asked to stop
    released: threading.Event = field(default_factory=threading.Event)  # the writer let go of the socket
    pending: memoryview | None = None  # the rest of a part the socket did not take at once
    sent_seq: int = -1
    sent_at: float = 0.0
    frames: int = 0

    def close(self) -> None:
        self.done.set()

    def stop(self, fanout: "Fanout", timeout: float = 5.0) -> None:
        """From the request thread: end this viewer and wait until the writer released it."""
        self.done.set()
        fanout._wake()
        self.released.wait(timeout)


def part_bytes(boundary: str, jpeg: bytes, stamp: float) -> bytes:
    return b"".join(((f"--{boundary}\r\nContent-Type: image/jpeg\r\nContent-Length: {len(jpeg)}\r\n"
                      f"X-Capture-Time: {stamp:.6f}\r\n\r\n").encode(), jpeg, b"\r\n"))


class Fanout:
    def __init__(self, link, stream: str, boundary: str):
        self.link, self.stream, self.boundary = link, stream, boundary
        self.viewers: set[Viewer] = set()
        self._lock = threading.Lock()
        self._wake_r, self._wake_w = os.pipe()
        os.set_blocking(self._wake_r, False)
        os.set_blocking(self._wake_w, False)
        self._selector = selectors.DefaultSelector()
        self._selector.register(self._wake_r, selectors.EVENT_READ)
        self._part: tuple[int, bytes] | None = None  # (seq, part) of the newest frame
        self._pacer = FramePacer()
        self._round = threading.Lock()
        link.subscribe(stream, self._on_frame)
        threading.Thread(target=self._run, name=f"mjpeg-{link.name}-{stream}", daemon=True).start()

    # -- called from other threads -------------------------------------------------------------
    def add(self, viewer: Viewer) -> None:
        viewer.sock.setblocking(False)
        with self._lock:
            self.viewers.add(viewer)
        self._wake()

    def _on_frame(self, _data) -> None:
        self._pacer.arrived(time.monotonic())
        if not self.viewers:  # nobody watching: nothing to do (the part is built when someone is)
            return
        if len(self.viewers) > INLINE_VIEWERS or send_from_stream_thread(self._round, self._send_newest):
            self._wake()

    def _wake(self) -> None:
        try:
            os.write(self._wake_w, b"\0")
        except BlockingIOError:
            pass  # already awake

    # -- the writer thread -----------------------------------------------------------------------
    def _newest_part(self) -> tuple[int, bytes] | None:
        frame = self.link.latest.get(self.stream)
        if frame is None:
            return None
        if self._part is None or self._part[0] != frame.seq:
            self._part = (frame.seq, part_bytes(self.boundary, frame.payload, frame.stamp))
        return self._part

    def _drop(self, viewer: Viewer) -> None:
        with self._lock:
            self.viewers.discard(viewer)
        try:
            self._selector.unregister(viewer.sock)
        except (KeyError, ValueError, OSError):
            pass
        viewer.close()
        viewer.released.set()  # only now may the request thread close the socket (no fd reuse races)

    def _send(self, viewer: Viewer, data) -> None:
        try:
            n = viewer.sock.send(data)
        except BlockingIOError:
            n = 0
        except OSError:
            self._drop(viewer)
            return
        rest = memoryview(data)[n:]
        viewer.pending = rest if len(rest) else None
        if viewer.pending is not None:
            self._watch(viewer, selectors.EVENT_READ | selectors.EVENT_WRITE)

    def _watch(self, viewer: Viewer, events: int) -> None:
        try:
            self._selector.modify(viewer.sock, events, viewer)
        except KeyError:
            self._selector.register(viewer.sock, events, viewer)

    def _run(self) -> None:
        while True:
            with self._round:
                timeout = self._tidy()
            events = self._selector.select(timeout)
            with self._round:
                self._handle(events)
                self._send_newest()

    def _tidy(self) -> float:
        """Drop stopped viewers, watch new ones; how long the writer may sleep."""
        with self._lock:
            viewers = list(self.viewers)
        for v in viewers:
            if v.done.is_set():
                self._drop(v)
            elif v.sock not in self._selector.get_map():
                self._watch(v, selectors.EVENT_READ)  # a closed viewer reads as EOF
        newest = self._newest_part() if viewers else None
        # someone still needs the newest frame (bytes in flight, a rate cap): look again soon;
        # otherwise sleep until a new frame or a new viewer wakes us
        waiting = newest is not None and any(v.sent_seq != newest[0] for v in viewers if not v.done.is_set())
        return ACK_POLL_S if waiting else IDLE_S

    def _handle(self, events) -> None:
        for key, mask in events:
            if key.fileobj == self._wake_r:
                try:
                    os.read(self._wake_r, 4096)
                except BlockingIOError:
                    pass
                continue
            viewer = key.data
            if viewer not in self.viewers:
                continue  # dropped since the select
            if mask & selectors.EVENT_READ:
                try:
                    if not viewer.sock.recv(4096):
                        self._drop(viewer)
                        continue
                except BlockingIOError:
                    pass
                except OSError:
                    self._drop(viewer)
                    continue
            if mask & selectors.EVENT_WRITE and viewer.pending is not None:
                self._send(viewer, viewer.pending)
                if viewer.pending is None:
                    self._watch(viewer, selectors.EVENT_READ)

    def _send_newest(self) -> bool:
        """Send the newest part to every viewer ready for it; True if one is still owed it."""
        newest = self._newest_part() if self.viewers else None
        if newest is None:
            return False
        seq, part = newest
        now = time.monotonic()
        with self._lock:
            viewers = list(self.viewers)
        owed = False
        for v in viewers:
            if v.sent_seq == seq or v.done.is_set():
                continue
            if v.pending is not None or (v.min_interval and now - v.sent_at < v.min_interval):
                owed = True
                continue
            try:
                if unpack_outq(v.sock) > READY_OUTQ:
                    owed = True
                    continue  # the previous part is not delivered yet: wait, then send the newest
            except OSError:
                self._drop(v)
                continue
            if self._pacer.wait_for_next(now, first=v.sent_seq == -1):
                continue
            v.sent_seq, v.sent_at = seq, now
            v.frames += 1
            self._send(v, part)
            if v.pending is not None:
                owed = True
        return owed


_fanouts: dict[tuple[int, str], Fanout] = {}
_fanouts_lock = threading.Lock()


def for_camera(link, stream: str, boundary: str) -> Fanout:
    key = (id(link), stream)
    with _fanouts_lock:
        if key not in _fanouts:
            _fanouts[key] = Fanout(link, stream, boundary)
        return _fanouts[key]
