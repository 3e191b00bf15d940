"""The reverse proxy behind ``/ide/<service>/``: HTTP and WebSocket to a running instance on
127.0.0.1. The dashboard's own credentials (session cookie, bearer token) never reach the
service, and a service cannot set cookies under the dashboard's names."""

from __future__ import annotations

import http.client
import re
import socket
import threading
from http.cookies import SimpleCookie
from typing import Callable
from urllib.parse import quote, unquote

import simple_websocket
from flask import Response, abort, request, stream_with_context

from dashboard.api import client_socket, served_directly

HOP_BY_HOP = {"connection", "keep-alive", "proxy-authenticate", "proxy-authorization", "te", "trailer",
              "transfer-encoding", "upgrade", "host", "content-length"}
DASHBOARD_COOKIES = {"rd_session", "rd_embed", "session"}
# What a client says about where it came from is not passed on; the proxy says it itself.
CLIENT_FORWARDING = {"forwarded", "x-forwarded-for", "x-forwarded-host", "x-forwarded-port",
                     "x-forwarded-proto", "x-forwarded-prefix", "x-real-ip"}
CHUNK = 64 * 1024
VALIDITY_CHECK_S = 0.5


def is_websocket() -> bool:
    return request.headers.get("Upgrade", "").lower() == "websocket"


def _upstream_cookies() -> str | None:
    jar = SimpleCookie()
    try:
        jar.load(request.headers.get("Cookie", ""))
    except Exception:
        return None
    kept = [f"{k}={m.coded_value}" for k, m in jar.items() if k not in DASHBOARD_COOKIES]
    return "; ".join(kept) or None


def _request_headers() -> list[tuple[str, str]]:
    out = []
    for name, value in request.headers.items():
        low = name.lower()
        if (low in HOP_BY_HOP or low in CLIENT_FORWARDING or low in ("cookie", "authorization")
                or low.startswith("sec-websocket")):
            continue
        out.append((name, value))
    cookies = _upstream_cookies()
    if cookies:
        out.append(("Cookie", cookies))
    out.append(("X-Forwarded-For", request.remote_addr or ""))
    out.append(("X-Forwarded-Proto", request.scheme))
    out.append(("X-Forwarded-Prefix", request.script_root))
    return out


def _as_sent(raw: bytes) -> str:
    """Bytes a request line cannot carry (controls, spaces, non-ASCII) percent-encoded, all else
    (existing escapes included) unchanged."""
    return re.sub(rb"[^\x21-\x7e]", lambda m: b"%%%02X" % m.group()[0], raw).decode("ascii")


def _raw_subpath(subpath: str) -> str:
    """The sub-path as the client sent it, percent-encoding intact (``%2F`` stays ``%2F``, not a
    ``/``). The route only sees it decoded; the server's raw request target has it as sent."""
    raw = request.environ.get("RAW_URI") or request.environ.get("REQUEST_URI") or ""
    path = raw.split("?", 1)[0]
    if "://" in path:  # an absolute-form request target
        path = "/" + path.split("://", 1)[1].partition("/")[2]
    depth = request.path[: len(request.path) - len(subpath)].count("/")  # "/ide/echo/": 3
    parts = path.split("/", depth)
    tail = parts[depth] if len(parts) > depth else ""
    if unquote(tail, errors="replace") == subpath:  # the same path the route was checked for
        return _as_sent(tail.encode("latin-1"))
    return quote(subpath, safe="/:@!$&'()*+,;=")


def _target(subpath: str) -> str:
    query = _as_sent(request.query_string)
    return "/" + _raw_subpath(subpath) + (f"?{query}" if query else "")


def _request_body() -> bytes | None:
    if request.method in ("GET", "HEAD"):
        return None
    body = request.get_data()  # a Content-Length over the limit: 413 here
    limit = request.max_content_length
    if request.content_length is None and limit is not None and len(body) >= limit:
        # Werkzeug ends a chunked body at the limit without an error: refuse it, never cut it.
        abort(413, f"the request body is larger than the limit of {limit} bytes")
    return body


def _response_headers(upstream: http.client.HTTPResponse, prefix: str) -> list[tuple[str, str]]:
    out = []
    for name, value in upstream.getheaders():
        low = name.lower()
        if low in HOP_BY_HOP or low == "x-frame-options":
            continue
        if low == "location" and value.startswith("/") and not value.startswith("//"):
            value = prefix.rstrip("/") + value  # a service that thinks it is at the root
        if low == "set-cookie" and value.split("=", 1)[0].strip() in DASHBOARD_COOKIES:
            continue
        out.append((name, value))
    if upstream.getheader("Content-Length") is not None:
        out.append(("Content-Length", upstream.getheader("Content-Length")))
    return out


def forward_http(port: int, subpath: str, prefix: str, on_activity: Callable[[], None]) -> Response:
    body = _request_body()
    conn = http.client.HTTPConnection("127.0.0.1", port, timeout=60)
    try:
        conn.request(request.method, _target(subpath), body=body, headers=dict(_request_headers()))
        upstream = conn.getresponse()
    except (OSError, http.client.HTTPException) as exc:
        conn.close()
        return Response(f"the service does not answer: {exc}", status=502, mimetype="text/plain")

    def stream():
        try:
            while chunk := upstream.read1(CHUNK):
                on_activity()
                yield chunk
        finally:
            conn.close()

    resp = Response(stream_with_context(stream()) if request.method != "HEAD" else b"",
                    status=upstream.status, headers=_response_headers(upstream, prefix), direct_passthrough=True)
    if request.method == "HEAD":
        conn.close()
    return resp


class _ServerClosesIt:
    """The client's socket as simple-websocket gets it: its close() shuts the connection down
    and leaves the socket to the server, which closes it after the request (gunicorn miscounts
    its connections when the app closed one under it)."""

    def __init__(self, sock):
        self._sock = sock

    def close(self) -> None:
        try:
            self._sock.shutdown(socket.SHUT_RDWR)
        except OSError:
            pass

    def __getattr__(self, name):
        return getattr(self._sock, name)


def forward_websocket(port: int, subpath: str, still_allowed: Callable[[], bool],
                      on_activity: Callable[[], None]) -> Response:
    offered = [p.strip() for p in request.headers.get("Sec-WebSocket-Protocol", "").split(",") if p.strip()]
    headers = [(k, v) for k, v in _request_headers() if k.lower() not in ("origin", "sec-fetch-site",
                                                                           "sec-fetch-mode", "sec-fetch-dest")]
    try:
        upstream = simple_websocket.Client.connect(f"ws://127.0.0.1:{port}{_target(subpath)}",
                                                   subprotocols=offered or None, headers=headers,
                                                   receive_bytes=CHUNK)
    except Exception as exc:
        return Response(f"the service refused the WebSocket: {exc}", status=502, mimetype="text/plain")
    sock = client_socket()
    environ = {k: (_ServerClosesIt(v) if v is sock and sock is not None else v) for k, v in request.environ.items()}
    client = simple_websocket.Server.accept(environ, subprotocols=[upstream.subprotocol]
                                            if upstream.subprotocol else None, receive_bytes=CHUNK)

    def service_to_browser():
        try:
            while True:
                data = upstream.receive()
                on_activity()
                client.send(data)
        except (simple_websocket.ConnectionClosed, OSError):
            pass
        finally:
            try:
                client.close()
            except simple_websocket.ConnectionClosed:
                pass  # the browser closed it first (simple-websocket raises then)

    pump = threading.Thread(target=service_to_browser, name="ide-ws", daemon=True)
    pump.start()
    try:
        while True:
            data = client.receive(timeout=VALIDITY_CHECK_S)
            if not still_allowed():  # logged out, expired or lost the permission: cut it now
                client.close(1008, "session ended")
                break
            if data is not None:
                on_activity()
                upstream.send(data)
    except (simple_websocket.ConnectionClosed, OSError):
        pass
    finally:
        try:
            upstream.close()
        except simple_websocket.ConnectionClosed:
            pass  # the service closed it first (its reader thread then closes the socket)
        pump.join(2.0)
    return served_directly()  # the WebSocket ended: the server writes nothing more on it
