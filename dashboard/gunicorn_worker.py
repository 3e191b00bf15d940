"""The production server's worker: gunicorn's threaded worker (gthread), except that a
connection gets a thread only once its request head has arrived whole.

gthread gives a connection to a thread as soon as its first bytes arrive, and the thread then
waits, blocking and without a time limit, for the rest of the head. Connections that send
their heads a byte at a time (a slow-loris client) so hold every thread, and nobody else is
served: 600 of them against the 512 threads, bench/slow_loris.py. Here a head's bytes are
gathered without blocking as they arrive; between arrivals the connection waits in gthread's
poller, as an idle kept-alive one does, holding no thread; a head still incomplete after
``HEAD_TIMEOUT_S`` is answered 408 and closed.

This leans on gthread's internals, which have no public form: ``ThreadWorker.handle`` and
what its result means (true: wait in the poller for more bytes, for at most ``keepalive``
seconds), the connection's ``init``, ``sock`` and ``parser``, and the parser's unreader
(``take_buffered``, ``unread``). gunicorn is pinned to one major line in pyproject.toml, and
tests/serving/test_library_contracts.py fails loudly when one of these changes."""

from __future__ import annotations

import logging
import socket
import threading
import time
import weakref
from dataclasses import dataclass, field

from gunicorn.workers.gthread import ThreadWorker

log = logging.getLogger("dashboard")

HEAD_TIMEOUT_S = 10.0  # a request head (line and header fields) must arrive whole within this
FIRST_BYTES_WAIT_S = 5.0  # as gthread's own wait for a new connection's first bytes
HEAD_END = b"\r\n\r\n"
READ_SIZE = 64 * 1024
# past this many bytes without the end of a head, gunicorn's parser takes over: it answers 414
# or 431 by the request limits (a head that large is being sent fast, not a byte at a time)
HEAD_MAX_BYTES = 1 << 20
TIMED_OUT = b"HTTP/1.1 408 Request Timeout\r\nConnection: close\r\nContent-Length: 0\r\n\r\n"


@dataclass
class _Head:
    """The bytes of one connection's next request, as they arrive."""

    started: float = field(default_factory=time.monotonic)
    data: bytearray = field(default_factory=bytearray)

    def complete(self) -> bool:
        return HEAD_END in self.data or len(self.data) >= HEAD_MAX_BYTES


class HeadFirstThreadWorker(ThreadWorker):
    """gthread, with request heads gathered outside its threads (see the module's text)."""

    def __init__(self, *args, **kwargs):
        super().__init__(*args, **kwargs)
        self._heads: weakref.WeakKeyDictionary = weakref.WeakKeyDictionary()  # a closed connection's goes with it
        self._heads_lock = threading.Lock()

    def handle(self, conn):
        if self.cfg.is_ssl:  # TLS ends in front of the dashboard (docs/deploy.md): gunicorn reads those heads
            return super().handle(conn)
        if not conn.initialized:
            # a new connection's first bytes get gthread's own wait, in this thread, as before (a
            # browser's connection opened ahead of its request must not be closed after 5 s of
            # silence: it then sends a form's POST on it, and does not retry a POST)
            conn.wait_for_data(FIRST_BYTES_WAIT_S)
        conn.init()  # the parser (nothing is read: no TLS, no HTTP/2 prior knowledge)
        with self._heads_lock:
            head = self._heads.get(conn)
            if head is None:  # bytes read ahead with the last request come first
                head = self._heads[conn] = _Head(data=bytearray(conn.parser.unreader.take_buffered()))
        if not _read_available(conn.sock, head.data):
            self._forget(conn)
            return False  # the client went: closed
        if head.complete():
            self._forget(conn)
            conn.parser.unreader.unread(bytes(head.data))
            return super().handle(conn)
        if time.monotonic() - head.started > HEAD_TIMEOUT_S:
            self._forget(conn)
            log.debug("closing %s: its request head took longer than %s s", conn.client, HEAD_TIMEOUT_S)
            _send_quietly(conn.sock, TIMED_OUT)
            # closed here, in this thread: gthread's own close of a connection it ends waits up to
            # 2 s, on its main loop, for the client to close first, and a slow client does not
            _close_now(conn.sock)
            return False
        return True  # into the poller until more bytes arrive, holding no thread

    def _forget(self, conn) -> None:
        with self._heads_lock:
            self._heads.pop(conn, None)


def _read_available(sock: socket.socket, into: bytearray) -> bool:
    """Append what the socket holds now, without waiting. False if the client closed."""
    while len(into) < HEAD_MAX_BYTES:
        try:
            chunk = sock.recv(READ_SIZE, socket.MSG_DONTWAIT)
        except (BlockingIOError, InterruptedError):
            return True
        except OSError:  # reset by the client
            return False
        if not chunk:
            return False
        into += chunk
        if HEAD_END in into[-len(chunk) - len(HEAD_END):]:
            return True
    return True


def _send_quietly(sock: socket.socket, data: bytes) -> None:
    try:
        sock.send(data, socket.MSG_DONTWAIT)
    except OSError:
        pass


def _close_now(sock: socket.socket) -> None:
    try:
        sock.shutdown(socket.SHUT_RDWR)
    except OSError:
        pass
    sock.close()
