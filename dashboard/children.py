"""Starting the dashboard's long-lived child processes (the Autolab's agents and rerun viewer,
the IDE's local services, the LTI package's practice robots) so that they end with the
dashboard, even when it is killed with SIGKILL: a practice robot left running may keep driving,
and a lost service keeps its port and its learner's files open. When in doubt, stop.

The kernel's parent-death signal (PR_SET_PDEATHSIG) does it. It is set in the child by
util-linux's ``setpriv --pdeathsig KILL``, which then execs the command (same pid, so stopping
the child's process group works as before), not by a ``preexec_fn``: Python runs that between
fork and exec, which is not safe in a process with threads (the child can deadlock on a lock
another thread held at the fork). The signal fires when the *thread* that forked the child
ends, not the process: a child started from a request or job thread would be killed when that
thread is done. So every child here is forked by one thread that lives as long as the process.
The signal reaches the child itself only: a child that starts processes of its own ends them
when it dies, or starts them the same way (packages/ide/desktop/session.py). An orderly stop
still ends each child itself (the package's dashboard_shutdown)."""

from __future__ import annotations

import logging
import os
import queue
import shutil
import subprocess
import threading
from concurrent.futures import Future
from pathlib import Path

log = logging.getLogger("dashboard.children")
SETPRIV = shutil.which("setpriv")  # util-linux, an Essential package on Debian


def die_with_dashboard(argv: list[str]) -> list[str]:
    """``argv`` behind setpriv, which gives it SIGKILL when its parent (the forking thread) ends."""
    if SETPRIV is None:
        log.warning("setpriv (util-linux) is missing: a child started now outlives the dashboard if it is killed")
        return list(argv)
    return [SETPRIV, "--pdeathsig", "KILL", "--", *argv]


def check_program(program: str, cwd: Path | str | None, env: dict[str, str] | None) -> None:
    """Raise FileNotFoundError or PermissionError as Popen would for ``program`` itself (behind
    setpriv, a missing program would only be setpriv's exit code 127)."""
    if "/" in program:
        path = Path(cwd or ".", program)
        if not path.exists():
            raise FileNotFoundError(2, "No such file or directory", program)
        if path.is_dir() or not os.access(path, os.X_OK):
            raise PermissionError(13, "Permission denied", program)
        return
    search = (env if env is not None else os.environ).get("PATH", os.defpath)
    if shutil.which(program, path=search) is None:
        raise FileNotFoundError(2, "No such file or directory", program)


class _Forker:
    """One daemon thread, started on first use, that runs every Popen of this module."""

    def __init__(self):
        self._reset()
        os.register_at_fork(after_in_child=self._reset)  # a forked worker has no such thread

    def _reset(self) -> None:
        self._lock = threading.Lock()
        self._requests: queue.SimpleQueue = queue.SimpleQueue()
        self._thread: threading.Thread | None = None

    def popen(self, argv: list[str], kwargs: dict) -> subprocess.Popen:
        with self._lock:
            if self._thread is None or not self._thread.is_alive():
                self._thread = threading.Thread(target=self._serve, daemon=True, name="dashboard child forker")
                self._thread.start()
            requests = self._requests
        done: Future = Future()
        requests.put((argv, kwargs, done))
        return done.result()

    def _serve(self) -> None:
        requests = self._requests
        while True:
            argv, kwargs, done = requests.get()
            try:
                done.set_result(subprocess.Popen(argv, **kwargs))
            except BaseException as exc:  # handed to the caller, as its own Popen would raise it
                done.set_exception(exc)


_forker = _Forker()


def start_child(argv: list[str], **popen_kwargs) -> subprocess.Popen:
    """``subprocess.Popen(argv, **popen_kwargs)`` for a child that dies with the dashboard and
    only with it (not with the calling thread); raises what Popen raises, FileNotFoundError for
    a missing program too."""
    check_program(argv[0], popen_kwargs.get("cwd"), popen_kwargs.get("env"))
    return _forker.popen(die_with_dashboard(argv), popen_kwargs)
