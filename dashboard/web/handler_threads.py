"""Threads kept for Socket.IO's background tasks (each event's handler among them), instead of a
new thread per task.

python-socketio runs every event in a background task of its own (``async_handlers``, so that a
slow handler does not hold up the connection's next events), and in the threading mode each task
is a new thread. Starting one is the dearest hop of a drive command: the new thread must first be
scheduled and take the GIL, which on a busy 2-core robot took 2-5 ms for the slowest commands
(bench/RESULTS.md, teleop latency with 50 camera viewers). Here a finished task's thread waits for
the next task, so a task usually starts with one wake-up of a waiting thread. A task still gets a
thread at once when none is waiting (long-running tasks never make others queue), and a thread
that waited ``IDLE_S`` without a task ends."""

from __future__ import annotations

import contextvars
import logging
import queue
import threading

log = logging.getLogger("dashboard.realtime")

IDLE_S = 60.0  # a thread waits this long for a next task, then ends


class Task:
    """A running background task, as Thread-like as its callers need (``join``, ``is_alive``)."""

    def __init__(self, target, args, kwargs):
        self.target, self.args, self.kwargs = target, args, kwargs
        self._done = threading.Event()

    def run(self) -> None:
        try:
            # a fresh context, as a new thread has: nothing set by the previous task carries over
            contextvars.Context().run(self.target, *self.args, **self.kwargs)
        except Exception:
            log.exception("a Socket.IO background task failed")
        finally:
            self._done.set()

    def join(self, timeout: float | None = None) -> None:
        self._done.wait(timeout)

    def is_alive(self) -> bool:
        return not self._done.is_set()


class HandlerThreads:
    """Runs tasks on waiting threads, starting a thread whenever none is waiting."""

    def __init__(self, idle_s: float = IDLE_S, name: str = "socketio-task"):
        self.idle_s, self.name = idle_s, name
        self._tasks: queue.SimpleQueue[Task] = queue.SimpleQueue()
        self._lock = threading.Lock()
        self._waiting = 0  # threads waiting for a task that no task has been promised to
        self._started = 0

    def start_background_task(self, target, *args, **kwargs) -> Task:
        """As ``socketio.Server.start_background_task``: run ``target(*args, **kwargs)`` now."""
        task = Task(target, args, kwargs)
        with self._lock:
            new_thread = self._waiting == 0
            if not new_thread:
                self._waiting -= 1  # promised to one of the waiting threads
            else:
                self._started += 1
        self._tasks.put(task)
        if new_thread:
            threading.Thread(target=self._work, name=f"{self.name}-{self._started}", daemon=True).start()
        return task

    def waiting(self) -> int:
        with self._lock:
            return self._waiting

    def _work(self) -> None:
        while True:
            try:
                task = self._tasks.get(timeout=self.idle_s)
            except queue.Empty:
                with self._lock:
                    if self._waiting > 0:  # no task promised to this thread: it ends
                        self._waiting -= 1
                        return
                continue  # a task was promised to a waiting thread just now: it is on its way
            task.run()
            with self._lock:
                self._waiting += 1
