"""Helpers of the LTI tests: a real dashboard process with the LTI package and a small LTI
platform of ours (lti_platform.py), registered with the real ``dashboard lti add-platform``."""

from __future__ import annotations

import os
import re
import shutil
import sqlite3
import subprocess
import sys
from pathlib import Path

import requests
from helpers import PASSWORD, ROOT, cli
from lti_platform import Platform
from servers import LiveServer

EXERCISES = ROOT / "tests" / "data" / "lti" / "exercises"


def dashboard_cli(server: LiveServer, *args: str) -> subprocess.CompletedProcess:
    """The real console script against the running server's installation (its port, so the
    URLs it prints are the server's)."""
    return subprocess.run([str(Path(sys.executable).parent / "dashboard"), *args, "--data-dir", str(server.data_dir)],
                          capture_output=True, text=True, timeout=60,
                          env={**os.environ, "DASHBOARD_PORT": str(server.port)})


class Lti:
    def __init__(self, server: LiveServer, platform: Platform):
        self.server, self.platform = server, platform
        self.baseline: set[str] = set()
        self.cookies: dict[str, str] = {}  # what a browser keeps from the tool's login responses

    def reset(self) -> None:
        """Between tests (one server and platform per module, for time): the platform's test
        switches off, its records empty, and the accounts that exist now are the baseline."""
        p = self.platform
        p.overrides, p.sign_key = {}, None
        p.scores.clear()
        p.deep_link_responses.clear()
        self.baseline = set(self.all_accounts())
        self.cookies.clear()

    def all_accounts(self) -> list[str]:
        with sqlite3.connect(self.server.data_dir / "dashboard.db") as conn:
            return [r[0] for r in conn.execute("SELECT name FROM users WHERE name LIKE 'lti-%'")]

    def accounts(self) -> list[str]:
        """Learner accounts made during this test."""
        return sorted(set(self.all_accounts()) - self.baseline)

    def start_login(self, **kw) -> requests.Response:
        """The course's link to the tool's login initiation, top-level: the state cookie is kept."""
        resp = requests.get(self.platform.login_start_url(**kw), allow_redirects=False, timeout=10)
        assert resp.status_code == 302, resp.text
        self.cookies.update(resp.cookies.get_dict())
        return resp

    def authenticate(self, login: requests.Response) -> dict:
        """The platform's answer to the tool's authentication request: the form to post back."""
        page = requests.get(login.headers["Location"], timeout=10)
        assert page.status_code == 200, page.text
        fields = dict(re.findall(r'name="(id_token|state)" value="([^"]+)"', page.text))
        action = re.search(r'action="([^"]+)"', page.text).group(1)
        assert action == self.platform.tool_launch_url
        return fields

    def launch(self, fields: dict, cookies: bool = True) -> requests.Response:
        """The platform's form post to the launch URL; with the login's cookies, as a browser sends
        them (requests' own jar would not send a Secure cookie over http)."""
        headers = {"Origin": self.platform.url, "Sec-Fetch-Site": "cross-site"}
        if cookies and self.cookies:
            headers["Cookie"] = "; ".join(f"{k}={v}" for k, v in self.cookies.items())
        return requests.post(self.platform.tool_launch_url, data=fields, timeout=30, headers=headers)


def create_role(server: LiveServer, name: str, permissions: list[str]) -> None:
    """A role of the admin's making (as on the roles page), through the real REST API."""
    done = cli("users", "add", "course-admin", "--role", "admin", data_dir=server.data_dir, input=PASSWORD + "\n")
    assert done.returncode == 0, done.stderr
    token = cli("tokens", "create", "--user", "course-admin", data_dir=server.data_dir).stdout.strip().splitlines()[-1]
    headers = {"Authorization": f"Bearer {token}"}
    made = requests.post(f"{server.url}/api/core/roles", json={"name": name}, headers=headers, timeout=10)
    assert made.status_code == 201, made.text
    put = requests.put(f"{server.url}/api/core/roles/{name}/permissions", json={"permissions": permissions},
                       headers=headers, timeout=10)
    assert put.status_code == 200, put.text


def start_world(tmp_path_factory, platform: Platform, learner_role: str = "viewer", settings: str = "",
                server_args: tuple[str, ...] = (), learner_permissions: list[str] | None = None):
    """A dashboard (``server_args``: e.g. the robots it links) with the test exercises and the
    platform registered; ``learner_permissions``: ``learner_role`` is first made with them."""
    data_dir = tmp_path_factory.mktemp("lti") / "dashboard"
    shutil.copytree(EXERCISES, data_dir / "package-data" / "lti" / "exercises")
    if settings:
        (data_dir / "settings.toml").write_text(settings)
    server = LiveServer(data_dir, *server_args)
    try:
        if learner_permissions is not None:
            create_role(server, learner_role, learner_permissions)
        done = dashboard_cli(server, "lti", "add-platform", "--issuer", platform.url, "--client-id", platform.client_id,
                             "--deployment-id", platform.deployment_id, "--auth-login-url", f"{platform.url}/auth",
                             "--auth-token-url", f"{platform.url}/token", "--jwks-url", f"{platform.url}/jwks.json",
                             "--learner-role", learner_role)
        assert done.returncode == 0, done.stderr
        urls = dict(line.split("=", 1) for line in done.stdout.splitlines())
        assert urls == {"login_url": f"{server.url}/lti/login", "launch_url": f"{server.url}/lti/launch",
                        "jwks_url": f"{server.url}/lti/jwks.json"}
        assert list(urls) == ["login_url", "launch_url", "jwks_url"]
        platform.tool_login_url, platform.tool_launch_url, platform.tool_jwks_url = (
            urls["login_url"], urls["launch_url"], urls["jwks_url"])
    except BaseException:
        server.stop()
        platform.stop()
        raise
    return Lti(server, platform)
