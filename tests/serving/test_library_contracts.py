"""The library internals the fast paths rely on, where no public way exists
(dashboard/web/direct_emit.py, dashboard/web/raw_connection.py). Each test here fails loudly
when an upgrade changes one of them: check the module against the new version, then move the
pin in pyproject.toml."""

from __future__ import annotations

import base64
import importlib.metadata
import inspect
import os
import socket
import subprocess
import sys
import threading
import time
import tomllib
from types import SimpleNamespace

import engineio
import pytest
import simple_websocket
import socketio
from helpers import ROOT, wait_for
from servers import BIN, free_port, stop_group
from werkzeug.serving import make_server
from wsproto.frame_protocol import FrameProtocol

from dashboard.web.direct_emit import DirectEmitter

EXACT = ("python-engineio", "simple-websocket")


def test_the_pinned_versions_are_the_installed_ones():
    deps = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]["dependencies"]
    pins = dict(d.split("==", 1) for d in deps if "==" in d)
    for name in EXACT:
        installed = importlib.metadata.version(name)
        assert pins.get(name) == installed, (
            f"{name} {installed} is installed, pyproject.toml pins {pins.get(name)}: the direct camera "
            "path uses its internals (dashboard/web/direct_emit.py); run tests/serving and "
            "tests/realtime/test_socket_fanout.py against it before moving the pin")
    gunicorn = importlib.metadata.version("gunicorn")
    assert gunicorn.split(".")[0] == "27", f"gunicorn {gunicorn}: check the StopIteration test below, then the pin"


def test_simple_websocket_reads_and_writes_the_environ_socket_with_recv_and_send():
    """GuardedSocket stands in for the client's socket: simple-websocket must take it from the
    environ key of each server and use only recv/send (a sendall would bypass its write lock)."""
    source = inspect.getsource(simple_websocket.ws)
    for key in ("werkzeug.socket", "gunicorn.socket"):
        assert f"environ.get('{key}')" in source, key
    assert "self.sock.send(" in source and "self.sock.recv(" in source
    assert "sendall" not in source and "sendmsg" not in source


def _handshake_environ(sock, key: str, path_query: str) -> dict:
    path, _, query = path_query.partition("?")
    return {
        "REQUEST_METHOD": "GET", "PATH_INFO": path, "QUERY_STRING": query, "SERVER_PROTOCOL": "HTTP/1.1",
        "HTTP_HOST": "127.0.0.1", "HTTP_CONNECTION": "Upgrade", "HTTP_UPGRADE": "websocket",
        "HTTP_SEC_WEBSOCKET_VERSION": "13", "HTTP_SEC_WEBSOCKET_KEY": base64.b64encode(os.urandom(16)).decode(),
        "HTTP_SEC_WEBSOCKET_EXTENSIONS": "permessage-deflate", "wsgi.url_scheme": "http",
        "wsgi.input": None, key: sock,
    }


@pytest.mark.parametrize("key,ending", [("gunicorn.socket", StopIteration), ("werkzeug.socket", ConnectionError)])
def test_engineio_builds_its_websocket_from_the_hooked_class(key, ending):
    """engine.io's Server._async["websocket"] is still the class a WebSocket connection is
    made of (called with its Socket's bound handler), simple-websocket takes the socket from
    the environ we pass on, and the call ends as each server expects after a WebSocket."""
    sio = socketio.Server(async_mode="threading")
    assert isinstance(sio.eio._async, dict) and callable(sio.eio._async["websocket"])
    emitter = DirectEmitter(SimpleNamespace(server=sio))
    server_side, client_side = socket.socketpair()
    environ = _handshake_environ(server_side, key, "/socket.io/?EIO=4&transport=websocket")
    outcome = {}

    def run():
        try:
            outcome["result"] = sio.handle_request(environ, lambda *a: None)
        except BaseException as exc:  # what the server sees
            outcome["raised"] = exc

    thread = threading.Thread(target=run, daemon=True)
    thread.start()
    client_side.settimeout(5)
    received = b""
    while b"\r\n\r\n" not in received:
        received += client_side.recv(65536)
    head, _, rest = received.partition(b"\r\n\r\n")
    assert head.startswith(b"HTTP/1.1 101")
    assert b"permessage-deflate" not in head.lower()  # DirectEmitter's class handled it
    frames = FrameProtocol(client=True, extensions=[])
    frames.receive_bytes(rest)
    opened = [f.payload for f in frames.received_frames()]
    while not opened:
        frames.receive_bytes(client_side.recv(65536))
        opened = [f.payload for f in frames.received_frames()]
    assert opened[0].startswith("0{")  # engine.io's open packet, written through our socket
    eio_sid = __import__("json").loads(opened[0][1:])["sid"]
    assert wait_for(lambda: eio_sid in emitter._sockets, 5)  # registered under engine.io's sid
    assert emitter._sockets[eio_sid]._sock is server_side
    client_side.sendall(bytes(frames.close()))
    thread.join(10)
    assert not thread.is_alive()
    assert isinstance(outcome.get("raised"), ending), outcome
    assert eio_sid not in emitter._sockets
    client_side.close()
    server_side.close()


APP = '''
def app(environ, start_response):
    sock = environ["gunicorn.socket"]
    sock.sendall(b"HTTP/1.1 200 OK\\r\\nContent-Length: 5\\r\\nConnection: close\\r\\n\\r\\nhello")
    raise StopIteration()
'''


def _exchange(port: int, request: bytes, quiet_s: float = 1.0) -> tuple[bytes, bool]:
    """What the server sends until it closes the connection or is quiet for ``quiet_s``;
    and whether it closed it."""
    with socket.create_connection(("127.0.0.1", port), timeout=10) as c:
        c.sendall(request)
        got = c.recv(65536)
        c.settimeout(quiet_s)
        try:
            while chunk := c.recv(65536):
                got += chunk
        except socket.timeout:
            return got, False
        return got, True


def test_gunicorn_gthread_closes_quietly_when_the_app_raises_stop_iteration(tmp_path):
    """What raw_connection.served_directly relies on under gunicorn: the app wrote the
    response on gunicorn.socket itself; gunicorn then writes nothing and closes the connection."""
    (tmp_path / "direct_app.py").write_text(APP)
    port = free_port()
    proc = subprocess.Popen([str(BIN / "gunicorn"), "--worker-class", "gthread", "--threads", "4", "--workers", "1",
                             "--bind", f"127.0.0.1:{port}", "--chdir", str(tmp_path), "--no-control-socket",
                             "--log-level", "debug", "direct_app:app"],
                            stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, start_new_session=True)
    lines: list[str] = []
    threading.Thread(target=lambda: [lines.append(line) for line in proc.stdout], daemon=True).start()
    try:
        assert wait_for(lambda: any("Booting worker" in line for line in lines), 20), lines
        for _ in range(3):
            got, closed = _exchange(port, b"GET / HTTP/1.1\r\nHost: x\r\n\r\n")
            assert got == b"HTTP/1.1 200 OK\r\nContent-Length: 5\r\nConnection: close\r\n\r\nhello"
            assert closed  # and not kept for another request
        time.sleep(0.3)
        log = "".join(lines)
        assert "Traceback" not in log and "Error handling request" not in log, log
    finally:
        stop_group(proc)


def test_werkzeug_closes_quietly_when_the_app_raises_connection_error():
    """The same under --dev (Werkzeug): after ConnectionError nothing more is written (the
    view shuts the connection down itself)."""

    def app(environ, start_response):
        environ["werkzeug.socket"].sendall(b"HTTP/1.1 200 OK\r\nContent-Length: 5\r\n\r\nhello")
        raise ConnectionError("served directly")

    server = make_server("127.0.0.1", 0, app, threaded=True)
    thread = threading.Thread(target=server.serve_forever, daemon=True)
    thread.start()
    try:
        got, _ = _exchange(server.server_port, b"GET / HTTP/1.1\r\nHost: x\r\n\r\n")
        assert got == b"HTTP/1.1 200 OK\r\nContent-Length: 5\r\n\r\nhello"
    finally:
        server.shutdown()
        thread.join(5)


ECHO_APP = '''
def app(environ, start_response):
    body = environ["wsgi.input"].read()
    out = (environ["PATH_INFO"] + " " + str(len(body))).encode()
    start_response("200 OK", [("Content-Length", str(len(out)))])
    return [out]
'''


def _read_responses(c: socket.socket, count: int) -> list[bytes]:
    """``count`` responses of ECHO_APP's form, as they come (their bodies only)."""
    got, bodies = b"", []
    while len(bodies) < count:
        chunk = c.recv(65536)
        if not chunk:
            break
        got += chunk
        while b"\r\n\r\n" in got:
            head, rest = got.split(b"\r\n\r\n", 1)
            length = int(head.lower().split(b"content-length: ")[1].split(b"\r\n")[0])
            if len(rest) < length:
                break
            bodies.append(rest[:length])
            got = rest[length:]
    return bodies


def test_gunicorn_gthread_internals_the_head_first_worker_relies_on(tmp_path):
    """dashboard/gunicorn_worker.py: a connection whose handle() returned true waits in the poller
    and comes back with its next bytes; bytes given back to the parser's unreader are parsed
    first, and read-ahead is taken back with take_buffered. Through the worker: a head sent in
    pieces with pauses, two pipelined requests with bodies on one kept-alive connection, and a
    head that never ends, answered 408."""
    from dashboard.gunicorn_worker import HEAD_TIMEOUT_S

    (tmp_path / "echo_app.py").write_text(ECHO_APP)
    port = free_port()
    proc = subprocess.Popen([str(BIN / "gunicorn"), "--worker-class", "dashboard.gunicorn_worker.HeadFirstThreadWorker",
                             "--threads", "2", "--workers", "1", "--keep-alive", "5",
                             "--bind", f"127.0.0.1:{port}", "--chdir", str(tmp_path), "--no-control-socket",
                             "--log-level", "debug", "echo_app:app"],
                            stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, start_new_session=True,
                            env={**os.environ, "PYTHONPATH": str(ROOT)})
    lines: list[str] = []
    threading.Thread(target=lambda: [lines.append(line) for line in proc.stdout], daemon=True).start()
    try:
        assert wait_for(lambda: any("Booting worker" in line for line in lines), 20), lines
        with socket.create_connection(("127.0.0.1", port), timeout=10) as c:
            for piece in (b"GET /pie", b"ces HTTP/1.1\r\nHost: x\r\n", b"X-A: 1\r\n", b"\r\n"):
                c.sendall(piece)
                time.sleep(0.6)
            assert _read_responses(c, 1) == [b"/pieces 0"]
            c.sendall(b"POST /one HTTP/1.1\r\nHost: x\r\nContent-Length: 3\r\n\r\nabc"
                      b"POST /two HTTP/1.1\r\nHost: x\r\nContent-Length: 5\r\n\r\nabcde")
            assert _read_responses(c, 2) == [b"/one 3", b"/two 5"]
        with socket.create_connection(("127.0.0.1", port), timeout=HEAD_TIMEOUT_S + 10) as c:
            started = time.monotonic()
            answer = b""
            while not answer and time.monotonic() - started < HEAD_TIMEOUT_S + 5:
                c.sendall(b"a")  # a head that never ends, a byte a second
                c.settimeout(1.0)
                try:
                    answer = c.recv(200)
                except socket.timeout:
                    pass
            assert answer.startswith(b"HTTP/1.1 408 "), answer
            assert time.monotonic() - started >= HEAD_TIMEOUT_S - 1
        log = "".join(lines)
        assert "Traceback" not in log and "Error handling request" not in log, log
    finally:
        stop_group(proc)


HIDDEN_CLIENTS = """
import json, sys, threading
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer
from dashboard.web.socketio_import import import_socketio_server
hidden = import_socketio_server()
import engineio.async_client, engineio.client, flask_socketio
bound = {"requests": engineio.client.requests, "websocket": engineio.client.websocket,
         "aiohttp": engineio.async_client.aiohttp}
loaded = sorted(m for m in ("requests", "urllib3", "charset_normalizer", "websocket", "aiohttp") if sys.modules.get(m))

class Ok(BaseHTTPRequestHandler):
    def do_GET(self):
        self.send_response(200); self.send_header("Content-Length", "2"); self.end_headers(); self.wfile.write(b"ok")
    def log_message(self, *args):
        pass

http = ThreadingHTTPServer(("127.0.0.1", 0), Ok)
threading.Thread(target=http.serve_forever, daemon=True).start()
import docker, requests  # afterwards, as the IDE's Docker runner imports them
answer = requests.get(f"http://127.0.0.1:{http.server_port}/", timeout=5).text
http.shutdown()
print(json.dumps({"hidden": hidden, "unbound": sorted(k for k, v in bound.items() if v is None), "loaded": loaded,
                  "answer": answer, "docker_client": callable(docker.DockerClient),
                  "server": type(flask_socketio.SocketIO(async_mode="threading")).__name__}))
"""


def test_socketio_is_imported_without_engineios_client_libraries_which_import_later():
    """dashboard/web/socketio_import.py: python-engineio's clients import requests,
    websocket-client and aiohttp in a ``try/except ImportError`` as they load (requests alone is
    ~5 MiB in a robot's worker). Hidden during that import, they are not loaded, engine.io's
    client modules still load (bound to None), and afterwards requests works and the Docker SDK
    imports. Fails if python-engineio imports them unconditionally or elsewhere: check
    socketio_import.CLIENT_ONLY against the new version, then move the pin."""
    result = subprocess.run([sys.executable, "-c", HIDDEN_CLIENTS], capture_output=True, text=True, timeout=60,
                            cwd=ROOT)
    assert result.returncode == 0, result.stderr
    got = __import__("json").loads(result.stdout.strip().splitlines()[-1])
    assert got["hidden"] == ["requests", "websocket", "aiohttp"]  # all installed here (test and bench extras)
    assert got["unbound"] == ["aiohttp", "requests", "websocket"]
    assert got["loaded"] == []
    assert got["answer"] == "ok" and got["docker_client"] and got["server"] == "SocketIO"
    source = inspect.getsource(engineio.client)
    assert "try:\n    import requests\nexcept ImportError:" in source  # where the marker is met
