"""Socket.IO fan-out: one writer per camera sends ``frame`` events to every watcher connected
over a WebSocket.

Each frame is encoded once (``BinaryEvent``) and written with one non-blocking send to each
watcher that has acknowledged its previous frame: a watcher whose code is slow gets the newest
frame when it is ready, never a queue, and never delays the others. Watchers on long-polling,
or in another process, are served by the namespace's per-watcher loop instead.

With a few watchers the robot link's thread sends a new frame itself, as it arrives: a thread
hand-off per frame costs more than the sends. The camera's writer thread does the rest (many
watchers, partly sent frames, late acknowledgements, rate caps, credential re-checks)."""

from __future__ import annotations

import threading
import time
import weakref
from dataclasses import dataclass, field

from dashboard.api import BinaryEvent, Channel, still_valid

from .pacing import INLINE_MAX, FramePacer, send_from_stream_thread

POLL_S = 0.004  # how often watchers owed a frame (busy socket, rate cap) are looked at again
IDLE_S = 2.0  # the longest sleep (the app may be gone); otherwise until the next deadline
INLINE_WATCHERS = INLINE_MAX
ACK_TIMEOUT_S = 2.0  # a lost acknowledgement must not stall a watcher forever
RECHECK_S = 2.0  # each watcher's credentials are re-checked this often
VERDICT_S = 0.5  # a check's verdict serves the other watchers with the same credential this long


@dataclass(eq=False)
class Watcher:
    channel: Channel
    principal: object
    permission: str
    stop: threading.Event
    min_interval: float = 0.0
    ready: bool = True  # the previous frame was acknowledged
    ack_id: int | None = None  # of the frame in flight
    sent_seq: int = -1
    sent_at: float = 0.0
    checked_at: float = field(default_factory=time.monotonic)
    frames: int = 0


class SocketFanout:
    def __init__(self, app, link, stream: str, camera_id: str, namespace: str):
        self._app = weakref.ref(app)  # the thread ends with the app
        self.link, self.stream, self.camera_id, self.namespace = link, stream, camera_id, namespace
        self.watchers: set[Watcher] = set()
        self._lock = threading.Lock()
        self._wakeup = threading.Event()
        self._pacer = FramePacer()
        self._round = threading.Lock()  # one sending round at a time: the stream thread's or the writer's
        self._event: tuple[int, BinaryEvent] | None = None  # (seq, encoded) of the newest frame
        self._verdicts: dict[tuple, tuple[float, bool]] = {}  # credential -> (checked at, still valid)
        link.subscribe(stream, self._on_frame)
        threading.Thread(target=self._run, name=f"sio-{link.name}-{stream}", daemon=True).start()

    # -- called from other threads -------------------------------------------------------------
    def add(self, watcher: Watcher) -> None:
        with self._lock:
            self.watchers.add(watcher)
        self._wakeup.set()

    def _on_frame(self, _data) -> None:
        now = time.monotonic()
        self._pacer.arrived(now)
        if not self.watchers:  # nobody watching: nothing to encode
            return
        if len(self.watchers) > INLINE_WATCHERS or send_from_stream_thread(self._round, lambda: self._send_newest(now)):
            self._wakeup.set()

    def _acknowledged(self, watcher: Watcher) -> None:
        watcher.ready = True
        newest = self.link.latest.get(self.stream)
        if newest is not None and newest.seq != watcher.sent_seq:
            self._wakeup.set()  # a newer frame is waiting for this watcher (a slow one)

    # -- the writer thread -----------------------------------------------------------------------
    def _newest_event(self) -> tuple[int, BinaryEvent] | None:
        frame = self.link.latest.get(self.stream)
        if frame is None:
            return None
        if self._event is None or self._event[0] != frame.seq:
            meta = {"camera": self.camera_id, "seq": frame.seq, "stamp": frame.stamp,
                    "clock_offset": self.link.clock_offset()}
            self._event = (frame.seq, BinaryEvent(self.namespace, "frame", meta, frame.payload))
        return self._event

    def _still_allowed(self, app, watcher: Watcher, now: float) -> bool:
        if now - watcher.checked_at < RECHECK_S:
            return True
        watcher.checked_at = now
        p = watcher.principal  # watchers sharing a credential (a class, one token) share a check
        key = (p.kind, getattr(p, "session_id", None), getattr(p, "credential", None), watcher.permission)
        checked_at, verdict = self._verdicts.get(key, (0.0, False))
        if now - checked_at > VERDICT_S:
            if len(self._verdicts) > 1024:
                self._verdicts.clear()  # old credentials' verdicts
            with app.app_context():
                verdict = still_valid(p, watcher.permission)
            self._verdicts[key] = (now, verdict)
        return verdict

    def _run(self) -> None:
        owed, due = False, 0.0
        while True:
            # no wake-ups but for work: a frame the stream thread could not send, a new watcher, an
            # acknowledgement behind a newer frame, or the next credential re-check or ack timeout
            self._wakeup.wait(POLL_S if owed else min(max(due - time.monotonic(), POLL_S), IDLE_S))
            self._wakeup.clear()
            app = self._app()
            if app is None:
                return
            with self._round:
                now = time.monotonic()
                owed, due = self._tidy(app, now)
                owed = self._send_newest(now) or owed
            del app

    def _tidy(self, app, now: float) -> tuple[bool, float]:
        """End watchers that stopped, closed or lost the permission; send more of partly sent
        frames; give up on lost acknowledgements. True while a partly sent frame is going out;
        and when the next re-check or acknowledgement timeout falls due."""
        owed, due = False, now + IDLE_S
        with self._lock:
            watchers = list(self.watchers)
        for w in watchers:
            if w.stop.is_set() or w.channel.closed or not self._still_allowed(app, w, now):
                w.stop.set()  # logged out, revoked or expired: the stream ends
                with self._lock:
                    self.watchers.discard(w)
                continue
            if not w.channel.flush():
                owed = True  # the rest of the previous frame is still going out
                continue
            if not w.ready and now - w.sent_at > ACK_TIMEOUT_S:
                w.channel.forget(w.ack_id)
                w.ready = True
            due = min(due, w.checked_at + RECHECK_S)
            if not w.ready:
                due = min(due, w.sent_at + ACK_TIMEOUT_S)
        return owed, due

    def _send_newest(self, now: float) -> bool:
        """Send the newest frame to every watcher ready for it; True if one is still owed it
        (a busy socket, a rate cap): the writer thread looks again soon."""
        with self._lock:
            watchers = list(self.watchers)
        newest = self._newest_event() if watchers else None
        if newest is None:
            return False
        owed = False
        for w in watchers:
            if w.stop.is_set() or not w.ready or w.sent_seq == newest[0]:
                continue
            if (w.min_interval and now - w.sent_at < w.min_interval) or w.channel.busy():
                owed = True
                continue
            if self._pacer.wait_for_next(now, first=w.sent_seq == -1):
                continue  # the next frame wakes us
            previous = w.sent_seq
            w.ready, w.sent_seq, w.sent_at = False, newest[0], now  # before the send: the ack may come at once
            w.ack_id = w.channel.send(newest[1], lambda *_, w=w: self._acknowledged(w))
            if w.ack_id is not None:
                w.frames += 1
            else:
                w.ready, w.sent_seq, owed = True, previous, True
        return owed


_fanouts: dict[tuple[int, str, str], SocketFanout] = {}
_fanouts_lock = threading.Lock()


def for_camera(app, cam, namespace: str) -> SocketFanout:
    key = (id(cam.link), cam.stream, namespace)
    with _fanouts_lock:
        if key not in _fanouts:
            _fanouts[key] = SocketFanout(app, cam.link, cam.stream, cam.id, namespace)
        return _fanouts[key]
