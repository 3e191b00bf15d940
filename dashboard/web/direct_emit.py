"""Direct writes to Socket.IO clients on an upgraded WebSocket: for one event sent to many
clients at a high rate (camera frames).

python-socketio encodes every emit for each client, queues it, and writes it from that
client's own writer thread, and each acknowledgement wakes two threads and three parsers, per
frame and viewer (the camera fan-out bench in bench/RESULTS.md measures it). A ``BinaryEvent`` is encoded once; a fan-out
thread writes it to every ready client with one non-blocking ``sendmsg``. One epoll thread
reads every WebSocket's input and takes the acknowledgements of direct writes out of it before
wsproto sees them (no thread wakes per acknowledgement). The
connection's own writes (engine.io pings, other events, replies) share a lock with direct writes
and first finish a partly sent one, so frames never interleave with other messages.
permessage-deflate is not negotiated: the big messages are JPEGs.

Only for the threading async mode (simple-websocket) on gunicorn or Werkzeug, the servers of
``dashboard serve``; anywhere else, and for clients on HTTP long-polling, ``channel()`` returns
None and callers emit as usual.

Library internals relied on (no public way exists), pinned to exact versions in pyproject.toml
and checked by tests/serving/test_library_contracts.py, which fails loudly when they change:
python-engineio's table of async helpers ``Server._async`` and its ``"websocket"`` class (how the
class is built and called, and that ``app.__self__`` of its handler is the engine.io Socket);
simple-websocket reading the client's socket from the environ key of each server and writing
its frames with ``sock.send``. Acknowledgement ids of direct writes are this module's own."""

from __future__ import annotations

import itertools
import json
import logging
import select
import socket
import threading
import time

from .raw_connection import environ_socket

RECV_BYTES = 65536
log = logging.getLogger("dashboard.realtime")
_json = json.JSONEncoder(separators=(",", ":"))  # compact, as python-socketio writes it
# The same encoding with the C encoder made once: JSONEncoder.encode builds one on every call,
# a good part of a frame's event header (bench/RESULTS.md).
_c_encode = json.encoder.c_make_encoder and json.encoder.c_make_encoder(
    None, _json.default, json.encoder.encode_basestring_ascii, None, ":", ",", False, False, True)


def _compact_json(value) -> str:
    return "".join(_c_encode(value, 0)) if _c_encode else _json.encode(value)


class GuardedSocket:
    """A WebSocket's TCP socket, as simple-websocket uses it, shared with direct writes.

    Its input is read by the emitter's one reader thread (``read_some``), which also takes out
    the client's acknowledgements of direct writes: those (one per camera frame per viewer) then
    cost no thread wake-up and no parsing by wsproto, engine.io and python-socketio. Every other
    frame is handed, byte for byte, to simple-websocket's thread waiting in ``recv``."""

    def __init__(self, sock: socket.socket, on_close=None):
        self._sock = sock
        self.fd = sock.fileno()  # kept: after close() fileno() is -1
        self._lock = threading.Lock()  # writes
        self._pending: memoryview | None = None  # the rest of a direct write the socket did not take
        self.closed = False
        self._acks = AckFilter()
        self._reading = threading.Lock()  # reads and close; a plain lock: the reader takes it per message
        self._input = threading.Condition(self._reading)  # the filter's output, end of input
        self._eof: OSError | bool = False
        self._on_close = on_close

    # -- what simple-websocket calls ---------------------------------------------------------------
    def send(self, data) -> int:
        with self._lock:
            if self.closed:
                raise BrokenPipeError("the WebSocket is closed")  # never a write on a socket the server may have closed
            if self._pending is not None:
                self._sock.sendall(self._pending)
                self._pending = None
            self._sock.sendall(data)
        return len(data)

    def recv(self, n: int) -> bytes:
        with self._input:
            while not self._acks.ready and not self._eof:
                self._input.wait()
            if self._acks.ready:
                return self._acks.take(n)
            if isinstance(self._eof, OSError):
                raise self._eof
            return b""

    def read_some(self) -> bool:
        """From the reader thread, when the socket is readable; False at the end of input."""
        with self._reading:  # close() takes it too: never a recv on a closed, maybe reused, fd
            if self.closed:
                return False
            try:
                data = self._sock.recv(RECV_BYTES, socket.MSG_DONTWAIT)
            except BlockingIOError:
                return True
            except OSError as exc:
                data = exc
            if not isinstance(data, bytes) or not data:
                self._eof = data if isinstance(data, OSError) else True
                self._input.notify_all()
                return False
            if self._acks.feed(data):
                self._input.notify_all()
        return True

    def ack_handler(self, prefix: bytes, make):
        """The handler of client text messages that start with ``prefix`` (b"43/camera,": an
        acknowledgement), made by ``make()`` the first time; it returns True if it took one."""
        if prefix not in self._acks.handlers:
            self._acks.handlers[prefix] = make()
        return self._acks.handlers[prefix]

    def detach(self) -> None:
        """No more reads or direct writes (a read in progress ends first), and the reader lets
        go of the fd: before the socket is closed, and its fd number reused."""
        with self._input:
            self.closed = True
            self._eof = self._eof or True
            self._input.notify_all()  # simple-websocket's thread, if still reading, ends
        if self._on_close is not None:
            self._on_close(self)

    def close(self) -> None:
        """simple-websocket's close: the connection is shut down, and the socket itself left
        to the server, which closes it after the WSGI call (gunicorn counts its connections as
        it closes them, and counts one twice if the app closed it first)."""
        self.detach()
        try:
            self._sock.shutdown(socket.SHUT_RDWR)  # wakes a writer blocked in sendall
        except OSError:
            pass

    def release(self) -> None:
        """At the end of the WSGI call, before the server closes the socket: closed for us,
        and no read or write of ours still runs on it (its fd may be reused next)."""
        self.close()
        with self._input, self._lock:
            pass

    def __getattr__(self, name):  # fileno, getsockname, settimeout...
        return getattr(self._sock, name)

    # -- direct writes -------------------------------------------------------------------------------
    def busy(self) -> bool:
        return self.closed or self._pending is not None or self._lock.locked()

    def send_nowait(self, buffers: list) -> bool:
        """Send ``buffers`` as one unit without blocking; False if the socket is busy or closed.
        What the kernel does not take now is kept, and sent before anything else."""
        if not self._lock.acquire(blocking=False):
            return False  # a connection write is in progress: try again later
        try:
            if self.closed or self._pending is not None:
                return False
            try:
                n = self._sock.sendmsg(buffers, (), socket.MSG_DONTWAIT)
            except BlockingIOError:
                n = 0
            total = sum(len(b) for b in buffers)
            if n < total:
                self._pending = memoryview(b"".join(buffers))[n:]
            return True
        finally:
            self._lock.release()

    def flush_nowait(self) -> bool:
        """Send more of a partly sent write; True once nothing is pending."""
        if not self._lock.acquire(blocking=False):
            return False
        try:
            if self._pending is None:
                return True
            if self.closed:
                return False
            try:
                n = self._sock.send(self._pending, socket.MSG_DONTWAIT)
            except BlockingIOError:
                return False
            rest = self._pending[n:]
            self._pending = rest if len(rest) else None
            return self._pending is None
        finally:
            self._lock.release()


class AckFilter:
    """Splits the bytes a client sends into WebSocket frames: small whole text messages that a
    handler takes are removed, everything else is kept, byte for byte, for wsproto."""

    MAX_ACK = 125  # an acknowledgement is a short message: one-byte length, no fragments

    def __init__(self):
        self.handlers: dict[bytes, object] = {}
        self._buf = bytearray()  # not yet classified
        self._out = bytearray()  # for wsproto
        self._through = 0  # bytes of the current frame still to pass through unread

    @property
    def ready(self) -> bool:
        return bool(self._out)

    def take(self, n: int) -> bytes:
        chunk = bytes(self._out[:n])
        del self._out[:n]
        return chunk

    def feed(self, data: bytes) -> bool:
        """Classify ``data``; True if there are bytes for wsproto."""
        if not self._buf and not self._through and self._whole_short_message(data):
            return bool(self._out)  # the common case: one read, one acknowledgement
        buf = self._buf
        buf += data
        while buf:
            if self._through:
                k = min(self._through, len(buf))
                self._out += buf[:k]
                del buf[:k]
                self._through -= k
                continue
            if len(buf) < 2:
                break
            length = buf[1] & 0x7F
            masked = buf[1] & 0x80
            head = 2 + (2 if length == 126 else 8 if length == 127 else 0) + (4 if masked else 0)
            if len(buf) < head:
                break
            if length == 126:
                length = int.from_bytes(buf[2:4], "big")
            elif length == 127:
                length = int.from_bytes(buf[2:10], "big")
            if self.handlers and buf[0] == 0x81 and masked and length <= self.MAX_ACK:  # FIN, text
                if len(buf) < head + length:
                    break  # wait for the whole message
                if self._take(_unmask(buf[head - 4:head], buf[head:head + length])):
                    del buf[:head + length]
                    continue
            self._through = head + length
        return bool(self._out)

    def _whole_short_message(self, data: bytes) -> bool:
        """If ``data`` is exactly one short masked text message: taken by a handler, or kept."""
        if len(data) < 6 or data[0] != 0x81 or not self.handlers:
            return False
        length = data[1] ^ 0x80  # masked, one-byte length
        if length > self.MAX_ACK or len(data) != 6 + length:
            return False
        if not self._take(_unmask(data[2:6], data[6:])):
            self._out += data
        return True

    def _take(self, message: bytes) -> bool:
        for prefix, handler in tuple(self.handlers.items()):  # a channel may add one meanwhile
            if message.startswith(prefix):
                return handler(message[len(prefix):])
        return False


def _unmask(mask: bytes, payload: bytes) -> bytes:
    n = len(payload)
    key = int.from_bytes((bytes(mask) * (n // 4 + 1))[:n], "big")
    return (int.from_bytes(payload, "big") ^ key).to_bytes(n, "big")


def frame_header(opcode: int, length: int) -> bytes:
    """The header of a whole, unmasked server-to-client WebSocket frame (RFC 6455, 5.2)."""
    if length < 126:
        return bytes((0x80 | opcode, length))
    if length < 65536:
        return bytes((0x80 | opcode, 126)) + length.to_bytes(2, "big")
    return bytes((0x80 | opcode, 127)) + length.to_bytes(8, "big")


TEXT, BINARY = 1, 2


class BinaryEvent:
    """One Socket.IO event whose payload is ``{**meta, "data": <bytes>}``, encoded once; each
    client's copy differs only in its acknowledgement id. The bytes themselves are not copied."""

    def __init__(self, namespace: str, event: str, meta: dict, data: bytes):
        # Socket.IO 5 binary event: "5<attachments>-<namespace>,<ack id><json>", the bytes a
        # placeholder in the JSON and sent next as their own message. Written here, not with
        # python-socketio's Packet: its general walk over the data costs more than the send.
        head = "451-" if namespace == "/" else f"451-{namespace},"  # "4": engine.io message
        body = [event, {**meta, "data": {"_placeholder": True, "num": 0}}]
        self._head, self._body = head.encode(), _compact_json(body).encode()
        self.binary = [frame_header(BINARY, len(data)), data]

    def frames(self, ack_id: int) -> list:
        """The buffers to send, in order: the text frame with ``ack_id``, then the attachment."""
        text = b"%s%d%s" % (self._head, ack_id, self._body)
        return [frame_header(TEXT, len(text)) + text, *self.binary]


class _DirectAcks:
    """The acknowledgements of one client namespace's direct writes: their ids and callbacks,
    taken out of the client's input (python-socketio never sees them)."""

    # Far above python-socketio's own acknowledgement ids for this client (they count from 1),
    # and exact in a JavaScript number.
    FIRST_ID = 1 << 40

    def __init__(self):
        self.callbacks: dict[int, object] = {}  # issued for direct writes, not yet acknowledged
        self._ids = itertools.count(self.FIRST_ID)

    def issue(self, callback) -> int:
        ack_id = next(self._ids)
        self.callbacks[ack_id] = callback
        return ack_id

    def __call__(self, rest: bytes) -> bool:  # rest: b"<id>[...]"
        digits = rest[:rest.find(b"[")]
        ack_id = int(digits) if digits.isdigit() else None
        if ack_id not in self.callbacks:
            return False  # not ours: python-socketio handles it
        self.forget(ack_id)
        return True

    def forget(self, ack_id: int, *, call: bool = True) -> None:
        callback = self.callbacks.pop(ack_id, None)
        if callback is not None and call:
            callback()


class Channel:
    """One client of one namespace, reached directly."""

    def __init__(self, sid: str, namespace: str, sock: GuardedSocket):
        self.sid, self.sock = sid, sock
        prefix = f"43{namespace}," if namespace != "/" else "43"  # engine.io message, socket.io ACK
        self._acks = sock.ack_handler(prefix.encode(), _DirectAcks)

    @property
    def closed(self) -> bool:
        return self.sock.closed

    def busy(self) -> bool:
        return self.sock.busy()

    def send(self, event: BinaryEvent, callback) -> int | None:
        """Write ``event`` now, ``callback()`` to run on the client's acknowledgement; its
        acknowledgement id, or None if the socket is busy or closed (then nothing was sent)."""
        ack_id = self._acks.issue(callback)
        try:
            sent = self.sock.send_nowait(event.frames(ack_id))
        except OSError:
            sent = False
        if not sent:
            self._acks.forget(ack_id, call=False)
            return None
        return ack_id

    def forget(self, ack_id: int) -> None:
        """Stop waiting for this acknowledgement (it was lost, or the client never sends it)."""
        self._acks.forget(ack_id, call=False)

    def flush(self) -> bool:
        try:
            return self.sock.flush_nowait()
        except OSError:
            return False


class _Reader:
    """One thread that reads every registered WebSocket's input (epoll), instead of one
    blocked thread per connection; it runs while there are sockets."""

    IDLE_S = 5.0

    def __init__(self):
        self._epoll = select.epoll()
        self._socks: dict[int, GuardedSocket] = {}
        self._lock = threading.Lock()
        self._thread: threading.Thread | None = None

    def add(self, sock: GuardedSocket) -> None:
        with self._lock:
            self._socks[sock.fd] = sock
            self._epoll.register(sock.fd, select.EPOLLIN)
            if self._thread is None:
                self._thread = threading.Thread(target=self._run, name="websocket-reader", daemon=True)
                self._thread.start()

    def remove(self, sock: GuardedSocket) -> None:
        with self._lock:
            if self._socks.get(sock.fd) is sock:
                del self._socks[sock.fd]
                try:
                    self._epoll.unregister(sock.fd)
                except (OSError, ValueError):
                    pass

    def _run(self) -> None:
        idle_since = None
        while True:
            try:
                events = self._epoll.poll(1.0)
            except InterruptedError:
                continue
            for fd, _ in events:
                sock = self._socks.get(fd)  # a dict read is atomic: no lock per message
                if sock is None:
                    continue
                try:
                    more = sock.read_some()
                except Exception:  # one connection's problem must not end every connection's input
                    log.exception("reading a WebSocket failed; closing it")
                    sock.detach()
                    more = False
                if not more:
                    self.remove(sock)  # end of input: simple-websocket's thread closes it
            if events:
                idle_since = None
                continue
            with self._lock:
                if self._socks:
                    idle_since = None
                elif idle_since is None:
                    idle_since = time.monotonic()
                elif time.monotonic() - idle_since > self.IDLE_S:
                    self._thread = None  # started again by the next connection
                    return


class DirectEmitter:
    """The direct channels of one Flask-SocketIO server."""

    def __init__(self, socketio):
        self._sockets: dict[str, GuardedSocket] = {}  # engine.io sid -> its WebSocket's TCP socket
        self._reader = _Reader()
        self._server = socketio.server
        eio = self._server.eio
        if eio.async_mode == "threading":
            # engine.io has no public hook for its WebSocket class (pinned: see the module's doc)
            eio._async = {**eio._async, "websocket": self._websocket_class(eio._async["websocket"])}

    def _websocket_class(self, base):
        sockets, reader = self._sockets, self._reader

        class RegisteringWebSocket(base):
            """Registers each connection's socket under its engine.io sid while it lives."""

            def __call__(self, environ, start_response):
                key, sock = environ_socket(environ)
                eio_sid = getattr(getattr(self.app, "__self__", None), "sid", None)  # Socket._websocket_handler
                if sock is None or eio_sid is None:
                    return super().__call__(environ, start_response)
                guarded = GuardedSocket(sock, on_close=reader.remove)
                sockets[eio_sid] = guarded
                reader.add(guarded)
                # no permessage-deflate: the big messages are JPEG frames, which do not compress
                environ = {k: v for k, v in environ.items() if k != "HTTP_SEC_WEBSOCKET_EXTENSIONS"}
                try:
                    return super().__call__({**environ, key: guarded}, start_response)
                finally:
                    if sockets.get(eio_sid) is guarded:
                        del sockets[eio_sid]
                    guarded.release()  # before the server closes the socket

        return RegisteringWebSocket

    def channel(self, namespace: str, sid: str) -> Channel | None:
        """The direct channel to client ``sid`` of ``namespace``, if it is connected to this
        process over an upgraded WebSocket; otherwise None (emit as usual)."""
        eio_sid = self._server.manager.eio_sid_from_sid(sid, namespace)
        sock = self._sockets.get(eio_sid) if eio_sid else None
        if sock is None:
            return None
        try:
            upgraded = self._server.transport(sid, namespace) == "websocket"  # not while upgrading
        except KeyError:  # gone meanwhile
            return None
        return Channel(sid, namespace, sock) if upgraded else None
