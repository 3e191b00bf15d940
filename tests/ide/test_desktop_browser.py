"""The desktop in real Chromium, sized to the viewer: the IDE page starts it (TigerVNC's Xvnc,
the window manager and tools of desktop/session.py, websockify, and Debian's noVNC opened with
``resize=remote``, all through the dashboard's proxy and login, local runner). The X screen takes
the browser window's size, and takes it again when the window changes; the terminal and the
file manager stay on it. Closing the page ends its proxied WebSocket with no traceback in the
dashboard's log (it once logged ``ConnectionClosed: 1001`` from the proxy's ``ide-ws`` thread);
opened in the IDE page's own frame it takes the frame's size; stopping the desktop from the IDE
page disconnects that viewer."""

from __future__ import annotations

import os
import re
import shutil
import subprocess
import sys

import psutil
import pytest
from helpers import ROOT, wait_for
from ide_support import Gateway

sys.path.insert(0, str(ROOT / "tests" / "e2e"))
from ui import ui_login  # noqa: E402

pytestmark = [pytest.mark.e2e, pytest.mark.timeout(300)]  # a loaded 2-core machine
PROGRAMS = {"Xtigervnc": "tigervnc-standalone-server", "websockify": "websockify novnc", "xdpyinfo": "x11-utils",
            "xwininfo": "x11-utils", "openbox": "openbox", "xterm": "xterm", "pcmanfm": "pcmanfm"}
CONNECTED = "document.documentElement.classList.contains('noVNC_connected')"
CANVAS = "(() => { const c = document.querySelector('#noVNC_container canvas'); return [c.width, c.height]; })()"
VIEWPORT = "[document.getElementById('noVNC_container').clientWidth, document.getElementById('noVNC_container').clientHeight]"
FIRST, SECOND = {"width": 1000, "height": 640}, {"width": 760, "height": 900}  # neither is the 1280x800 it starts at


def _descendants(server) -> dict[str, list[str]]:
    """name -> command line, of the dashboard's processes (gunicorn's and the services')."""
    found = {}
    for proc in psutil.Process(server.proc.pid).children(recursive=True):
        try:
            found[proc.name()] = proc.cmdline()
        except psutil.NoSuchProcess:  # a short-lived one ended meanwhile
            pass
    return found


def _x(display: str, *argv: str) -> str:
    return subprocess.run(argv, capture_output=True, text=True, timeout=10,
                          env={**os.environ, "DISPLAY": display}).stdout


def _screen(display: str) -> list[int] | None:
    """The X screen's size in pixels, as X clients see it."""
    found = re.search(r"dimensions:\s+(\d+)x(\d+) pixels", _x(display, "xdpyinfo"))
    return [int(found[1]), int(found[2])] if found else None


def _shows(page_or_frame, expression: str) -> bool:
    """``expression`` is true in the page now. Asked from here, not with wait_for_function: the
    IDE page's frame starts as about:blank under the IDE page's CSP, which forbids the eval that
    Playwright's in-page polling uses; a navigation under way reads as false."""
    from playwright.sync_api import Error

    try:
        return bool(page_or_frame.evaluate(expression))
    except Error:
        return False


def _size_followed(vnc, display: str, want: list[int]) -> bool:
    """The X screen, and noVNC's picture of it, have the size of noVNC's view in the window."""
    return vnc.evaluate(VIEWPORT) == want and _screen(display) == want and vnc.evaluate(CANVAS) == want


def test_the_desktop_takes_the_viewers_size_follows_it_and_closes_cleanly(live_server, new_page):
    for program, package in PROGRAMS.items():
        assert shutil.which(program), f"{program} is missing: apt-get install {package} (make test installs it)"
    gateway = Gateway(live_server(packages=()))
    server, api = gateway.server, gateway.session("dev")
    w = new_page(viewport=FIRST)
    ui_login(w.page, server, "dev")
    w.page.goto(server.url + "/ide/launch")
    card = w.page.locator('section.ide-service[data-service="desktop"]')
    card.locator(".ide-start").click()
    w.page.wait_for_selector('section.ide-service[data-service="desktop"][data-state="ready"]', timeout=60_000)
    display = next(a for a in _descendants(server)["Xtigervnc"] if a.startswith(":"))

    with w.context.expect_page() as opened:
        card.locator(".ide-open").click()
    vnc = opened.value
    assert "/ide/desktop/vnc.html" in vnc.url and "resize=remote" in vnc.url
    # once in a clean-clone run noVNC did not connect within 30 s (both desktop tests, the only
    # time in ~12 runs; cause not found): one reload is a fresh attempt, not a looser check
    if not wait_for(lambda: _shows(vnc, CONNECTED), 30, 0.2):
        vnc.reload()
        assert wait_for(lambda: _shows(vnc, CONNECTED), 30, 0.2), "noVNC did not connect, twice"
    # noVNC asked for its view's size (the whole window) and the X screen took it
    assert vnc.evaluate(VIEWPORT) == [FIRST["width"], FIRST["height"]]
    assert wait_for(lambda: _size_followed(vnc, display, [FIRST["width"], FIRST["height"]]), 20, 0.2), \
        (vnc.evaluate(VIEWPORT), _screen(display), vnc.evaluate(CANVAS))
    # the viewer's window changes: the screen follows, and the window manager and the tools are still there
    vnc.set_viewport_size(SECOND)
    assert wait_for(lambda: _size_followed(vnc, display, [SECOND["width"], SECOND["height"]]), 20, 0.2), \
        (vnc.evaluate(VIEWPORT), _screen(display), vnc.evaluate(CANVAS))
    windows = lambda: _x(display, "xwininfo", "-root", "-tree").lower()  # noqa: E731
    assert wait_for(lambda: "xterm" in windows() and "pcmanfm" in windows(), 30, 0.5), windows()
    assert "openbox" in _descendants(server)
    assert vnc.evaluate(CONNECTED)

    # closing the page (the browser says "going away", 1001): the proxy's WebSocket ends quietly
    log = lambda: api.get(f"{server.url}/api/ide/services/desktop/logs", timeout=10).json()["text"]  # noqa: E731
    closed_before = log().count("closed: 127.0.0.1")
    vnc.close()
    assert wait_for(lambda: log().count("closed: 127.0.0.1") > closed_before, 20, 0.2), log()  # Xvnc saw it end
    w.page.wait_for_timeout(3000)  # the proxy's threads end within 2 s of the upstream closing

    # "Open here": the desktop in the IDE page's frame takes the frame's size (the page's width, 75 % of its height)
    card.locator(".ide-inline").click()
    frame = w.page.wait_for_selector(".ide-frame").content_frame()
    assert wait_for(lambda: _shows(frame, CONNECTED), 30, 0.2)
    inline = frame.evaluate(VIEWPORT)
    assert inline != [SECOND["width"], SECOND["height"]] and inline[1] < FIRST["height"], inline
    assert wait_for(lambda: _size_followed(frame, display, inline), 20, 0.2), \
        (frame.evaluate(VIEWPORT), _screen(display), frame.evaluate(CANVAS))
    # stopping the desktop from the IDE page disconnects the viewer still open
    card.locator(".ide-stop").click()
    w.page.wait_for_selector('section.ide-service[data-service="desktop"][data-state="stopped"]', timeout=30_000)
    assert wait_for(lambda: _shows(frame, f"!{CONNECTED}"), 15, 0.2)
    w.page.wait_for_timeout(3000)
    assert not [line for line in server.lines if "Traceback" in line or "Exception in thread" in line], \
        "\n".join(server.lines[-60:])
