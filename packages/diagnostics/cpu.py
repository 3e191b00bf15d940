"""CPU use of the dashboard process itself (not the host), sampled over a fixed interval."""

from __future__ import annotations

import time

import psutil


class ProcessCpu:
    """Percent of one core used by this process, averaged over at least ``interval_s``.

    psutil measures a Process's CPU since that same object's previous call: this object keeps its
    own, so other callers cannot shorten the interval to a few milliseconds (which reads as 0 or
    100). Until the first whole interval has passed the value is None (unknown), never 0.0."""

    def __init__(self, interval_s: float = 2.0, process: psutil.Process | None = None, clock=time.monotonic):
        self.interval_s = interval_s
        self.process = process if process is not None else psutil.Process()
        self.clock = clock
        self.process.cpu_percent(None)  # the first interval starts now
        self._since = clock()
        self.value: float | None = None

    @property
    def pid(self) -> int:
        return self.process.pid

    def percent(self) -> float | None:
        now = self.clock()
        if now - self._since >= self.interval_s:
            self.value = round(self.process.cpu_percent(None), 1)
            self._since = now
        return self.value
