"""The desktop's session on an X display (``DISPLAY``): a window manager and the tools asked for,
by name (``terminal``, ``file-manager``, ``rviz``). It runs as long as the window manager does;
SIGTERM ends the tools and the window manager (the runner also stops the process group).
What is not installed is said on stderr (the service's log) with what to install, and the rest
starts: a desktop with no terminal is still a desktop.

``session.py --tools terminal,file-manager`` or ``--tools-file FILE`` (one name per line; a
course exercise writes the tools it names into the learner's folder).

The dashboard starts this script so that it dies with the dashboard (its parent-death signal,
dashboard/children.py); a signal of that kind reaches this process only, so it starts the window
manager and the tools the same way: they die with it, even when it is killed with SIGKILL. This
script is single-threaded, so its main thread (the forking one) lives as long as it does."""

from __future__ import annotations

import argparse
import os
import shutil
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

WINDOW_MANAGERS = ["openbox", "fluxbox", "matchbox-window-manager", "twm"]
WM_HINT = "apt-get install openbox"
TOOLS = {  # name -> candidates (first installed wins) and what to install
    "terminal": (["x-terminal-emulator", "xterm"], "apt-get install xterm"),
    "file-manager": (["pcmanfm", "thunar", "nautilus"], "apt-get install pcmanfm"),
    "rviz": (["rviz2", "rviz"], "install ROS 2 with rviz2 (ros-jazzy-rviz2)"),
}
TOOL_ARGS = {"pcmanfm": ["--no-desktop"]}


def say(message: str) -> None:
    sys.stderr.write(f"desktop-session: {message}\n")
    sys.stderr.flush()


def die_with_me(argv: list[str]) -> list[str]:
    """``argv`` behind util-linux's setpriv, which gives it SIGKILL when this process ends."""
    setpriv = shutil.which("setpriv")
    if setpriv is None:
        say("setpriv (util-linux) is missing: the tools outlive this session if it is killed")
        return argv
    return [setpriv, "--pdeathsig", "KILL", "--", *argv]


def first_installed(candidates: list[str]) -> str | None:
    return next((path for path in map(shutil.which, candidates) if path), None)


def wait_for_display(display: str, timeout_s: float = 15.0) -> bool:
    """The X server accepts connections (its socket can exist a moment before it does)."""
    number = display.lstrip(":").split(".")[0]
    path = f"/tmp/.X11-unix/X{number}"
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        try:
            with socket.socket(socket.AF_UNIX, socket.SOCK_STREAM) as s:
                s.connect(path)
                return True
        except OSError:
            time.sleep(0.1)
    return False


def wanted_tools(args) -> list[str]:
    names = [t for t in (args.tools or "").split(",") if t.strip()]
    if args.tools_file:
        try:
            names += Path(args.tools_file).read_text().split()
        except OSError:
            pass  # no file: the default tools only
    seen: list[str] = []
    for name in (n.strip() for n in names):
        if name and name not in seen:
            seen.append(name)
    return seen


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--tools", default="", help="comma-separated tool names")
    parser.add_argument("--tools-file", default="", help="a file with tool names (one per line)")
    args = parser.parse_args(argv)
    if not os.environ.get("DISPLAY"):
        say("DISPLAY is not set")
        return 2
    if os.environ["DISPLAY"].startswith(":") and not wait_for_display(os.environ["DISPLAY"]):
        say(f"the X display {os.environ['DISPLAY']} does not accept connections")
        return 2
    wm = first_installed(WINDOW_MANAGERS)
    if wm is None:
        say(f"no window manager is installed ({', '.join(WINDOW_MANAGERS)}): {WM_HINT}")
        signal.pause()  # keep the desktop up without one, until the runner stops it
        return 0
    children: list[subprocess.Popen] = []

    def stop(*_):
        for child in reversed(children):
            if child.poll() is None:
                child.terminate()
        deadline = time.monotonic() + 3
        for child in children:
            try:
                child.wait(max(0.0, deadline - time.monotonic()))
            except subprocess.TimeoutExpired:
                child.kill()
        sys.exit(0)

    signal.signal(signal.SIGTERM, stop)
    signal.signal(signal.SIGINT, stop)
    manager = subprocess.Popen(die_with_me([wm]), stdin=subprocess.DEVNULL)
    children.append(manager)
    say(f"window manager: {wm}")
    time.sleep(0.5)  # tools mapped before the manager runs would get no frame
    for name in wanted_tools(args):
        if name not in TOOLS:
            say(f"unknown tool {name!r} (known: {', '.join(TOOLS)})")
            continue
        candidates, hint = TOOLS[name]
        program = first_installed(candidates)
        if program is None:
            say(f"{name} is not installed ({', '.join(candidates)}): {hint}")
            continue
        children.append(subprocess.Popen(die_with_me([program, *TOOL_ARGS.get(Path(program).name, [])]),
                                         stdin=subprocess.DEVNULL))
        say(f"{name}: {program}")
    manager.wait()
    stop()
    return 0


if __name__ == "__main__":
    sys.exit(main())
