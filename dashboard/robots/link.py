"""A robot link client: connects to one agent, keeps connecting with backoff, measures the
round trip, keeps the newest value of each subscribed stream, and answers calls.

Runs in two threads: the reader (the socket: drive acknowledgements, replies, events, pings)
and the stream thread, which runs stream callbacks with each stream's newest value, so work a
callback does (sending camera frames to viewers) never delays a drive acknowledgement.
Everything it exposes is safe to use from request handlers (see dashboard/robots/handle.py).
"""

from __future__ import annotations

import itertools
import logging
import random
import socket
import ssl
import statistics
import threading
import time
from collections import deque
from typing import Any, Callable

from robot_link.addresses import parse_connect
from robot_link.protocol import (VERSION, Call, ClearEStop, Data, Drive, DriveAck, EStop, Error, Event, FrameReader,
                                 Hello, Ping, Pong, ProtocolError, Reply, Subscribe, Unsubscribe, Welcome,
                                 decode_body, encode)

from .tls import CertificateRefused, Trust

log = logging.getLogger("dashboard.robots")
PING_PERIOD = 1.0
LATENCY_WINDOW = 5  # pings: the latency figure follows a change within about 5 s
RATE_WINDOW_S = 2.0  # stream rates are measured over this many seconds
RATE_SAMPLES = 256  # arrivals kept per stream (enough for 2 s at 120 Hz)
BACKOFF = (0.2, 0.5, 1, 2, 4, 8)
ON_DEMAND_IDLE_S = 10.0  # an on-demand stream is unsubscribed this long after its last read
EVERY_PENDING = 1000  # values kept for a stream subscribed with every=True while its callbacks are busy
# The reader receives into one buffer of this size, kept for the connection (two camera frames;
# a larger message takes several receives). A new bytes object per receive, as large, is a
# mapping of its own under the worker's fixed mmap threshold (dashboard/server.py): each
# camera frame cost an mmap, an mremap, a munmap and page faults.
RECV_BUFFER = 65536


class LinkError(Exception):
    pass


class RobotLink:
    def __init__(self, address: str, token: str, client_name: str = "dashboard",
                 tls: ssl.SSLContext | None = None, on_change: Callable[["RobotLink"], None] | None = None,
                 trust: Trust | None = None):
        """``trust`` (a pinned certificate and/or a CA) or a ready ``tls`` context: the link uses
        TLS; a ``tls:`` address needs one of them."""
        self.address, self.token, self.client_name, self.tls, self.trust = address, token, client_name, tls, trust
        self.kind, self.where, needs_tls = parse_connect(address)
        if needs_tls and tls is None and trust is None:
            raise ValueError(f"{address}: a tls: robot needs a pinned fingerprint or a CA to trust")
        self.on_change = on_change or (lambda link: None)
        self.attached = False  # True for a package's own agent (Robots.connect), not a configured robot
        self.description: dict[str, Any] = {}
        self.online = False
        self.last_error: str | None = None
        self.rtts: deque[float] = deque(maxlen=60)  # seconds
        self.offsets: deque[float] = deque(maxlen=60)  # agent clock - dashboard clock, seconds
        self._offset = 0.0  # their median, updated per pong (camera fan-outs read it per frame)
        self.latest: dict[str, Data] = {}
        self.received_at: dict[str, float] = {}  # stream -> when its newest value arrived (dashboard clock)
        self._arrivals: dict[str, deque[tuple[float, int]]] = {}  # stream -> recent (time, bytes), for rates
        self._new_data = threading.Condition()
        self.events: deque[Event] = deque(maxlen=100)
        # stream -> its callbacks; a stream is subscribed on the wire while it has a key here,
        # which stays while a callback, a plain subscribe(stream) or an on-demand reader needs it
        self._subs: dict[str, list[Callable[[Data], None]]] = {}
        self._plain: set[str] = set()  # streams subscribed without a callback (subscribe(stream))
        self._subs_lock = threading.RLock()  # Subscribe/Unsubscribe leave in the order decided
        self._for_callbacks: dict[str, list[Data]] = {}  # stream -> values its callbacks have not seen
        self._every: set[str] = set()  # streams whose callbacks get every value, not only the newest
        self._callbacks_due = threading.Condition()
        self._stream_thread: threading.Thread | None = None
        self._on_demand: dict[str, float] = {}  # stream -> when it was last read (monotonic)
        self._event_listeners: list[Callable[[Event], None]] = []
        self._acks: dict[int, DriveAck] = {}
        self._new_ack = threading.Condition()
        self._pending: dict[int, tuple[threading.Event, list]] = {}
        self._ids = itertools.count(1)
        self._sock: socket.socket | None = None
        self._leftover: list[bytes] = []
        self._send_lock = threading.Lock()
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None

    # -- public ---------------------------------------------------------------------------------
    @property
    def name(self) -> str:
        return self.description.get("name") or self.address

    def start(self) -> "RobotLink":
        self._thread = threading.Thread(target=self._run, name=f"robot-link {self.address}", daemon=True)
        self._stream_thread = threading.Thread(target=self._run_callbacks, name=f"robot-link streams {self.address}",
                                               daemon=True)
        self._thread.start()
        self._stream_thread.start()
        return self

    def stop(self) -> None:
        self._stop.set()
        self._close_socket()
        with self._callbacks_due:
            self._callbacks_due.notify_all()
        for thread in (self._thread, self._stream_thread):
            if thread:
                thread.join(timeout=5)

    def wait_online(self, timeout: float = 10) -> bool:
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            if self.online:
                return True
            time.sleep(0.02)
        return self.online

    def latency_ms(self, window: int = LATENCY_WINDOW) -> float | None:
        """Median round trip over the last ``window`` pings (one per second)."""
        recent = list(self.rtts)[-window:]
        return round(statistics.median(recent) * 1000, 3) if recent else None

    def clock_offset(self) -> float:
        """Agent clock minus dashboard clock (s), from the pings (NTP-style midpoint estimate)."""
        return self._offset

    def subscribe(self, stream: str, callback: Callable[[Data], None] | None = None, every: bool = False) -> None:
        """Receive ``stream`` (idempotent; with ``callback``, also call it for each value). A busy
        stream thread hands callbacks only the newest value; with ``every`` the stream's
        callbacks get each value in order (at most EVERY_PENDING waiting), for streams where
        each sample matters, such as poses that make a trajectory."""
        with self._subs_lock:
            if every:
                self._every.add(stream)
            if callback is None:
                self._plain.add(stream)
            self._open(stream, callback)

    def _open(self, stream: str, callback=None) -> None:
        with self._subs_lock:
            first = stream not in self._subs
            listeners = self._subs.setdefault(stream, [])
            if callback is not None:
                listeners.append(callback)
            if first and self.online:
                try:
                    self._send(Subscribe(stream=stream))
                except LinkError:
                    pass  # the link just dropped: the subscription is recorded and sent again on reconnect

    def wanted(self, stream: str, wait_s: float = 0.5) -> Data | None:
        """The newest value of ``stream``, received only while someone reads it: the first read
        subscribes (and waits up to ``wait_s`` for a value if the robot lists the stream), and
        the link unsubscribes ON_DEMAND_IDLE_S after the last read. For telemetry: decoding 20
        messages a second that nobody looks at costs a small robot's dashboard more than
        serving a camera viewer."""
        with self._subs_lock:
            first = stream not in self._on_demand
            self._on_demand[stream] = time.monotonic()
            if first:
                self._open(stream)
        msg = self.latest.get(stream)
        if (msg is None and wait_s > 0 and self.online and stream in self.description.get("streams", {})
                and threading.current_thread() is not self._thread):  # the link thread cannot wait for itself
            msg = self.wait_newer(stream, -1, wait_s)
        return msg

    def unsubscribe(self, stream: str, callback=None) -> None:
        """End one subscription: ``callback``'s, or without one the plain ``subscribe(stream)``.
        The stream keeps coming while another callback, a plain subscription or an on-demand
        reader (``wanted``, until it goes idle) still needs it."""
        with self._subs_lock:
            listeners = self._subs.get(stream)
            if listeners is None:
                return
            if callback is None:
                self._plain.discard(stream)
            elif callback in listeners:
                listeners.remove(callback)
            self._close_if_unneeded(stream)

    def _close_if_unneeded(self, stream: str) -> bool:
        with self._subs_lock:
            if self._subs.get(stream) or stream in self._plain or stream in self._on_demand:
                return False
            self._subs.pop(stream, None)
            self._every.discard(stream)
            if self.online:
                try:
                    self._send(Unsubscribe(stream=stream))
                except LinkError:
                    pass  # offline: nothing to end; a reconnect subscribes only what is recorded
            return True

    def wait_newer(self, stream: str, after_seq: int, timeout: float) -> Data | None:
        """The newest value of ``stream`` with a sequence number other than ``after_seq``
        (a restarted agent counts from 1 again), waiting up to ``timeout`` seconds."""
        deadline = time.monotonic() + timeout
        with self._new_data:
            while True:
                msg = self.latest.get(stream)
                if msg is not None and msg.seq != after_seq:
                    return msg
                remaining = deadline - time.monotonic()
                if remaining <= 0 or self._stop.is_set():
                    return None
                self._new_data.wait(remaining)

    def rate(self, stream: str, window: float = RATE_WINDOW_S) -> tuple[float, float] | None:
        """(values per second, payload bytes per second) of ``stream`` over the last ``window``
        seconds as received here, or None if nothing arrived in that time."""
        now = time.time()
        recent = [(t, n) for t, n in list(self._arrivals.get(stream, ())) if now - t <= window]
        if len(recent) < 2:
            return None
        span = recent[-1][0] - recent[0][0]
        return ((len(recent) - 1) / span, sum(n for _, n in recent[1:]) / span) if span > 0 else None

    def age(self, stream: str) -> float | None:
        """Seconds since the newest value of ``stream`` arrived, or None if none did."""
        at = self.received_at.get(stream)
        return None if at is None else time.time() - at

    def on_event(self, callback: Callable[[Event], None]) -> None:
        self._event_listeners.append(callback)

    def call(self, method: str, params: dict | None = None, timeout: float = 5.0) -> Any:
        call_id = next(self._ids)
        done, box = threading.Event(), []
        self._pending[call_id] = (done, box)
        try:
            self._send(Call(id=call_id, method=method, params=params or {}))
            if not done.wait(timeout):
                raise LinkError(f"{method}: no answer from {self.name} within {timeout} s")
        finally:
            self._pending.pop(call_id, None)
        reply: Reply = box[0]
        if reply.error:
            raise LinkError(f"{method}: {reply.error.get('message', reply.error)}")
        return reply.result

    def drive(self, v: float, omega: float) -> int:
        """Send a velocity command; its sequence number (for ``wait_ack``). It carries when it
        was sent, on the agent's clock once a ping has measured the offset: the agent ignores a
        moving command that arrives older than its deadman."""
        seq = next(self._ids)
        sent = time.time() + self._offset if self.offsets else None
        self._send(Drive(seq=seq, v=float(v), omega=float(omega), sent=sent))
        return seq

    def estop(self, reason: str = "") -> None:
        self._send(EStop(reason=reason[:200]))

    def clear_estop(self) -> None:
        self._send(ClearEStop())

    def ack(self, seq: int) -> DriveAck | None:
        return self._acks.get(seq)

    def wait_ack(self, seq: int, timeout: float) -> DriveAck | None:
        """The agent's acknowledgement of drive command ``seq``, waiting up to ``timeout`` s."""
        deadline = time.monotonic() + timeout
        with self._new_ack:
            while (ack := self._acks.get(seq)) is None:
                remaining = deadline - time.monotonic()
                if remaining <= 0:
                    return None
                self._new_ack.wait(remaining)
        return ack

    def status(self, with_pose: bool = True) -> dict[str, Any]:
        """Name, address, link state, capabilities and latency; ``with_pose``, the pose from
        telemetry (which this read then keeps flowing, see ``wanted``)."""
        d = self.description
        telemetry = self.wanted("telemetry") if with_pose else None
        pose = telemetry.payload.get("pose") if telemetry and isinstance(telemetry.payload, dict) else None
        return {"name": self.name, "address": self.address, "status": "online" if self.online else "offline",
                "backend": d.get("backend"), "type": d.get("type"), "capabilities": d.get("capabilities", []),
                "latency_ms": self.latency_ms(), "pose": pose, "error": None if self.online else self.last_error}

    # -- the connection thread ------------------------------------------------------------------
    def _run(self) -> None:
        attempt = 0
        while not self._stop.is_set():
            new_reason = False
            try:
                self._connect()
                attempt = 0
                self._serve()
            except (OSError, LinkError, ProtocolError, ssl.SSLError, CertificateRefused) as exc:
                error = str(exc) or type(exc).__name__
                new_reason = error != self.last_error  # shown to people at once, not at every retry
                if isinstance(exc, CertificateRefused) and new_reason:
                    log.error("robot %s: %s", self.address, error)
                self.last_error = error
            finally:
                was_online = self.online
                self.online = False
                self._close_socket()
                for done, box in list(self._pending.values()):
                    done.set()  # callers see a timeout-like failure
                if was_online and not self._stop.is_set():
                    log.warning("robot %s went offline: %s", self.name, self.last_error)
                if was_online or new_reason:
                    self.on_change(self)
            if self._stop.is_set():
                break
            delay = BACKOFF[min(attempt, len(BACKOFF) - 1)] * random.uniform(0.8, 1.2)
            attempt += 1
            self._stop.wait(delay)

    def _connect(self) -> None:
        if self.kind == "unix":
            sock = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM)
            sock.settimeout(5)
            sock.connect(self.where)
        else:
            sock = socket.create_connection(self.where, timeout=5)
            sock.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
            if self.trust is not None:
                sock = self.trust.wrap(sock, self.where[0], self.address)
            elif self.tls is not None:
                sock = self.tls.wrap_socket(sock, server_hostname=self.where[0])
        self._sock = sock
        sock.sendall(encode(Hello(version=VERSION, token=self.token, client=self.client_name)))
        self._reader = FrameReader()
        welcome = self._read_one(timeout=5)
        if isinstance(welcome, Error):
            raise LinkError(f"refused by the agent: {welcome.code}: {welcome.message}")
        if not isinstance(welcome, Welcome):
            raise LinkError("the agent did not answer hello with welcome")
        self.description = welcome.robot
        self.online = True
        self.last_error = None
        for stream in list(self._subs):  # other threads subscribe meanwhile
            self._send(Subscribe(stream=stream))
        log.info("robot %s online at %s", self.name, self.address)
        self.on_change(self)

    def _read_one(self, timeout: float):
        sock = self._socket()
        sock.settimeout(timeout)
        while True:
            data = sock.recv(65536)
            if not data:
                raise LinkError("the agent closed the connection")
            bodies = self._reader.feed(data)
            if bodies:
                self._leftover = bodies[1:]  # frames that came with the welcome
                return decode_body(bodies[0])

    def _serve(self) -> None:
        sock = self._socket()
        sock.settimeout(0.25)
        buffer = memoryview(bytearray(RECV_BUFFER))
        for body in self._leftover:
            self._dispatch(decode_body(body))
        next_ping = 0.0
        while not self._stop.is_set():
            now = time.monotonic()
            if now >= next_ping:
                self._send(Ping(id=next(self._ids), sent=time.time()))
                next_ping = now + PING_PERIOD
                self._drop_unread(now)
            try:
                n = sock.recv_into(buffer)
            except socket.timeout:
                continue
            if not n:
                raise LinkError("the agent closed the connection")
            for body in self._reader.feed(buffer[:n]):  # feed copies what it keeps
                try:
                    self._dispatch(decode_body(body))
                except ProtocolError as exc:  # a bad message from the agent: report, carry on
                    log.warning("bad message from %s: %s", self.name, exc.message)

    def _drop_unread(self, now: float) -> None:
        with self._subs_lock:
            for stream, last_read in list(self._on_demand.items()):
                if now - last_read > ON_DEMAND_IDLE_S:
                    del self._on_demand[stream]
                    if self._close_if_unneeded(stream):  # no callback or plain subscriber either
                        self.latest.pop(stream, None)  # an old value must not read as the current one

    def _dispatch(self, msg) -> None:
        if isinstance(msg, Data):
            with self._new_data:
                self.latest[msg.stream] = msg
                self.received_at[msg.stream] = now = time.time()
                size = len(msg.payload) if isinstance(msg.payload, (bytes, bytearray)) else 0
                self._arrivals.setdefault(msg.stream, deque(maxlen=RATE_SAMPLES)).append((now, size))
                self._new_data.notify_all()
            if self._subs.get(msg.stream):
                with self._callbacks_due:  # a value the callbacks have not reached yet is replaced
                    if msg.stream in self._every:
                        waiting = self._for_callbacks.setdefault(msg.stream, [])
                        waiting.append(msg)
                        del waiting[:-EVERY_PENDING]
                    else:
                        self._for_callbacks[msg.stream] = [msg]
                    self._callbacks_due.notify()
        elif isinstance(msg, Pong):
            now = time.time()
            rtt = now - msg.sent
            if 0 <= rtt < 60:
                self.rtts.append(rtt)
                self.offsets.append(msg.agent_time - (msg.sent + rtt / 2))
                self._offset = statistics.median(self.offsets)
        elif isinstance(msg, DriveAck):
            with self._new_ack:
                self._acks[msg.seq] = msg
                if len(self._acks) > 200:
                    for seq in sorted(self._acks)[:100]:
                        self._acks.pop(seq, None)
                self._new_ack.notify_all()
        elif isinstance(msg, Reply):
            waiting = self._pending.get(msg.id)
            if waiting:
                waiting[1].append(msg)
                waiting[0].set()
        elif isinstance(msg, Event):
            self.events.append(msg)
            for callback in list(self._event_listeners):
                try:
                    callback(msg)
                except Exception:
                    log.exception("event listener failed")
        elif isinstance(msg, Error):
            log.warning("agent %s reports %s: %s", self.name, msg.code, msg.message)

    def _run_callbacks(self) -> None:
        """The stream thread: each stream's callbacks with its newest value, off the reader."""
        while not self._stop.is_set():
            with self._callbacks_due:
                while not self._for_callbacks and not self._stop.is_set():
                    self._callbacks_due.wait()
                due, self._for_callbacks = self._for_callbacks, {}
            for stream, values in due.items():
                for msg in values:
                    for callback in list(self._subs.get(stream, ())):
                        try:
                            callback(msg)
                        except Exception:
                            log.exception("stream listener for %s failed", stream)

    def _socket(self) -> socket.socket:
        sock = self._sock  # stop() may clear it from another thread
        if sock is None:
            raise LinkError(f"robot {self.name}: the link was closed")
        return sock

    def _send(self, msg) -> None:
        sock = self._sock
        if sock is None or not self.online and not isinstance(msg, Hello):
            raise LinkError(f"robot {self.name} is offline")
        try:
            frame = encode(msg)  # checks the message as the agent will: a bad one is never sent
        except ProtocolError as exc:
            raise LinkError(f"robot {self.name}: cannot send {msg.t}: {exc.message}") from None
        with self._send_lock:
            try:
                sock.sendall(frame)
            except OSError as exc:
                raise LinkError(f"robot {self.name}: send failed: {exc}") from exc

    def _close_socket(self) -> None:
        sock, self._sock = self._sock, None
        if sock is not None:
            try:
                sock.shutdown(socket.SHUT_RDWR)
            except OSError:
                pass
            sock.close()
