"""The rerun web viewer for recordings, reached only through the dashboard: the matching ``rerun``
binary (of the installed rerun-sdk) serves its viewer on 127.0.0.1 only, and the mount
``/autolab/viewer/`` passes GET requests to it for viewers of the lab. The viewer then loads a
recording from the dashboard's own recording.rrd route (same origin, the viewer's session), so
no second port is open to the lab and no recording leaves without the dashboard's auth."""

from __future__ import annotations

import http.client
import os
import signal
import socket
import subprocess
import threading
import time
from pathlib import Path

from flask import Blueprint, Response, request

import rerun_cli  # the rerun-sdk wheel's binary, the viewer of the SDK's own version

from dashboard.api import NotFound, Unavailable, require

from . import children

BINARY = Path(rerun_cli.__file__).parent / "rerun"
PASSED_HEADERS = ("content-type", "content-length", "cache-control", "etag", "last-modified", "content-encoding")
START_TIMEOUT_S = 20


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


class Viewer:
    """One ``rerun --serve-web`` process, started on first use, that ends with the dashboard and
    not with the request that started it (children.py), in a session of its own (the binary can
    leave children: the whole group is ended on stop)."""

    def __init__(self, home: Path):
        self.home = home  # rerun's config (analytics off) lives in this HOME, not the user's
        self.port: int | None = None
        self._proc: subprocess.Popen | None = None
        self._lock = threading.Lock()

    def ensure(self) -> int:
        with self._lock:
            if self._proc is not None and self._proc.poll() is None:
                return self.port
            try:
                self._start_locked()
            except (OSError, subprocess.SubprocessError) as exc:
                self._stop_locked()
                raise RuntimeError(f"the rerun web viewer cannot run: {exc}") from exc
            except RuntimeError:
                self._stop_locked()
                raise
            return self.port

    def _start_locked(self) -> None:
        self.home.mkdir(parents=True, exist_ok=True)
        env = {"HOME": str(self.home), "PATH": os.environ.get("PATH", "/usr/bin:/bin")}
        # a child like the viewer: it dies with the dashboard even while the dashboard waits here
        setting = children.start([str(BINARY), "analytics", "disable"], env=env, stdout=subprocess.DEVNULL,
                                 stderr=subprocess.DEVNULL)
        try:
            setting.wait(timeout=60)
        except subprocess.TimeoutExpired:
            setting.kill()
            setting.wait()
            raise
        self.port = free_port()
        # a URL argument makes it serve the viewer only (no gRPC server); the page says what to open
        self._proc = children.start(
            [str(BINARY), "--serve-web", "--bind", "127.0.0.1", "--web-viewer-port", str(self.port),
             "http://127.0.0.1:1/none.rrd"], env=env, cwd=self.home, stdout=subprocess.DEVNULL,
            stderr=subprocess.DEVNULL, start_new_session=True)
        deadline = time.monotonic() + START_TIMEOUT_S
        while time.monotonic() < deadline and self._proc.poll() is None:
            try:
                socket.create_connection(("127.0.0.1", self.port), timeout=0.5).close()
                return
            except OSError:
                time.sleep(0.1)
        raise RuntimeError(f"the rerun web viewer did not start (exit code {self._proc.poll()})")

    def stop(self) -> None:
        with self._lock:
            self._stop_locked()

    def _stop_locked(self) -> None:
        proc, self._proc = self._proc, None
        if proc is None or proc.poll() is not None:
            return
        try:
            os.killpg(proc.pid, signal.SIGTERM)
            proc.wait(timeout=5)
        except (ProcessLookupError, subprocess.TimeoutExpired):
            try:
                os.killpg(proc.pid, signal.SIGKILL)
                proc.wait(timeout=5)
            except (ProcessLookupError, subprocess.TimeoutExpired):
                pass


def create_mount(viewer: Viewer, permission: str) -> Blueprint:
    mount = Blueprint("autolab_mount", __name__)

    @mount.route("/viewer/", defaults={"subpath": ""}, methods=["GET", "HEAD"])
    @mount.route("/viewer/<path:subpath>", methods=["GET", "HEAD"])
    @require(permission)
    def viewer_files(subpath: str):
        if ".." in subpath.split("/"):
            raise NotFound(f"no viewer file {subpath!r}")
        try:
            port = viewer.ensure()
        except (RuntimeError, OSError) as exc:
            raise Unavailable(f"the recording viewer is not available: {exc}") from exc
        conn = http.client.HTTPConnection("127.0.0.1", port, timeout=30)
        try:
            conn.request(request.method, "/" + subpath)  # the viewer's own files only: no query, no cookies
            upstream = conn.getresponse()
            body = upstream.read()
        except (OSError, http.client.HTTPException) as exc:
            raise Unavailable(f"the recording viewer does not answer: {exc}") from exc
        finally:
            conn.close()
        if upstream.status == 404:
            raise NotFound(f"no viewer file {subpath!r}")
        headers = [(k, v) for k, v in upstream.getheaders() if k.lower() in PASSED_HEADERS]
        return Response(body if request.method == "GET" else b"", status=upstream.status, headers=headers)

    return mount

