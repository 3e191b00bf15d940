"""The IDE page in real Chromium: the VNC desktop (real Xvfb, x11vnc, websockify and noVNC from
Debian, local runner) and real code-server, both through the dashboard's proxy and login."""

from __future__ import annotations

import shutil

import pytest
from helpers import ROOT
from ui import add_user, ui_login

pytestmark = pytest.mark.e2e
CODE_SERVER = ROOT / ".tools" / "code-server" / "bin" / "code-server"


def start_from_the_page(page, server, service: str, timeout_ms: int = 60_000):
    page.goto(server.url + "/ide/launch")
    card = page.locator(f'section.ide-service[data-service="{service}"]')
    card.locator(".ide-start").click()
    page.wait_for_selector(f'section.ide-service[data-service="{service}"][data-state="ready"]', timeout=timeout_ms)
    return card


def test_the_desktop_opens_through_the_proxy_and_noVNC_connects(live_server, new_page):
    for program in ("Xvfb", "x11vnc", "websockify"):
        assert shutil.which(program), f"{program} is missing: run `make test` (it installs it as root)"
    server = live_server(packages=())
    add_user(server, "dev", "developer")
    w = new_page()
    ui_login(w.page, server, "dev")
    card = start_from_the_page(w.page, server, "desktop")
    assert card.locator(".ide-state").inner_text() == "ready"
    with w.context.expect_page() as opened:
        card.locator(".ide-open").click()
    vnc = opened.value
    assert "/ide/desktop/vnc.html" in vnc.url
    # noVNC marks the document connected once the RFB handshake over the proxied WebSocket is done
    vnc.wait_for_function("document.documentElement.classList.contains('noVNC_connected')", timeout=20_000)
    size = vnc.evaluate("(() => { const c = document.querySelector('#noVNC_container canvas');"
                        " return [c.width, c.height]; })()")
    assert size == [1280, 800]  # the Xvfb screen the desktop service declares
    # stopping it from the page ends the session in the other tab
    card.locator(".ide-stop").click()
    w.page.wait_for_selector('section.ide-service[data-service="desktop"][data-state="stopped"]')
    vnc.wait_for_function("!document.documentElement.classList.contains('noVNC_connected')", timeout=10_000)


def test_code_server_workbench_loads_through_the_proxy(live_server, new_page):
    assert CODE_SERVER.exists(), "code-server is missing: run `make test` (it installs it into .tools/)"
    server = live_server(packages=(), settings=f'[packages.ide]\nprograms = {{ code-server = "{CODE_SERVER}" }}\n')
    add_user(server, "dev", "developer")
    (server.data_dir / "package-data" / "ide" / "workspaces" / "dev").mkdir(parents=True)
    (server.data_dir / "package-data" / "ide" / "workspaces" / "dev" / "exercise.py").write_text("print('hi')\n")
    w = new_page()
    ui_login(w.page, server, "dev")
    card = start_from_the_page(w.page, server, "code", timeout_ms=90_000)
    with w.context.expect_page() as opened:
        card.locator(".ide-open").click()
    code = opened.value
    code.wait_for_selector(".monaco-workbench", timeout=60_000)
    # the explorer shows the user's workspace, so the editor's WebSocket to its server works
    code.wait_for_selector("text=exercise.py", timeout=60_000)
    assert code.url.startswith(server.url + "/ide/code/")
