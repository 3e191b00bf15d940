"""`dashboard serve` on its production server (gunicorn, gthread), as a real process: a start
without the development server's warnings, request limits that refuse and keep serving, and
both camera fast paths (MJPEG on the raw socket, Socket.IO frames written directly)."""

from __future__ import annotations

import time

import psutil
import requests
from helpers import wait_for
from serving_support import Watcher, first_mjpeg_part, raw_request, viewer_token

DEV_WARNINGS = ("Werkzeug appears to be used in a production deployment", "This is a development server",
                "Do not use it in a production deployment")


def test_a_normal_start_is_gunicorn_with_one_worker_and_no_development_server(live_server):
    server = live_server()
    log = "\n".join(server.lines)
    assert "Using worker: dashboard.gunicorn_worker.HeadFirstThreadWorker" in log and "Listening at: http://127.0.0.1:" in log, log
    assert not any(w in log for w in DEV_WARNINGS), log
    assert len(psutil.Process(server.proc.pid).children()) == 1  # one worker: the sessions live in it
    assert requests.get(server.url + "/login", timeout=5).status_code == 200


def test_the_worker_freezes_its_start_up_objects_for_the_garbage_collector(live_server):
    """So that a full collection does not pause a drive command for tens of ms (bench/RESULTS.md)."""
    server = live_server()
    token = viewer_token(server)
    health = requests.get(server.url + "/api/diagnostics/health", headers={"Authorization": f"Bearer {token}"},
                          timeout=10)
    assert health.status_code == 200, health.text
    assert health.json()["dashboard"]["process"]["gc_frozen"] > 10_000  # the app's modules, routes and schemas


def test_dev_is_werkzeug_and_says_it_is_for_development(live_server):
    server = live_server("--dev")
    log = "\n".join(server.lines)
    assert "development server (--dev)" in log and "gthread" not in log, log
    assert requests.get(server.url + "/login", timeout=5).status_code == 200


def test_oversized_requests_are_refused_and_the_server_goes_on(live_server):
    server = live_server("--limit-request-field-size", "4096", "--max-request-bytes", "65536")
    too_long_line = b"GET /" + b"a" * 5000 + b" HTTP/1.1\r\nHost: x\r\n\r\n"
    assert raw_request(server, too_long_line).startswith(b"HTTP/1.1 414")
    big_field = b"GET / HTTP/1.1\r\nHost: x\r\nX-Big: " + b"a" * 5000 + b"\r\n\r\n"
    assert raw_request(server, big_field).startswith(b"HTTP/1.1 431")
    many_fields = b"GET / HTTP/1.1\r\nHost: x\r\n" + b"".join(b"X-%d: 1\r\n" % i for i in range(150)) + b"\r\n"
    assert raw_request(server, many_fields).startswith(b"HTTP/1.1 431")
    big_body = requests.post(server.url + "/login", data=b"a" * 100_000, timeout=10,
                             headers={"Content-Type": "application/x-www-form-urlencoded"})
    assert big_body.status_code == 413
    for _ in range(3):
        assert requests.get(server.url + "/healthz", timeout=5).status_code == 200
    assert not any("Traceback" in line for line in server.lines), "\n".join(server.lines)


def test_both_camera_fast_paths_under_gunicorn(live_server, agent):
    server = live_server("--robot", agent.address, "--robot-token-file", str(agent.token_file))
    token = viewer_token(server)
    jpeg = first_mjpeg_part(server, token, timeout=15)  # the fan-out wrote the viewer's socket
    assert len(jpeg) > 1000
    watchers = [Watcher(server, token) for _ in range(3)]
    for w in watchers:
        # the connection went through the direct writes' WebSocket class (gunicorn.socket wrapped)
        assert "permessage-deflate" not in w.handshake_headers.get("sec-websocket-extensions", "")
    time.sleep(2.0)
    counts = [len(w.frames) for w in watchers]
    for w in watchers:
        assert len(w.frames) >= 30, counts  # about 30 fps over 2 s, on a loaded machine
        seqs = [f["seq"] for f in w.frames]
        assert seqs == sorted(seqs) and len(set(seqs)) == len(seqs)
        assert all(f["data"][:2] == b"\xff\xd8" and f["data"][-2:] == b"\xff\xd9" for f in w.frames)
    for w in watchers:
        w.close()
    assert wait_for(lambda: requests.get(server.url + "/healthz", timeout=5).ok, 5)
    log = "\n".join(server.lines)
    assert "Traceback" not in log and "Error handling request" not in log, log


def test_gunicorn_trusts_no_forwarded_header_itself(live_server):
    """A client on loopback saying X-Forwarded-Proto: https does not make the request secure:
    only the dashboard's proxy_fix setting decides (gunicorn would trust 127.0.0.1 by default)."""
    server = live_server()
    page = requests.get(server.url + "/login", headers={"X-Forwarded-Proto": "https", "X-Forwarded-Ssl": "on"},
                        timeout=5)
    assert page.status_code == 200
    cookies = page.headers.get("Set-Cookie", "")
    assert cookies and "secure" not in cookies.lower(), cookies
    assert "Strict-Transport-Security" not in page.headers


def test_server_settings_out_of_range_are_refused_before_anything_starts(tmp_path):
    from helpers import cli

    for option, value in (("--keepalive", "0"), ("--limit-request-line", "9000"), ("--limit-request-fields", "40000")):
        result = cli("serve", option, value, data_dir=tmp_path)
        assert result.returncode == 2 and f"Invalid value for '{option}'" in result.stderr, (option, result.stderr)
        assert not any(tmp_path.iterdir())  # nothing created
