"""The Drive page's robot state, pushed over its Socket.IO connection instead of polled over
REST: one thread reads each watched robot's state once per period (one call to the agent per
robot, however many pages watch it) and hands it to ``push(robot, state)``, which tells each
watcher whether it drives. ``housekeeping()`` runs on the same beat (the recordings' bounds).
The thread starts with the first watcher and ends with ``stop`` (the package's shutdown), so
a dashboard nobody drives from runs none of it."""

from __future__ import annotations

import logging
import threading
import time
from typing import Callable

log = logging.getLogger("dashboard.pkg.teleop")
PERIOD_S = 0.2


class StateLoop:
    def __init__(self, watched: Callable[[], list[str]], read: Callable[[str], dict], push: Callable[[str, dict], None],
                 housekeeping: Callable[[], None], period_s: float = PERIOD_S):
        self.watched, self.read, self.push, self.housekeeping = watched, read, push, housekeeping
        self.period_s = period_s
        self._thread: threading.Thread | None = None
        self._stop = threading.Event()
        self._lock = threading.Lock()

    def ensure(self, app_context: Callable[[], object]) -> None:
        """Start the thread (once); it runs inside ``app_context()`` (the package's robots need it)."""
        with self._lock:
            if self._thread is None and not self._stop.is_set():
                self._thread = threading.Thread(target=self._run, args=(app_context,), daemon=True,
                                                name="teleop state loop")
                self._thread.start()

    def stop(self) -> None:
        self._stop.set()
        with self._lock:
            thread, self._thread = self._thread, None
        if thread is not None:
            thread.join(timeout=5)

    def _run(self, app_context) -> None:
        with app_context():
            self._beat()

    def _beat(self) -> None:
        next_t = time.monotonic()
        failing: dict[str, str] = {}  # what failed last, logged once, not five times a second
        while not self._stop.is_set():
            for key, step in [(robot, lambda r=robot: self.push(r, self.read(r))) for robot in self.watched()] + \
                    [("housekeeping", self.housekeeping)]:
                try:
                    step()
                    failing.pop(key, None)
                except Exception as exc:  # one robot's trouble must not stop the others' state
                    if failing.get(key) != repr(exc):
                        log.exception("teleop state loop: %s failed", key)
                    failing[key] = repr(exc)
            next_t = max(next_t + self.period_s, time.monotonic())  # late: the next beat now, no burst
            self._stop.wait(max(0.0, next_t - time.monotonic()))
