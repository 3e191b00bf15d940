"""The desktop's session (packages/ide/desktop/session.py) on a real Xvfb: a window manager runs
and the tools asked for open windows; one that is not installed is named with what to install;
SIGTERM ends them all."""

from __future__ import annotations

import os
import shutil
import signal
import subprocess
import sys
from pathlib import Path

import psutil
import pytest
from helpers import ROOT, wait_for

SESSION = ROOT / "packages" / "ide" / "desktop" / "session.py"


def _free_display() -> int:
    return next(n for n in range(140, 200) if not Path(f"/tmp/.X11-unix/X{n}").exists()
                and not Path(f"/tmp/.X{n}-lock").exists())


@pytest.fixture
def xvfb():
    for program in ("Xvfb", "xwininfo", "xprop", "openbox", "xterm", "pcmanfm"):
        assert shutil.which(program), f"{program} is missing: apt-get install xvfb x11-utils openbox xterm pcmanfm"
    n = _free_display()
    proc = subprocess.Popen(["Xvfb", f":{n}", "-screen", "0", "1024x768x24", "-nolisten", "tcp"],
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, start_new_session=True)
    try:
        assert wait_for(lambda: Path(f"/tmp/.X11-unix/X{n}").exists(), 20, 0.1)
        yield f":{n}"
    finally:
        os.killpg(proc.pid, signal.SIGKILL)
        proc.wait(10)


def _windows(display: str) -> str:
    return subprocess.run(["xwininfo", "-root", "-tree"], capture_output=True, text=True, timeout=10,
                          env={**os.environ, "DISPLAY": display}).stdout


def test_a_window_manager_and_the_tools_start_and_end_together(xvfb, tmp_path):
    tools = tmp_path / "tools"
    tools.write_text("file-manager\nrviz\n")  # what a course exercise names; rviz is not installed here
    session = subprocess.Popen([sys.executable, str(SESSION), "--tools", "terminal", "--tools-file", str(tools)],
                               env={**os.environ, "DISPLAY": xvfb}, stderr=subprocess.PIPE, text=True,
                               cwd=tmp_path, start_new_session=True)
    try:
        env = {**os.environ, "DISPLAY": xvfb}
        assert wait_for(lambda: "_NET_SUPPORTING_WM_CHECK(WINDOW)" in subprocess.run(
            ["xprop", "-root", "_NET_SUPPORTING_WM_CHECK"], capture_output=True, text=True, env=env).stdout, 30, 0.2)
        assert wait_for(lambda: '"xterm"' in _windows(xvfb).lower() or "xterm" in _windows(xvfb), 30, 0.2)
        assert wait_for(lambda: "pcmanfm" in _windows(xvfb).lower(), 30, 0.2), _windows(xvfb)
        children = psutil.Process(session.pid).children()
        assert {c.name() for c in children} >= {"openbox", "xterm", "pcmanfm"}
        session.send_signal(signal.SIGTERM)
        session.wait(15)
        assert wait_for(lambda: not any(c.is_running() and c.status() != psutil.STATUS_ZOMBIE for c in children), 10)
        log = session.stderr.read()
        assert "window manager: " in log and "rviz is not installed (rviz2, rviz): install ROS 2" in log
    finally:
        try:
            os.killpg(session.pid, signal.SIGKILL)
        except ProcessLookupError:
            pass
        session.wait(10)
