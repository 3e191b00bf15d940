"""The health of this dashboard's machine and process, for packages (``dashboard.api.server_health``)."""

from __future__ import annotations

import os
import stat

import psutil

from robot_link.host import host_health

# How many start-up objects the worker froze for the cyclic GC (dashboard/server.py). Kept here
# because gc.get_freeze_count() walks every frozen object: ~100k of them scattered over the
# heap cost milliseconds a call, and the diagnostics monitor reads this health every second.
_frozen_at_start = 0


def note_frozen(count: int) -> None:
    global _frozen_at_start
    _frozen_at_start = count


def open_sockets(fd_dir: str = "/proc/self/fd") -> int | None:
    """How many of this process's file descriptors are sockets, or None where /proc is missing.
    (psutil's net_connections walks the kernel's whole TCP table on every look.)"""
    try:
        entries = list(os.scandir(fd_dir))
    except OSError:
        return None
    count = 0
    for entry in entries:
        try:
            count += stat.S_ISSOCK(entry.stat().st_mode)
        except OSError:
            pass  # closed meanwhile (or the scan's own descriptor)
    return count


def server_health(realtime_connections: int) -> dict:
    """The host record (the same shape a robot agent reports) and this process's figures."""
    proc = psutil.Process()
    with proc.oneshot():
        rss = proc.memory_info().rss
        threads = proc.num_threads()
    return {"host": host_health(), "process": {"pid": proc.pid, "rss": rss, "open_sockets": open_sockets(),
                                               "threads": threads, "realtime_connections": realtime_connections,
                                               "gc_frozen": _frozen_at_start}}
