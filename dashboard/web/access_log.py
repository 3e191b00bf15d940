"""The development server's log as people read it: no terminal colour codes in a log file, and
an API path that a page polls (the Drive page's state, the alerts) logged once a minute with a
count instead of on every request. Other requests, and every error answer, are logged as before."""

from __future__ import annotations

import logging
import re
import time

ANSI = re.compile(r"\x1b\[[0-9;]*m")
REQUEST = re.compile(r"^(GET|HEAD) (/api/[^? ]*)")


def _plain(value):
    return ANSI.sub("", value) if isinstance(value, str) else value


class AccessLogFilter(logging.Filter):
    """For the ``werkzeug`` logger (whose access lines are ``'"%s" %s %s', request line, status, size``)."""

    def __init__(self, window_s: float = 60.0, clock=time.monotonic):
        super().__init__()
        self.window_s = window_s
        self.clock = clock
        self._polls: dict[tuple[str, str], tuple[float, int]] = {}  # (path, status) -> (logged at, skipped since)

    def filter(self, record: logging.LogRecord) -> bool:
        record.msg = _plain(record.msg)
        if isinstance(record.args, tuple):
            record.args = tuple(_plain(a) for a in record.args)
        key = self._poll(record)
        if key is None:
            return True
        now = self.clock()
        logged, skipped = self._polls.get(key, (None, 0))
        if logged is not None and now - logged < self.window_s:
            self._polls[key] = (logged, skipped + 1)
            return False
        self._polls[key] = (now, 0)
        if skipped and isinstance(record.msg, str):
            record.msg = record.msg + f" (and {skipped} more like it in {self.window_s:g} s)"
        return True

    @staticmethod
    def _poll(record: logging.LogRecord) -> tuple[str, str] | None:
        """(path, status) of a successful API read, the kind a page polls; None for other lines."""
        args = record.args
        if not (isinstance(args, tuple) and len(args) == 3 and isinstance(args[0], str)):
            return None
        status = str(args[1])
        found = REQUEST.match(args[0])
        if found is None or not (status.startswith("2") or status == "304"):
            return None
        return found.group(2), status
