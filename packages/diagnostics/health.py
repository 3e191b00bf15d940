"""Health of the dashboard's own machine and process, and of every linked robot's host (the
agent reports it over the link, so this works on the operator machine for every robot)."""

from __future__ import annotations

import os
import stat

import psutil


def open_sockets(fd_dir: str = "/proc/self/fd") -> int | None:
    """How many of this process's file descriptors are sockets, or None where /proc is missing.
    (psutil's net_connections walks the kernel's whole TCP table: about 5 ms on every look.)"""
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


def dashboard_health(socketio) -> dict:
    from robot_agent.health import host_health

    proc = psutil.Process()
    with proc.oneshot():
        rss = proc.memory_info().rss
        threads = proc.num_threads()
    clients = len(getattr(socketio.server.eio, "sockets", {}))
    return {"host": host_health(), "process": {"pid": proc.pid, "rss": rss, "open_sockets": open_sockets(),
                                               "threads": threads, "socketio_clients": clients}}


def robot_health(robots) -> list[dict]:
    out = []
    for link in robots.links if robots else []:
        entry = {"name": link.name, "status": "online" if link.online else "offline",
                 "latency_ms": link.latency_ms(), "host": None, "battery": None, "error": None}
        if link.online:
            try:
                reply = link.call("health", timeout=2.0)
                entry["host"], entry["battery"] = reply.get("host"), reply.get("battery")
            except Exception as exc:
                entry["error"] = str(exc)
        out.append(entry)
    return out
