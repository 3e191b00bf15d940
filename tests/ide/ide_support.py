"""Helpers for the IDE gateway tests: acting as users of a live dashboard, the echo services,
the WebSocket echo check, and a local image for the Docker engine."""

from __future__ import annotations

import io
import os
import subprocess
import tarfile
from pathlib import Path

import requests
from helpers import PASSWORD, cli, csrf_from, wait_for

ECHO_IDE = Path(__file__).resolve().parent.parent / "data" / "ide" / "echo_ide"
USERS = [("dev", "developer"), ("dev2", "developer"), ("op", "operator"), ("val", "viewer")]


class Gateway:
    """A running dashboard and helpers to act as its users."""

    def __init__(self, server):
        self.server = server
        self.url = server.url
        for name, role in USERS:
            assert cli("users", "add", name, "--role", role, data_dir=server.data_dir,
                       input=PASSWORD + "\n").returncode == 0

    def session(self, name: str) -> requests.Session:
        s = requests.Session()
        page = s.get(self.url + "/login", timeout=10).text
        resp = s.post(self.url + "/login", data={"username": name, "password": PASSWORD,
                                                 "csrf_token": csrf_from(page)}, allow_redirects=False, timeout=10)
        assert resp.status_code == 302, resp.text
        s.headers["X-CSRFToken"] = csrf_from(s.get(self.url + "/", timeout=10).text)
        s.headers["Accept"] = "application/json"
        return s

    def services(self, s) -> dict:
        resp = s.get(self.url + "/api/ide/services", timeout=10)
        resp.raise_for_status()
        return {svc["id"]: svc for svc in resp.json()}

    def start(self, s, service: str, ready: bool = True) -> dict:
        resp = s.post(f"{self.url}/api/ide/services/{service}/start", timeout=10)
        assert resp.status_code == 202, resp.text
        if ready:
            assert wait_for(lambda: self.services(s)[service]["state"] in ("ready", "failed"), 60, 0.1)
            assert self.services(s)[service]["state"] == "ready", self.services(s)[service]
        return self.services(s)[service]

    def ws(self, s, service: str, path: str = "ws", origin: str | None = None, **kw):
        """A WebSocket through the proxy with ``s``'s session cookie, from our origin by default."""
        import websocket

        return websocket.create_connection(f"ws://{self.url[7:]}/ide/{service}/{path}", timeout=5,
                                           cookie=self.cookie_header(s), origin=self.url if origin is None else origin, **kw)

    def cookie_header(self, s) -> str:
        return "; ".join(f"{c.name}={c.value}" for c in s.cookies)

    def log_text(self) -> str:
        return "\n".join(self.server.lines)


def assert_echoes(ws, binary_size: int) -> None:
    """The echo service sends back text as text and binary as binary, byte for byte."""
    ws.send("from the browser")
    assert ws.recv() == "from the browser"
    blob = os.urandom(binary_size)
    ws.send_binary(blob)
    assert ws.recv() == blob


TEST_IMAGE = "rd-test/host-python:latest"


def rootfs_tar() -> bytes:
    """A rootfs with no programs of its own: the host's /usr is mounted read-only at run time
    (no registry is reachable here, and the host's Python runs the test service)."""
    buf = io.BytesIO()
    with tarfile.open(fileobj=buf, mode="w") as tar:
        for name, target in [("bin", "usr/bin"), ("sbin", "usr/sbin"), ("lib", "usr/lib"), ("lib64", "usr/lib64")]:
            info = tarfile.TarInfo(name)
            info.type, info.linkname = tarfile.SYMTYPE, target
            tar.addfile(info)
        for name, mode in [("usr", 0o755), ("tmp", 0o1777), ("etc", 0o755), ("proc", 0o555), ("sys", 0o555),
                           ("dev", 0o755), ("workspace", 0o755), ("instance", 0o755)]:
            info = tarfile.TarInfo(name)
            info.type, info.mode = tarfile.DIRTYPE, mode
            tar.addfile(info)
        for name, text in [("etc/passwd", "root:x:0:0:root:/root:/bin/sh\n"), ("etc/group", "root:x:0:\n")]:
            data = text.encode()
            info = tarfile.TarInfo(name)
            info.size = len(data)
            tar.addfile(info, io.BytesIO(data))
    return buf.getvalue()


def unmount_below(folder: Path) -> None:
    points = [line.split()[1] for line in Path("/proc/mounts").read_text().splitlines()
              if line.split()[1].startswith(str(folder) + "/")]
    for point in sorted(points, key=len, reverse=True):
        subprocess.run(["umount", point], capture_output=True)


def pings(client) -> bool:
    try:
        return client.ping()
    except Exception:
        return False


def docker_settings(host: str, image: str = TEST_IMAGE) -> str:
    return (f'[packages.ide]\nrunner = "docker"\ndocker_url = "{host}"\ndocker_image = "{image}"\n'
            'docker_mounts = ["/usr:/usr:ro", "/etc/ld.so.cache:/etc/ld.so.cache:ro"]\n')
