"""Health of the dashboard's own machine and process, and of every linked robot's host (the
agent reports it over the link, so this works on the operator machine for every robot)."""

from __future__ import annotations

import psutil


def dashboard_health(socketio) -> dict:
    from robot_agent.health import host_health

    proc = psutil.Process()
    with proc.oneshot():
        rss = proc.memory_info().rss
        try:
            sockets = len(proc.net_connections())
        except (psutil.AccessDenied, AttributeError):
            sockets = None
        threads = proc.num_threads()
    clients = len(getattr(socketio.server.eio, "sockets", {}))
    return {"host": host_health(), "process": {"pid": proc.pid, "rss": rss, "open_sockets": sockets,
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
