"""The IDE's local services end with the dashboard even when it is killed with SIGKILL (no
orderly stop): a real dashboard (gunicorn master and worker) starts the echo service and the
real desktop (TigerVNC's Xvnc, desktop/session.py with its window manager and terminal,
websockify) from its starter threads, each in a session of its own so that no signal to the
dashboard's group reaches them; the dashboard's whole group is then killed with SIGKILL and
every process of those sessions, the session's own children too, must be gone
(dashboard.api.start_child, the parent-death signal; desktop/session.py's children likewise)."""

from __future__ import annotations

import os
import shutil
import signal
from pathlib import Path

import psutil
import pytest
from helpers import wait_for
from ide_support import ECHO_IDE

pytestmark = pytest.mark.timeout(240)  # a loaded 2-core machine
DESKTOP = ["Xtigervnc", "websockify", "openbox", "xterm"]


def _sessions_of(pid: int) -> set[int]:
    """The sessions the dashboard's children lead (the services: one session each)."""
    found = set()
    for proc in psutil.Process(pid).children(recursive=True):
        try:
            if os.getsid(proc.pid) == proc.pid:
                found.add(proc.pid)
        except ProcessLookupError:
            pass
    return found


def _in_sessions(sessions: set[int]) -> list[str]:
    """The live processes of those sessions (the services and whatever they started)."""
    alive = []
    for proc in psutil.process_iter(["pid", "name", "status"]):
        try:
            if os.getsid(proc.pid) in sessions and proc.info["status"] != psutil.STATUS_ZOMBIE:
                alive.append(f"{proc.pid} {proc.info['name']}")
        except (ProcessLookupError, PermissionError):
            pass
    return alive


def _names(sessions: set[int]) -> set[str]:
    return {line.split(" ", 1)[1] for line in _in_sessions(sessions)}


def test_local_services_and_their_processes_end_when_the_dashboard_is_killed(gateway):
    for program in DESKTOP:
        assert shutil.which(program), f"{program} is missing (make test installs it)"
    ide = gateway()
    dev = ide.session("dev")
    ide.start(dev, "echo")
    ide.start(dev, "desktop")
    server = ide.server
    sessions = _sessions_of(server.proc.pid)
    displays = []
    try:
        # the echo service, Xvnc, the desktop session and websockify, and the session's window manager and terminal
        assert wait_for(lambda: {"Xtigervnc", "openbox", "xterm"} <= _names(sessions), 30, 0.2), _in_sessions(sessions)
        assert len(sessions) >= 4, _in_sessions(sessions)
        displays = [a for p in map(psutil.Process, sessions) if p.name() == "Xtigervnc"
                    for a in p.cmdline() if a.startswith(":")]

        os.killpg(server.proc.pid, signal.SIGKILL)  # master and worker, at once: no shutdown hook runs
        server.proc.wait(timeout=20)
        assert wait_for(lambda: not _in_sessions(sessions), 30, 0.2), \
            f"left running after the dashboard was killed: {_in_sessions(sessions)}"
    finally:
        for sid in sessions:
            try:
                os.killpg(sid, signal.SIGKILL)
            except ProcessLookupError:
                pass
        for display in displays:  # a killed X server leaves its lock and socket behind
            number = display.lstrip(":")
            Path(f"/tmp/.X{number}-lock").unlink(missing_ok=True)
            Path(f"/tmp/.X11-unix/X{number}").unlink(missing_ok=True)
