"""Each learner's own simulated robot (issue 19), for a drive exercise whose robot is
``{kind: sim, sharing: per_learner}``: a ``robot-agent`` process of the learner's (its own
process group, a Unix socket and a token file in this package's folder), attached to the
dashboard (``dashboard.api.attach_robot``) while it runs. The launch limits the learner's account
to it (views.py), so no other learner sees or drives it.

Bounded: at most ``learner_robots_max`` run at once (a launch beyond is told to come back later);
one stops after ``learner_robot_idle_s`` without an exercise page of its learner open (the page
says so while open: ``seen``); all stop with the dashboard (the shutdown hook), and a dashboard
that died without stopping them ends them at its next start (``sweep``); and each dies with its
dashboard process, even one killed with SIGKILL (``dashboard.api.start_child``: a practice robot
left running may keep driving). They live in the dashboard process that started them: a
scaled-out dashboard gives per-learner exercises to one process (docs/courses.md)."""

from __future__ import annotations

import hashlib
import logging
import os
import secrets
import shutil
import signal
import subprocess
import sys
import threading
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Callable

import psutil

from dashboard.api import start_child

from .settings import Settings

log = logging.getLogger("dashboard.pkg.lti")
PREFIX = "learner-"  # a practice robot's name: PREFIX + a digest of its learner's account
SOCKET_PATH_MAX = 107  # sun_path holds 108 bytes with the final NUL
STOP_WAIT_S = 5.0


class Full(Exception):
    pass


class StartFailed(Exception):
    pass


@dataclass
class Running:
    name: str
    proc: subprocess.Popen
    robot: object  # the attached link: a dashboard.api.Robot
    files: tuple[Path, ...]
    last_seen: float


def agent_program() -> str:
    """The ``robot-agent`` console script installed with the dashboard."""
    beside = Path(sys.executable).with_name("robot-agent")
    found = str(beside) if beside.exists() else shutil.which("robot-agent")
    if not found:
        raise StartFailed("robot-agent is not installed next to the dashboard")
    return found


class LearnerRobots:
    """The running practice robots of one dashboard process. ``attach(address, token)`` and
    ``detach(robot)`` link them (dashboard.api's, in an app context); ``app_context`` gives one
    to the idle watcher's thread."""

    def __init__(self, folder: Path, settings: Callable[[], Settings], attach, detach,
                 app_context: Callable, clock: Callable[[], float] = time.monotonic):
        self.folder, self.settings, self.attach, self.detach = folder, settings, attach, detach
        self.app_context, self.clock = app_context, clock
        self.running: dict[str, Running] = {}
        self._starting: set[str] = set()  # counted against the limit while they start
        self._lock = threading.Lock()
        self._stop = threading.Event()
        self._watcher: threading.Thread | None = None

    @staticmethod
    def name_for(account: str) -> str:
        return PREFIX + hashlib.sha256(account.encode()).hexdigest()[:10]

    @staticmethod
    def owns(name: str) -> bool:
        return name.startswith(PREFIX)

    # -- one learner's robot ------------------------------------------------------------------------
    def ensure(self, account: str) -> str:
        """The name of ``account``'s running robot, started if need be; ``Full`` when the limit
        is reached, ``StartFailed`` when it does not come up."""
        name = self.name_for(account)
        dead = None
        with self._lock:
            if self._stop.is_set():
                raise StartFailed("the dashboard is stopping")
            found = self.running.get(name)
            if found is not None and found.proc.poll() is None:
                found.last_seen = self.clock()
                return name
            if found is not None:  # it ended by itself: start it again
                dead = self.running.pop(name)
            if name in self._starting:
                raise StartFailed("your practice robot is starting in another tab: reload this page in a moment")
            limit = self.settings().learner_robots_max
            if len(self.running) + len(self._starting) >= limit:
                raise Full(f"All {limit} practice robots are in use: try again in a few minutes.")
            self._starting.add(name)
        if dead is not None:
            self._end(dead)
        try:
            started = self._start(name)
        finally:
            with self._lock:
                self._starting.discard(name)
        with self._lock:
            self.running[name] = started
        self._watch()
        log.info("practice robot %s started (pid %s)", name, started.proc.pid)
        return name

    def report_every_s(self) -> float:
        """How often an open exercise page says so: well inside the idle time."""
        return max(1.0, min(60.0, self.settings().learner_robot_idle_s / 3))

    def seen(self, account: str) -> bool:
        """An exercise page of ``account`` is open: its robot is in use. False if none runs."""
        with self._lock:
            found = self.running.get(self.name_for(account))
            if found is None or found.proc.poll() is not None:
                return False
            found.last_seen = self.clock()
            return True

    def _start(self, name: str) -> Running:
        s, program = self.settings(), agent_program()
        self.folder.mkdir(parents=True, exist_ok=True, mode=0o700)
        stem = self.folder / f"{name}-{os.getpid()}"  # a process's own files, if several share the folder
        sock, token_file, pid_file, log_file = (stem.with_suffix(x) for x in (".sock", ".token", ".pid", ".log"))
        if len(os.fsencode(sock)) > SOCKET_PATH_MAX:
            raise StartFailed(f"the dashboard's data folder path is too long for a robot socket ({sock})")
        for path in (sock, token_file):
            path.unlink(missing_ok=True)
        token = secrets.token_urlsafe(32)
        fd = os.open(token_file, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o600)
        with os.fdopen(fd, "w") as fh:
            fh.write(token + "\n")
        try:
            with open(log_file, "wb") as out:
                proc = start_child(
                    [program, "--backend", "sim", "--robot", name, "--listen", f"unix:{sock}",
                     "--token-file", str(token_file), "--fps", f"{s.learner_robot_fps:g}", "--log-level", "warning"],
                    stdin=subprocess.DEVNULL, stdout=out, stderr=subprocess.STDOUT,
                    start_new_session=True)  # its own process group: ended as one, never by a signal to ours;
                # and it dies with this dashboard process, even one killed with SIGKILL
        except OSError as exc:
            token_file.unlink(missing_ok=True)
            raise StartFailed(f"robot-agent could not start: {exc}") from exc
        pid_file.write_text(f"{proc.pid} {os.getpid()}\n")
        files = (sock, token_file, pid_file, log_file)
        running = Running(name, proc, None, files, self.clock())
        deadline = time.monotonic() + s.learner_robot_start_s
        try:
            while not sock.exists():  # listening: the link connects at its first try
                if proc.poll() is not None:
                    raise StartFailed(f"robot-agent exited: {_tail(log_file)}")
                if time.monotonic() > deadline:
                    raise StartFailed("robot-agent did not start in time")
                time.sleep(0.05)
            running.robot = self.attach(f"unix:{sock}", token)
            while not running.robot.online:
                if proc.poll() is not None:
                    raise StartFailed(f"robot-agent exited: {_tail(log_file)}")
                if time.monotonic() > deadline:
                    raise StartFailed("robot-agent did not answer in time")
                time.sleep(0.05)
        except BaseException:
            self._end(running)
            raise
        return running

    def _end(self, running: Running, signalled: bool = False) -> None:
        """Detach ``running`` and end its process group (SIGTERM, then SIGKILL)."""
        if running.robot is not None:
            try:
                self.detach(running.robot)
            except Exception:
                log.exception("detaching practice robot %s failed", running.name)
        if not signalled:
            _signal(running.proc, signal.SIGTERM)
        try:
            running.proc.wait(timeout=STOP_WAIT_S)
        except subprocess.TimeoutExpired:
            _signal(running.proc, signal.SIGKILL)
            running.proc.wait(timeout=STOP_WAIT_S)
        for path in running.files[:3]:  # the log stays, for the staff
            path.unlink(missing_ok=True)

    def stop(self, name: str, reason: str) -> bool:
        with self._lock:
            found = self.running.pop(name, None)
        if found is None:
            return False
        self._end(found)
        log.info("practice robot %s stopped: %s", name, reason)
        return True

    def stop_all(self) -> None:
        """At shutdown: every robot detached and its process ended (signalled at once, then
        waited for, so that many stop within one wait)."""
        self._stop.set()
        with self._lock:
            ending, self.running = list(self.running.values()), {}
        for running in ending:
            _signal(running.proc, signal.SIGTERM)
        for running in ending:
            self._end(running, signalled=True)
        if self._watcher is not None:
            self._watcher.join(timeout=STOP_WAIT_S)

    # -- the idle watcher ---------------------------------------------------------------------------
    def check(self) -> list[str]:
        """Stop the robots unused for longer than the setting and forget those that ended by
        themselves; the names stopped."""
        idle_s, now = self.settings().learner_robot_idle_s, self.clock()
        with self._lock:
            due = [r.name for r in self.running.values()
                   if r.proc.poll() is not None or now - r.last_seen > idle_s]
        return [name for name in due if self.stop(name, f"unused for {idle_s:g} s or ended")]

    def _watch(self) -> None:
        with self._lock:
            if self._watcher is not None or self._stop.is_set():
                return
            self._watcher = threading.Thread(target=self._run, name="lti practice robots", daemon=True)
        self._watcher.start()

    def _run(self) -> None:
        while not self._stop.wait(max(0.5, min(30.0, self.settings().learner_robot_idle_s / 4))):
            try:
                with self.app_context():
                    self.check()
            except Exception:
                log.exception("checking the practice robots failed")

    # -- after a crash ------------------------------------------------------------------------------
    def sweep(self) -> list[int]:
        """End the agents a dashboard process that is gone left behind (its pid files name the
        agent and that process); the pids ended."""
        ended = []
        for pid_file in self.folder.glob(f"{PREFIX}*.pid") if self.folder.is_dir() else []:
            try:
                agent_pid, owner_pid = (int(x) for x in pid_file.read_text().split())
            except (OSError, ValueError):
                continue
            if owner_pid != os.getpid() and psutil.pid_exists(owner_pid):
                continue  # another live dashboard process's robot
            sock = str(pid_file.with_suffix(".sock"))
            try:
                agent = psutil.Process(agent_pid)
                if sock in " ".join(agent.cmdline()):  # that agent, not a process that got its pid since
                    os.killpg(agent_pid, signal.SIGKILL)
                    ended.append(agent_pid)
            except (psutil.Error, ProcessLookupError, PermissionError):
                pass
            for path in (pid_file, pid_file.with_suffix(".sock"), pid_file.with_suffix(".token")):
                path.unlink(missing_ok=True)
        return ended


def _signal(proc: subprocess.Popen, sig: int) -> None:
    if proc.poll() is None:
        try:
            os.killpg(proc.pid, sig)
        except ProcessLookupError:
            pass


def _tail(log_file: Path, lines: int = 5) -> str:
    try:
        return " | ".join(log_file.read_text(errors="replace").strip().splitlines()[-lines:]) or "(no output)"
    except OSError:
        return "(no output)"
