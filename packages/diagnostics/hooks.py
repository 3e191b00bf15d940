"""Diagnostics hooks: a sampler that analyses a subsample of every camera's frames off the hot
path, and the REST view of the verdicts."""

from __future__ import annotations

import threading
import time

from typing import Any

import psutil
from pydantic import BaseModel, Field

from dashboard.api import ApiBlueprint, hookimpl

from . import illumination


class Settings(BaseModel):
    sample_hz: float = Field(2.0, gt=0, le=10, title="Illumination samples per second per camera")
    dark_mean: float = Field(50, ge=0, le=255, title="Too dark below this mean luminance (0-255)")
    bright_mean: float = Field(200, ge=0, le=255, title="Too bright above this mean luminance")
    max_under: float = Field(0.5, ge=0, le=1, title="Largest under-exposed fraction that is ok")
    max_over: float = Field(0.25, ge=0, le=1, title="Largest over-exposed fraction that is ok")
    unstable_std: float = Field(12, gt=0, le=100, title="Unstable above this std of the mean luminance")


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
    error: str | None = None


class Health(BaseModel):
    dashboard: dict[str, Any]
    robots: list[RobotHealth]


class Check(BaseModel):
    id: str
    name: str
    status: str  # ok | warn | fail | unknown
    value: Any = None
    message: str = ""


def dashboard_health(socketio) -> dict:
    from robot_agent.health import host_health

    proc = psutil.Process()
    with proc.oneshot():
        rss = proc.memory_info().rss
        try:
            sockets = len(proc.net_connections())
        except (psutil.AccessDenied, AttributeError):
            sockets = None
    clients = len(getattr(socketio.server.eio, "sockets", {}))
    return {"host": host_health(), "process": {"pid": proc.pid, "rss": rss, "open_sockets": sockets,
                                               "threads": proc.num_threads(), "socketio_clients": clients}}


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


def _grade(value, warn, fail, higher_is_worse=True) -> str:
    if value is None:
        return "unknown"
    worse = (lambda a, b: a >= b) if higher_is_worse else (lambda a, b: a <= b)
    return "fail" if worse(value, fail) else "warn" if worse(value, warn) else "ok"


def checks(sampler, socketio) -> list[dict]:
    """Every check with its status and value (thresholds: diagnostics settings and defaults)."""
    out = []
    dash = dashboard_health(socketio)["host"]
    out.append({"id": "dashboard.cpu", "name": "Dashboard CPU", "value": dash["cpu"]["percent"],
                "status": _grade(dash["cpu"]["percent"], 85, 97), "message": "percent of all cores"})
    out.append({"id": "dashboard.disk", "name": "Dashboard disk", "value": dash["disk"]["percent"],
                "status": _grade(dash["disk"]["percent"], 90, 97), "message": "percent used of /"})
    for r in robot_health(sampler.pkg.robots):
        rid = r["name"]
        out.append({"id": f"{rid}.link", "name": f"{rid} link", "value": r["status"],
                    "status": "ok" if r["status"] == "online" else "fail"})
        out.append({"id": f"{rid}.latency", "name": f"{rid} link latency", "value": r["latency_ms"],
                    "status": _grade(r["latency_ms"], 50, 200), "message": "ms, median round trip"})
        battery = (r["battery"] or {}).get("percentage")
        out.append({"id": f"{rid}.battery", "name": f"{rid} battery", "value": battery,
                    "status": _grade(battery, 20, 10, higher_is_worse=False), "message": "percent"})
        temps = list(((r["host"] or {}).get("temperatures") or {}).values())
        hottest = max(temps) if temps else None
        out.append({"id": f"{rid}.temperature", "name": f"{rid} temperature", "value": hottest,
                    "status": _grade(hottest, 70, 80), "message": "degrees C, hottest sensor"})
    for report in sampler.report():
        verdict = report["verdict"]
        out.append({"id": f"{report['camera']}.illumination", "name": f"{report['camera']} illumination",
                    "value": verdict, "status": {"ok": "ok", "unknown": "unknown"}.get(verdict, "fail"),
                    "message": report.get("reason", "")})
    return out


class Sampler:
    def __init__(self, package):
        self.pkg = package
        self.monitors: dict[str, illumination.IlluminationMonitor] = {}
        self._seen: dict[str, int] = {}
        self._stop = threading.Event()

    def thresholds(self) -> illumination.Thresholds:
        s = self.pkg.settings
        return illumination.Thresholds(dark_mean=s.dark_mean, bright_mean=s.bright_mean, max_under=s.max_under,
                                       max_over=s.max_over, unstable_std=s.unstable_std)

    def _run(self, app) -> None:
        with app.app_context():
            while not self._stop.wait(1.0 / self.pkg.settings.sample_hz):
                try:
                    self.sample_once()
                except Exception:  # a sampling problem must not end the sampler
                    self.pkg.log.exception("illumination sampling failed")

    def sample_once(self) -> None:
        robots = self.pkg.robots
        if robots is None:
            return
        for link in robots.links:
            for cam in link.description.get("cameras", []):
                stream = cam.get("stream")
                if not isinstance(stream, str):
                    continue
                link.subscribe(stream)  # idempotent
                frame = link.latest.get(stream)
                key = f"{link.name}/{cam.get('id', 'camera')}"
                if frame is None or self._seen.get(key) == frame.seq:
                    continue
                self._seen[key] = frame.seq
                monitor = self.monitors.setdefault(key, illumination.IlluminationMonitor())
                monitor.thresholds = self.thresholds()
                try:
                    monitor.add(illumination.analyse_jpeg(frame.payload, frame.stamp, monitor.thresholds))
                except ValueError:
                    self.pkg.log.warning("camera %s sent a frame that does not decode", key)

    def report(self) -> list[dict]:
        out = []
        for key, monitor in sorted(self.monitors.items()):
            v = monitor.verdict()
            stamp = v.pop("stamp", None)
            out.append({"camera": key, **v, "age_s": None if stamp is None else round(time.time() - stamp, 3)})
        return out

    def start(self):
        from flask import current_app

        threading.Thread(target=self._run, args=(current_app._get_current_object(),),
                         name="illumination-sampler", daemon=True).start()

    def stop(self):
        self._stop.set()


_samplers: dict[str, Sampler] = {}


@hookimpl
def dashboard_settings_model(package):
    return Settings


@hookimpl
def dashboard_setup(package):
    sampler = Sampler(package)
    _samplers[package.id] = sampler
    api = ApiBlueprint("diagnostics", __name__)

    @api.get("/illumination", permission=package.permission("view"), response=list[IlluminationReport],
             summary="Room illumination per camera: verdict (ok, too_dark, too_bright, unstable) and metrics")
    def illumination_report():
        return sampler.report()

    @api.get("/health", permission=package.permission("view"), response=Health,
             summary="Health of the dashboard's machine and process, and of every robot's host")
    def health():
        from flask import current_app

        socketio = current_app.extensions["socketio"]
        return {"dashboard": dashboard_health(socketio), "robots": robot_health(package.robots)}

    @api.get("/checks", permission=package.permission("view"), response=list[Check],
             summary="Every diagnostic check with its status (ok, warn, fail, unknown) and value")
    def all_checks():
        from flask import current_app

        return checks(sampler, current_app.extensions["socketio"])

    package.add_blueprint(api)
    if package.robots is not None and package.robots.links:
        sampler.start()  # only a dashboard linked to robots has frames to sample


@hookimpl
def dashboard_shutdown(package):
    sampler = _samplers.pop(package.id, None)
    if sampler:
        sampler.stop()
