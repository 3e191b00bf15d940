"""gunicorn's master freezes its objects for the garbage collector before it forks the worker
(dashboard/server.py, freeze_start_up_objects): the worker's collections then leave the pages it
inherited unwritten, shared with the master, not copied (issue 18's footprint on a robot,
bench/footprint.py)."""

from __future__ import annotations

import re

import psutil
from helpers import wait_for


def test_the_worker_inherits_the_masters_objects_frozen(live_server):
    server = live_server("--log-level", "debug")
    worker = psutil.Process(server.proc.pid).children()[0].pid

    def inherited():
        for line in server.lines:
            found = re.search(rf"worker {worker}: (\d+) objects inherited frozen from the master", line)
            if found:
                return int(found.group(1))
        return None

    assert wait_for(lambda: inherited() is not None, 10), "\n".join(server.lines)
    assert inherited() > 5_000  # gunicorn and the modules the master loaded (without the freeze: 0)
