"""The IDE page in real Chromium: real code-server through the dashboard's proxy and login (the
desktop's browser test, sized to the viewer, is tests/ide/test_desktop_browser.py)."""

from __future__ import annotations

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
