"""Diagnostics hooks: the monitor, the REST API (illumination, health, checks, history, events,
ROS graph and topic echo, support bundle), the diagnostics page and the alerts on every page."""

from __future__ import annotations

import logging
import time
from typing import Any

from flask import Response, url_for
from pydantic import BaseModel, Field

from dashboard.api import ApiBlueprint, Conflict, DomainError, Migration, Unavailable, audit, current_principal, hookimpl, not_found, \
    server_health, support_snapshot

from . import bundle
from .health import robot_health
from .monitor import Monitor, create_events_table
from .settings import Settings


class IlluminationReport(BaseModel):
    camera: str
    verdict: str
    reason: str
    mean: float | None = None
    under: float | None = None
    over: float | None = None
    stability_std: float | None = None
    histogram: list[float] | None = None
    samples: int = 0
    age_s: float | None = None


class RobotHealth(BaseModel):
    name: str
    status: str
    latency_ms: float | None
    host: dict[str, Any] | None
    battery: dict[str, Any] | None
    sensors: dict[str, Any] | None = None  # tof, imu: {status, age_s, message}
    ros: dict[str, Any] | None = None  # the ROS bridge's ros.status (ROS robots only)
    error: str | None = None


class DiagnosticsHealth(BaseModel):  # not "Health": that is /healthz's OpenAPI component
    dashboard: dict[str, Any]
    robots: list[RobotHealth]


class Check(BaseModel):
    id: str
    name: str
    status: str  # ok | warn | fail | unknown
    value: Any = None
    message: str = ""
    t: float | None = None


class Point(BaseModel):
    t: float
    values: dict[str, float | None]


class HistoryQuery(BaseModel):
    since: float = Field(0, description="Only points newer than this (unix time)")


class Event(BaseModel):
    t: float
    check_id: str
    name: str
    status: str
    previous: str | None
    value: Any = None
    message: str = ""


class EventsQuery(BaseModel):
    limit: int = Field(100, ge=1, le=1000)


class RobotQuery(BaseModel):
    robot: str


class EchoQuery(BaseModel):
    robot: str
    topic: str = Field(min_length=2, max_length=256, pattern=r"^/")
    seconds: float = Field(1.0, ge=0.1, le=10)
    max_samples: int = Field(10, ge=0, le=100)


_monitors: dict[str, Monitor] = {}
_logs = bundle.RecentLogs()


def _link(package, name: str):
    link = package.robots.get(name) if package.robots else None
    if link is None:
        raise not_found(f"robot {name!r}")
    if not link.online:
        raise Unavailable(f"robot {name!r} is offline", code="robot_offline")
    return link


def graph_of(link) -> dict:
    """Nodes and topics: the ROS graph from a ROS backend; a sim agent's own streams otherwise."""
    if "ros_graph" in link.description.get("capabilities", []):
        return {"source": "ros", **link.call("ros.graph", timeout=5.0)}
    topics = []
    for name, kind in sorted(link.description.get("streams", {}).items()):
        measured = link.rate(name)  # as received here, for the streams the dashboard follows
        topics.append({"name": name, "types": [kind], "publishers": 1, "subscribers": int(name in link.latest),
                       "age_s": None if link.age(name) is None else round(link.age(name), 3),
                       "rate_hz": round(measured[0], 2) if measured else None,
                       "bandwidth_bps": round(measured[1]) if measured else None})
    return {"source": "agent", "nodes": [f"/{link.name}/robot_agent"], "topics": topics}


def create_api(package, monitor: Monitor) -> ApiBlueprint:
    api = ApiBlueprint("diagnostics", __name__)
    view = package.permission("view")

    @api.before_request
    def _running():
        monitor.ensure_started()
        monitor.looked()

    @api.get("/illumination", permission=view, response=list[IlluminationReport],
             summary="Room illumination per camera: verdict (ok, too_dark, too_bright, unstable) and metrics")
    def illumination_report():
        return monitor.illumination_report()

    @api.get("/health", permission=view, response=DiagnosticsHealth,
             summary="Health of the dashboard's machine and process, and of every robot's host")
    def health():
        return {"dashboard": server_health(), "robots": robot_health(package.robots)}

    @api.get("/checks", permission=view, response=list[Check],
             summary="Every diagnostic check with its status (ok, warn, fail, unknown) and value")
    def all_checks():
        return monitor.evaluate()

    @api.get("/history", permission=view, query=HistoryQuery, response=list[Point],
             summary="One point per second (latency, frame age, luminance, CPU, temperature), last 10 minutes")
    def history(query: HistoryQuery):
        return monitor.history_since(query.since)

    @api.get("/events", permission=view, query=EventsQuery, response=list[Event],
             summary="The event log: every change of a check's status, newest first")
    def events(query: EventsQuery):
        return monitor.events(query.limit)

    @api.get("/ros/graph", permission=view, query=RobotQuery, response=dict[str, Any],
             summary="Nodes and topics (types, publisher and subscriber counts) of a robot")
    def ros_graph(query: RobotQuery):
        return graph_of(_link(package, query.robot))

    @api.get("/ros/echo", permission=view, query=EchoQuery, response=dict[str, Any],
             summary="Listen to a topic for a while: throttled samples, measured rate (Hz) and bandwidth")
    def ros_echo(query: EchoQuery):
        link = _link(package, query.robot)
        if "ros_echo" not in link.description.get("capabilities", []):
            raise Conflict(f"robot {query.robot!r} has no ROS backend", code="not_supported")
        try:
            return link.call("ros.echo", {"topic": query.topic, "seconds": query.seconds,
                                          "max_samples": query.max_samples}, timeout=query.seconds + 5)
        except Exception as exc:
            raise DomainError(str(exc), code="echo_failed") from exc

    @api.get("/bundle", permission=package.permission("bundle"),
             summary="A support bundle (zip): versions, packages, recent logs, settings without secrets, checks")
    def support_bundle():
        snap = support_snapshot()
        data = bundle.build(
            settings={"config": snap["config"], "settings_file": snap["settings_file"],
                      "saved_settings": snap["saved_settings"]},
            packages=snap["packages"], logs=list(_logs.lines), checks=monitor.evaluate(),
            health={"dashboard": server_health(),
                    "robots": robot_health(package.robots)},
            events=monitor.events(200), hide=snap["redact"])
        audit("diagnostics.bundle", "support bundle")
        name = time.strftime("robot-dashboard-support-%Y%m%d-%H%M%S.zip")
        return Response(data, mimetype="application/zip",
                        headers={"Content-Disposition": f'attachment; filename="{name}"'})

    return api


@hookimpl
def dashboard_settings_model(package):
    return Settings


@hookimpl
def dashboard_migrations(package):
    return [Migration(1, "event log", create_events_table)]


@hookimpl
def dashboard_setup(package):
    monitor = Monitor(package)
    _monitors[package.id] = monitor
    package.add_blueprint(create_api(package, monitor))
    if _logs not in logging.getLogger().handlers:
        logging.getLogger().addHandler(_logs)
    if package.robots is not None and package.robots.links:
        monitor.ensure_started()  # a robot's dashboard watches from the start


@hookimpl
def dashboard_page_context(package, page):
    monitor = _monitors[package.id]
    monitor.ensure_started()
    monitor.looked()
    robots = package.robots.links if package.robots else []
    return {"robot_names": [link.name for link in robots], "cameras": [key for key, _, _ in monitor.cameras()],
            "can_bundle": current_principal.can(package.permission("bundle"))}


@hookimpl
def dashboard_alerts(package):
    if not current_principal.can(package.permission("view")):
        return []
    monitor = _monitors.get(package.id)
    if monitor is None:
        return []
    monitor.ensure_started()
    url = url_for("cms.page", pkg=package.id, page="overview")
    return [{"id": c["id"], "level": "danger" if c["status"] == "fail" else "warning",
             "message": f"{c['name']}: {c['value']}" + (f" ({c['message']})" if c["message"] else ""),
             "url": url}
            for c in monitor.current if c["status"] in ("warn", "fail")]


@hookimpl
def dashboard_shutdown(package):
    monitor = _monitors.pop(package.id, None)
    if monitor:
        monitor.stop()
