"""Shared fixtures: a real app on a real SQLite file in a temporary data dir, users per role."""

from __future__ import annotations

import ctypes
import shutil
import time
from pathlib import Path

import psutil
import pytest

from dashboard.app import create_app
from dashboard.auth import tokens, users
from dashboard.config import load_config
from dashboard.state import EXTENSION

from helpers import HELLO, PASSWORD, ROLES, csrf_from, login
from services import Postgres, missing_binaries


PR_SET_CHILD_SUBREAPER = 36


def pytest_configure(config):
    # Whatever a test starts and loses (a service a killed dashboard left behind) re-parents to
    # this process instead of init, so the check at the end of the suite sees it.
    ctypes.CDLL(None, use_errno=True).prctl(PR_SET_CHILD_SUBREAPER, 1, 0, 0, 0)


def _leftovers() -> list[psutil.Process]:
    alive = []
    for proc in psutil.Process().children(recursive=True):
        try:
            if proc.status() != psutil.STATUS_ZOMBIE:
                alive.append(proc)
        except psutil.NoSuchProcess:
            pass
    return alive


def pytest_sessionfinish(session, exitstatus):
    """No process may outlive the suite (dashboards, agents, IDE services, engines, browsers)."""
    deadline = time.monotonic() + 5
    while _leftovers() and time.monotonic() < deadline:
        time.sleep(0.1)
    left = _leftovers()
    if not left:
        return
    report = session.config.pluginmanager.get_plugin("terminalreporter")
    for proc in left:
        try:
            line = f"left running after the suite: pid {proc.pid} {' '.join(proc.cmdline())[:200]}"
            proc.kill()
        except psutil.Error:
            continue
        if report:
            report.write_line(line, red=True)
    session.exitstatus = pytest.ExitCode.TESTS_FAILED


@pytest.fixture
def make_app(tmp_path):
    made = []

    def _make(packages=(), **overrides):
        data_dir = overrides.pop("data_dir", tmp_path / "data")
        for folder in packages:  # folder packages live in <data_dir>/packages
            shutil.copytree(folder, Path(data_dir) / "packages" / Path(folder).name, dirs_exist_ok=True)
        config = load_config(data_dir, **overrides)
        app = create_app(config)
        app.config["TESTING"] = True
        made.append(app)
        return app

    yield _make
    for app in made:  # what packages started for it (the Autolab's rerun viewer, its runner) ends with it
        app.extensions[EXTENSION].registry.shutdown()


@pytest.fixture
def app(make_app):
    return make_app(packages=[HELLO])


@pytest.fixture
def st(app):
    return app.extensions[EXTENSION]


@pytest.fixture
def accounts(st):
    """One user per builtin role, and a token for each (name -> token)."""
    made = {}
    for role in ROLES:
        user = users.create_user(st.db, role, PASSWORD, role)
        secret, _ = tokens.create(st.db, user["id"], role, "test")
        made[role] = secret
    return made




@pytest.fixture
def logged_in(app, accounts):
    """A test client logged in as the given role, with its CSRF token: (client, csrf)."""

    def _login(role: str):
        client = app.test_client()
        resp = login(client, role)
        assert resp.status_code == 302, resp.get_data(as_text=True)
        csrf = csrf_from(client.get("/").get_data(as_text=True))
        return client, csrf

    return _login


@pytest.fixture
def accounts_for():
    """Users and tokens per role for an app made inside a test (make_app with options)."""

    def _make(app):
        st = app.extensions[EXTENSION]
        made = {}
        for role in ROLES:
            user = users.create_user(st.db, role, PASSWORD, role)
            made[role], _ = tokens.create(st.db, user["id"], role, "test")
        return made

    return _make


@pytest.fixture
def live_server(tmp_path):
    """A real dashboard process with the example package, on a free loopback port."""
    from servers import LiveServer

    started = []

    def _start(*args, packages=(HELLO,), settings: str = "", **kw):
        data_dir = tmp_path / f"live{len(started)}"
        for folder in packages:
            shutil.copytree(folder, data_dir / "packages" / Path(folder).name)
        if settings:
            data_dir.mkdir(parents=True, exist_ok=True)
            (data_dir / "settings.toml").write_text(settings)
        server = LiveServer(data_dir, *args, **kw)
        started.append(server)
        return server

    yield _start
    for server in started:
        server.stop()



@pytest.fixture
def agent(tmp_path):
    """A real simulated robot agent; ``agent.link()`` gives connected dashboard link clients."""
    from servers import AgentProcess

    from dashboard.robots.link import RobotLink

    proc = AgentProcess(tmp_path / "agent")
    links = []

    def link(token=None):
        client = RobotLink(proc.address, token or proc.token)
        client.subscribe("telemetry")
        client.start()
        links.append(client)
        return client

    proc.link = link
    yield proc
    for client in links:
        client.stop()
    proc.stop()


@pytest.fixture(scope="session")
def playwright():
    """One Playwright driver for the whole run: its sync API cannot be started twice in one
    thread, so every browser fixture (e2e, the LTI course page) launches from this one."""
    from playwright.sync_api import sync_playwright

    with sync_playwright() as p:
        yield p


CHROMIUM = shutil.which("chromium") or "/usr/bin/chromium"
CHROMIUM_ARGS = ["--headless", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
                 "--disable-background-networking", "--disable-component-update", "--disable-sync"]


@pytest.fixture(scope="session")
def browser(playwright):
    """Real Chromium (Debian's /usr/bin/chromium) driven by Playwright, never a downloaded
    browser: one for the whole run, shared by every browser test (e2e, IDE, fleet, Autolab)."""
    if not shutil.which("chromium"):
        pytest.fail("chromium is not installed: run `make test` (it installs Debian's chromium as root)")
    b = playwright.chromium.launch(executable_path=CHROMIUM, args=CHROMIUM_ARGS)
    yield b
    b.close()


class Watched:
    """A page that records console errors and uncaught exceptions."""

    def __init__(self, context):
        self.context = context
        self.page = context.new_page()
        self.errors: list[str] = []
        self.page.on("console", lambda m: self.errors.append(f"console: {m.text}") if m.type == "error" else None)
        self.page.on("pageerror", lambda e: self.errors.append(f"pageerror: {e}"))


@pytest.fixture
def new_page(browser):
    """``new_page(**context_options)``: a Watched page in a new browser context, closed after the test."""
    contexts = []

    def _new(**context_options):
        ctx = browser.new_context(**context_options)
        contexts.append(ctx)
        return Watched(ctx)

    yield _new
    for ctx in contexts:
        ctx.close()


# -- a real PostgreSQL per test module, and a new empty database of each kind per test ----------

@pytest.fixture(scope="module")
def postgres():
    missing = missing_binaries()
    if missing:
        pytest.fail(f"missing {', '.join(missing)}: run `make test` (it installs Debian's postgresql as root)")
    server = Postgres()
    yield server
    server.stop()


@pytest.fixture(params=["sqlite", "postgresql"])
def url(request, tmp_path):
    """A new, empty database of each kind."""
    if request.param == "sqlite":
        return f"sqlite:///{tmp_path / 'd.db'}"
    return request.getfixturevalue("postgres").new_database()
