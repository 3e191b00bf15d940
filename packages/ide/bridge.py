"""A loopback TCP port in the dashboard that forwards each connection to a service's Unix
socket. Services that listen on a socket (``listen = "unix"``) run in containers with no network
at all, so no learner's service can reach another's, or the dashboard, over loopback; the proxy
still reaches each one on its own 127.0.0.1 port, through this bridge."""

from __future__ import annotations

import socket
import threading
from pathlib import Path

CHUNK = 64 * 1024
CONNECT_TIMEOUT_S = 5.0


class SocketBridge:
    def __init__(self, port: int, socket_path: Path, name: str):
        self.socket_path = socket_path
        self.name = name
        self._listener = socket.create_server(("127.0.0.1", port))
        self._open: set[socket.socket] = set()
        self._lock = threading.Lock()
        self._closed = False
        self._thread = threading.Thread(target=self._accept, name=f"ide-bridge-{name}", daemon=True)
        self._thread.start()

    def _accept(self) -> None:
        while True:
            try:
                client, _ = self._listener.accept()
            except OSError:
                return  # closed
            threading.Thread(target=self._serve, args=(client,), name=f"ide-bridge-{self.name}-conn",
                             daemon=True).start()

    def _serve(self, client: socket.socket) -> None:
        upstream = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM)
        upstream.settimeout(CONNECT_TIMEOUT_S)
        try:
            upstream.connect(str(self.socket_path))
        except OSError:
            client.close()  # not listening (yet): the caller sees a closed connection
            upstream.close()
            return
        upstream.settimeout(None)
        if not self._track(client, upstream):
            return
        back = threading.Thread(target=_pump, args=(upstream, client), name=f"ide-bridge-{self.name}-back",
                                daemon=True)
        back.start()
        _pump(client, upstream)
        back.join()
        with self._lock:
            self._open.difference_update((client, upstream))
        client.close()
        upstream.close()

    def _track(self, *socks: socket.socket) -> bool:
        with self._lock:
            if self._closed:
                for s in socks:
                    s.close()
                return False
            self._open.update(socks)
            return True

    def close(self) -> None:
        with self._lock:
            self._closed = True
            socks, self._open = list(self._open), set()
        try:
            self._listener.shutdown(socket.SHUT_RDWR)  # wakes the blocked accept (close alone does not)
        except OSError:
            pass
        self._listener.close()
        for s in socks:
            try:
                s.shutdown(socket.SHUT_RDWR)
            except OSError:
                pass
        self._thread.join(2.0)


def _pump(src: socket.socket, dst: socket.socket) -> None:
    """Copy until ``src`` ends, then end ``dst``'s writing side (a half close, as TCP does)."""
    try:
        while data := src.recv(CHUNK):
            dst.sendall(data)
    except OSError:
        pass
    try:
        dst.shutdown(socket.SHUT_WR)
    except OSError:
        pass
