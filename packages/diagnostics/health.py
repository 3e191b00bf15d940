"""Health of every linked robot's host: the agent reports it over the link, so this works on the
operator machine for every robot (the dashboard's own is ``dashboard.api.server_health``). A
robot with the ROS bridge also reports how its bridge sees the ROS graph (``ros.status``): the
reason its drive commands are held, topics nobody publishes or subscribes."""

from __future__ import annotations


def robot_health(robots) -> list[dict]:
    out = []
    for link in robots.links if robots else []:
        entry = {"name": link.name, "status": "online" if link.online else "offline",
                 "latency_ms": link.latency_ms(), "host": None, "battery": None, "sensors": None,
                 "ros": None, "error": None}
        if link.online:
            try:
                reply = link.call("health", timeout=2.0)
                entry["host"], entry["battery"] = reply.get("host"), reply.get("battery")
                entry["sensors"] = reply.get("sensors")
            except Exception as exc:
                entry["error"] = str(exc)
            if "ros_graph" in link.description.get("capabilities", []):
                try:
                    entry["ros"] = link.call("ros.status", timeout=2.0)
                except Exception as exc:  # shown as the check's reason, not as a missing row
                    entry["ros"] = {"error": str(exc)}
        out.append(entry)
    return out
