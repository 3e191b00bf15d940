"""The runner: one thread per lab that takes queued jobs one at a time. It is started with the
first request a serving dashboard answers and idles most of its life, so the steps of a job
(workflow.py, with the agents, the recorder and the metrics it needs) are loaded when the first
job is taken, not with the dashboard (a robot's memory, issue 18)."""

from __future__ import annotations

import logging
import threading
from pathlib import Path

from .jobs import HOST_ERROR, Jobs
from .lab import Lab

log = logging.getLogger("autolab.runner")
# Jobs are queued through this process's API, which wakes the runner at once; the database is
# also looked at this often, for a job queued otherwise (each look is two queries)
POLL_S = 10.0


class Runner:
    """Takes queued jobs one at a time and runs them in this lab."""

    def __init__(self, app_context, jobs: Jobs, lab: Lab, settings, lab_config, data_dir: Path):
        self.app_context = app_context  # the runner's thread works in it (settings, robots, database)
        self.jobs, self.lab, self.settings_source, self.lab_config = jobs, lab, settings, lab_config
        self.data_dir = data_dir
        self.confirmations: dict[int, threading.Event] = {}  # job -> set when the operator confirms a placement
        self.logs_before: dict[str, set[Path]] = {}  # robot -> its AIDO session logs when its agent started
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None

    @property
    def settings(self):
        return self.settings_source()

    def start(self) -> None:
        self._thread = threading.Thread(target=self._loop, daemon=True, name="autolab runner")
        self._thread.start()

    def stop(self) -> None:
        self._stop.set()
        self.jobs.wake.set()
        if self._thread is not None:
            self._thread.join(timeout=10)

    def _loop(self) -> None:
        with self.app_context:
            self._take_jobs()

    def _take_jobs(self) -> None:
        while not self._stop.is_set():
            job = self.jobs.next_job()
            if job is None:
                self.jobs.wake.wait(POLL_S)
                self.jobs.wake.clear()
                continue
            self.run(job)

    def run(self, job: dict) -> None:
        """Run one job to its end. A fault of ours (a module that does not load, a stored
        definition that no longer validates) ends that job as a host error, and the runner
        goes on with the next: the job must not stay evaluating and hold up the queue."""
        try:
            from .workflow import Workflow

            Workflow(self).run(job)
        except Exception as exc:
            log.exception("autolab: job %s ended by an internal error", job["id"])
            self.jobs.finish(job["id"], HOST_ERROR, f"internal error: {type(exc).__name__}: {exc}")
