"""Fixtures for the IDE gateway: a live dashboard with the echo services, users who log in."""

from __future__ import annotations


from pathlib import Path

import pytest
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

    def cookie_header(self, s) -> str:
        return "; ".join(f"{c.name}={c.value}" for c in s.cookies)

    def log_text(self) -> str:
        return "\n".join(self.server.lines)


@pytest.fixture
def gateway(live_server):
    def _start(settings: str = "", **kw):
        return Gateway(live_server(packages=[ECHO_IDE], settings=settings, **kw))

    return _start


