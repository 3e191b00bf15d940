"""Health of every linked robot's host: the agent reports it over the link, so this works on the
operator machine for every robot (the dashboard's own is ``dashboard.api.server_health``)."""

from __future__ import annotations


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
