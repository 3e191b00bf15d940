"""The IDE gateway with the local runner: real service processes behind the real proxy."""

from __future__ import annotations

import json
import os
import signal
import sqlite3
import time

import psutil
import pytest
import requests
import websocket
from ide_support import assert_echoes
from helpers import wait_for

from servers import LiveServer


def test_http_reaches_the_service_without_the_dashboards_credentials(gateway):
    gw = gateway()
    dev = gw.session("dev")
    svc = gw.start(dev, "echo")
    assert svc["url"] == "/ide/echo/" and svc["runner"] == "local"
    dev.cookies.set("their_cookie", "kept")
    got = dev.get(gw.url + "/ide/echo/some/file.js?x=1", headers={"Authorization": "Bearer rdt_not_forwarded"}).json()
    assert got["path"] == "/some/file.js?x=1" and got["service"] == "echo"
    headers = {k.lower(): v for k, v in got["headers"].items()}
    assert "rd_session" not in headers.get("cookie", "") and "their_cookie=kept" in headers["cookie"]
    assert "authorization" not in headers
    # a service that redirects to its own root lands under the proxy prefix
    resp = dev.get(gw.url + "/ide/echo/redirect", allow_redirects=False)
    assert resp.status_code == 302 and resp.headers["Location"] == "/ide/echo/landed"
    # it cannot set the dashboard's session cookie
    resp = dev.get(gw.url + "/ide/echo/set-cookie")
    assert "svc=1" in resp.headers["Set-Cookie"] and "rd_session=evil" not in resp.headers["Set-Cookie"]
    # writes are accepted from the dashboard's own origin only
    same = dev.post(gw.url + "/ide/echo/save", data="hello", headers={"Origin": gw.url})
    assert same.status_code == 200 and same.json()["body"] == "hello"
    cross = dev.post(gw.url + "/ide/echo/save", data="x", headers={"Origin": "http://evil.example"})
    assert cross.status_code == 403


def test_websocket_echo_through_the_proxy(gateway):
    gw = gateway()
    dev = gw.session("dev")
    gw.start(dev, "echo")
    ws = gw.ws(dev, "echo", subprotocols=["binary"])
    assert ws.getsubprotocol() == "binary"  # negotiated with the service, not by the proxy
    assert_echoes(ws, 100_000)
    ws.close()
    with pytest.raises(websocket.WebSocketBadStatusException) as refused:
        gw.ws(dev, "echo", origin="http://evil.example")
    assert refused.value.status_code == 403


def test_viewer_and_operator_cannot_start_or_reach_a_service(gateway):
    gw = gateway()
    dev = gw.session("dev")
    gw.start(dev, "echo")
    gw.start(dev, "board")  # shared: anyone with ide.desktop reaches the same one
    val, op = gw.session("val"), gw.session("op")
    assert val.get(gw.url + "/api/ide/services").status_code == 403
    assert val.post(gw.url + "/api/ide/services/echo/start").status_code == 403
    assert op.post(gw.url + "/api/ide/services/echo/start").status_code == 403  # no ide.code
    assert set(gw.services(op)) == {"desktop", "board", "exercise-desktop"}  # the ide.desktop ones (lti's too)
    for s in (val, op):
        assert s.get(gw.url + "/ide/echo/").status_code == 403
        with pytest.raises(websocket.WebSocketBadStatusException) as refused:
            gw.ws(s, "echo")
        assert refused.value.status_code == 403
    assert val.get(gw.url + "/ide/board/").status_code == 403
    assert op.get(gw.url + "/ide/board/").json()["service"] == "board"
    anonymous = requests.get(gw.url + "/ide/echo/", timeout=5, allow_redirects=False)
    assert anonymous.status_code == 302 and "/login" in anonymous.headers["Location"]  # a browser logs in first
    assert requests.get(gw.url + "/ide/echo/", headers={"Accept": "application/json"}, timeout=5).status_code == 401
    assert requests.get(gw.url + "/ide/nonexistent/", timeout=5).status_code == 404


def test_instances_are_per_user_unless_shared(gateway):
    gw = gateway()
    dev, dev2 = gw.session("dev"), gw.session("dev2")
    gw.start(dev, "echo")
    assert dev2.get(gw.url + "/ide/echo/").status_code == 503  # dev2 has none running
    assert gw.services(dev2)["echo"]["state"] == "stopped"
    gw.start(dev2, "echo")
    gw.start(dev, "board")
    assert gw.services(dev2)["board"]["state"] == "ready"
    records = json.loads((gw.server.data_dir / "package-data" / "ide" / "local-instances.json").read_text())
    owners = sorted((r["service"], r["owner"]) for r in records.values())
    assert owners == [("board", None), ("echo", "dev"), ("echo", "dev2")]
    assert dev2.post(gw.url + "/api/ide/services/echo/stop").json()["state"] == "stopped"
    assert dev.get(gw.url + "/ide/echo/").status_code == 200


@pytest.mark.parametrize("ending", ["logout", "expiry"])
def test_an_ended_session_loses_http_and_an_open_websocket_at_once(gateway, ending):
    gw = gateway()
    dev = gw.session("dev")
    gw.start(dev, "echo")
    ws = gw.ws(dev, "echo")
    ws.send("still here")
    assert ws.recv() == "still here"
    other_tab = gw.session("dev")  # the same user elsewhere keeps access
    if ending == "logout":
        assert dev.post(gw.url + "/logout", allow_redirects=False).status_code in (302, 303)
    else:  # the first session's lifetime runs out (in the real database file)
        with sqlite3.connect(gw.server.data_dir / "dashboard.db") as db:
            newest = db.execute("SELECT id FROM sessions ORDER BY created_at DESC LIMIT 1").fetchone()[0]
            assert db.execute("UPDATE sessions SET expires_at = 0 WHERE id != ?", (newest,)).rowcount == 1
    t0 = time.monotonic()
    ws.settimeout(3)
    with pytest.raises((websocket.WebSocketConnectionClosedException, ConnectionError, OSError)):
        while True:
            ws.recv()  # some versions return '' on a close frame; read until the socket ends
            if not ws.connected:
                raise websocket.WebSocketConnectionClosedException("closed")
    assert time.monotonic() - t0 < 1.5
    assert dev.get(gw.url + "/ide/echo/").status_code == 401
    assert other_tab.get(gw.url + "/ide/echo/").status_code == 200  # the instance is the user's, not the session's


def test_start_problems_are_explained(gateway):
    gw = gateway(settings="[packages.ide]\nmax_instances = 1\n")
    dev = gw.session("dev")
    resp = dev.post(gw.url + "/api/ide/services/needs_tool/start")
    assert resp.status_code == 503 and "apt-get install no-such-ide-tool" in resp.json()["error"]["message"]
    assert gw.services(dev)["needs_tool"]["problems"] == [
        "no-such-ide-tool is not installed: apt-get install no-such-ide-tool"]
    gw.start(dev, "crashy", ready=False)
    assert wait_for(lambda: gw.services(dev)["crashy"]["state"] == "failed", 20, 0.1)
    assert "cannot open the workspace" in gw.services(dev)["crashy"]["error"]
    logs = dev.get(gw.url + "/api/ide/services/crashy/logs").json()["text"]
    assert "cannot open the workspace" in logs and "starting:" in logs
    gw.start(dev, "echo")
    limited = dev.post(gw.url + "/api/ide/services/board/start")
    assert limited.status_code == 429 and "limit is 1" in limited.json()["error"]["message"]


def test_starting_needs_a_recent_login(gateway):
    gw = gateway(settings="[packages.core]\nreauth_minutes = 1\n")
    dev = gw.session("dev")
    gw.start(dev, "echo")
    with sqlite3.connect(gw.server.data_dir / "dashboard.db") as db:  # the login is now an hour old
        db.execute("UPDATE sessions SET auth_at = auth_at - 3600")
    refused = dev.post(gw.url + "/api/ide/services/echo/restart")
    assert refused.status_code == 401 and refused.json()["error"]["code"] == "reauth_required"
    assert dev.get(gw.url + "/ide/echo/").status_code == 200  # the open editor keeps working


def test_idle_services_are_stopped(gateway):
    gw = gateway(settings="[packages.ide]\nidle_minutes = 0.02\n")
    dev = gw.session("dev")
    gw.start(dev, "echo")
    ws = gw.ws(dev, "echo")
    time.sleep(3.5)  # an open WebSocket counts as use
    assert gw.services(dev)["echo"]["state"] == "ready"
    ws.close()
    assert wait_for(lambda: gw.services(dev)["echo"]["state"] == "stopped", 10, 0.2)
    assert "stopping idle IDE service echo" in gw.log_text()


def test_a_restarted_dashboard_stops_what_a_crashed_one_left(gateway, tmp_path):
    gw = gateway()
    dev = gw.session("dev")
    gw.start(dev, "echo")
    records = json.loads((gw.server.data_dir / "package-data" / "ide" / "local-instances.json").read_text())
    (pid, _created), = next(iter(records.values()))["groups"]
    os.killpg(gw.server.proc.pid, signal.SIGKILL)  # the dashboard dies without cleaning up
    gw.server.proc.wait(5)
    assert psutil.pid_exists(pid)
    again = LiveServer(gw.server.data_dir)
    try:
        assert wait_for(lambda: not psutil.pid_exists(pid) or psutil.Process(pid).status() == psutil.STATUS_ZOMBIE, 10)
        assert wait_for(lambda: "stopped a leftover IDE service" in "\n".join(again.lines), 5)
    finally:
        again.stop()


def test_stopping_the_dashboard_stops_its_services(gateway):
    gw = gateway()
    dev = gw.session("dev")
    gw.start(dev, "echo")
    records = json.loads((gw.server.data_dir / "package-data" / "ide" / "local-instances.json").read_text())
    (pid, _created), = next(iter(records.values()))["groups"]
    gw.server.stop()
    assert wait_for(lambda: not psutil.pid_exists(pid) or psutil.Process(pid).status() == psutil.STATUS_ZOMBIE, 10)


def _raw_request(gw, s, target: bytes, method: bytes = b"GET", headers: bytes = b"", body: bytes = b""):
    """One request written byte for byte on a socket (no client library re-quotes the target)."""
    import http.client
    import socket

    with socket.create_connection((gw.server.host, gw.server.port), timeout=10) as sock:
        sock.sendall(method + b" " + target + b" HTTP/1.1\r\nHost: " + gw.url[7:].encode()
                     + b"\r\nCookie: " + gw.cookie_header(s).encode() + b"\r\nAccept: application/json\r\n"
                     + b"Origin: " + gw.url.encode() + b"\r\nConnection: close\r\n" + headers + b"\r\n" + body)
        resp = http.client.HTTPResponse(sock)
        resp.begin()
        return resp.status, resp.read()


@pytest.mark.parametrize("sent, received", [
    (b"My%20Notebook.ipynb", "/My%20Notebook.ipynb"),
    (b"caf%C3%A9", "/caf%C3%A9"),
    (b"nul%00byte", "/nul%00byte"),
    (b"dir%2Fname/x%2fy", "/dir%2Fname/x%2fy"),  # an encoded slash stays encoded, in either case
    (b"q?a=b%20c&d=%2F&e", "/q?a=b%20c&d=%2F&e"),
])
def test_encoded_paths_reach_the_service_as_sent(gateway, sent, received):
    gw = gateway()
    dev = gw.session("dev")
    gw.start(dev, "echo")
    status, body = _raw_request(gw, dev, b"/ide/echo/" + sent)
    assert status == 200, body
    assert json.loads(body)["path"] == received


def test_uploads_are_whole_or_refused_and_forwarding_headers_are_the_proxys(gateway):
    gw = gateway()
    dev = gw.session("dev")
    gw.start(dev, "echo")

    def chunked(data: bytes, piece: int = 100_000) -> bytes:
        parts = [b"%x\r\n%s\r\n" % (len(data[i:i + piece]), data[i:i + piece]) for i in range(0, len(data), piece)]
        return b"".join(parts) + b"0\r\n\r\n"

    small = b"x" * 300_000
    status, body = _raw_request(gw, dev, b"/ide/echo/save", b"POST", b"Transfer-Encoding: chunked\r\n", chunked(small))
    assert status == 200 and json.loads(body)["body"] == small.decode()
    big = b"y" * (2 * 1024 * 1024)  # over max_request_bytes (1 MiB): never delivered cut short
    status, body = _raw_request(gw, dev, b"/ide/echo/save", b"POST", b"Transfer-Encoding: chunked\r\n", chunked(big))
    assert status == 413 and b"larger than the limit" in body
    # The client's own X-Forwarded-For is not believed: the service is told the real peer.
    got = dev.get(gw.url + "/ide/echo/who", headers={"X-Forwarded-For": "203.0.113.9", "Forwarded": "for=1.2.3.4"}).json()
    headers = {k.lower(): v for k, v in got["headers"].items()}
    assert headers["x-forwarded-for"] == "127.0.0.1" and "forwarded" not in headers
