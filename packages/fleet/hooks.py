"""The fleet: every linked robot on one page, for an operator machine with many robots. One
snapshot per period (watcher.py) is shared by every viewer; the REST route encodes it once per
period and per kind of viewer (which links they may follow), not once per request."""

from __future__ import annotations

import hashlib
import json
import threading

from flask import Response, current_app, request, url_for
from pydantic import BaseModel, Field, TypeAdapter

from dashboard.api import ApiBlueprint, Unavailable, current_principal, hookimpl

from .watcher import FleetWatcher

DRIVE_PAGE = ("teleop", "drive", "teleop.view")  # package, page, permission: the Drive page, when active
CAMERA_STREAM = ("camera", "camera.mjpeg", "camera.view")  # package, endpoint, permission: the live MJPEG


class Settings(BaseModel):
    refresh_s: float = Field(1.0, ge=0.25, le=10, title="The fleet's state is read every (s)")
    page_poll_s: float = Field(2.0, ge=0.5, le=60, title="The Fleet page asks for it every (s)")
    battery_every_s: float = Field(10, ge=2, le=300, title="Each robot's battery is read every (s)")


class CameraState(BaseModel):
    id: str  # "robot/camera", as the camera package names it
    camera: str
    fps: float | None  # frames per second arriving now; None while nobody watches it
    age_ms: float | None  # how old its newest frame is
    live: bool


class RobotUrls(BaseModel):
    drive: str | None = None  # the Drive page for this robot (teleop active, and the viewer may see it)
    camera: str | None = None  # its live MJPEG stream (camera active, the viewer may watch, robot online)


class FleetRobot(BaseModel):
    name: str
    address: str
    online: bool
    state: str = Field(description="offline, estop or online")
    since: float = Field(description="UNIX time the robot went online or offline as this dashboard saw it "
                                     "(its start, for a robot that has not changed since)")
    estop: bool | None = Field(description="latched e-stop; None before the robot first answered")
    estop_reason: str | None
    moving: bool | None = Field(description="the robot's safety output is not zero")
    checked_at: float | None = Field(description="UNIX time the robot last answered a state read")
    battery: float | None = Field(description="percent, where the robot reports it")
    latency_ms: float | None = Field(description="median link round trip")
    error: str | None = Field(description="why the link is down, while offline")
    camera: CameraState | None
    urls: RobotUrls = RobotUrls()


class FleetCounts(BaseModel):
    offline: int
    estop: int
    online: int


class FleetSnapshot(BaseModel):
    seq: int = Field(description="rises with every snapshot")
    generated_at: float = Field(description="UNIX time it was made")
    period_s: float
    counts: FleetCounts
    robots: list[FleetRobot] = Field(description="offline first, then e-stopped, then by name")


SNAPSHOT = TypeAdapter(FleetSnapshot)


class Encoded:
    """The response body per snapshot and per kind of viewer (may they follow Drive or camera
    links; the app's script root), made by the first request that needs it."""

    def __init__(self):
        self._lock = threading.Lock()
        self._seq: int | None = None
        self._bodies: dict[tuple, bytes] = {}

    def body(self, snapshot: dict, key: tuple, urls_for, names: frozenset[str]) -> bytes:
        """``names``: the robots this viewer may see (all of them, but for a robot scope)."""
        with self._lock:
            if self._seq != snapshot["seq"]:
                self._seq, self._bodies = snapshot["seq"], {}
            body = self._bodies.get((key, names))
            if body is None:
                shown = {**snapshot, "robots": [{**r, "urls": urls_for(r)} for r in snapshot["robots"]
                                                if r["name"] in names]}
                # validated once per snapshot and kind: the OpenAPI document stays truthful
                body = json.dumps(SNAPSHOT.dump_python(SNAPSHOT.validate_python(shown), mode="json"),
                                  separators=(",", ":")).encode()
                self._bodies[key, names] = body
            return body


def _active(package) -> set[str]:
    return {pid for pid, _ in package.peers()}


def robot_urls(package):
    """Per robot, the links this viewer may follow (url_for, only for active packages)."""
    active = _active(package)
    drive = DRIVE_PAGE[0] in active and current_principal.can(DRIVE_PAGE[2])
    camera = CAMERA_STREAM[0] in active and current_principal.can(CAMERA_STREAM[2])

    def urls_for(row: dict) -> dict:
        urls = {}
        if drive:
            urls["drive"] = url_for("cms.page", pkg=DRIVE_PAGE[0], page=DRIVE_PAGE[1], robot=row["name"])
        if camera and row.get("camera") and row["online"]:
            urls["camera"] = url_for(CAMERA_STREAM[1], robot=row["name"], camera=row["camera"]["camera"])
        return urls

    return (drive, camera, request.script_root), urls_for


def create_blueprint(package, watcher: FleetWatcher) -> ApiBlueprint:
    api = ApiBlueprint("fleet", __name__)
    encoded = Encoded()

    @api.get("/robots", permission=package.permission("view"), response=FleetSnapshot,
             summary="Every linked robot's state (one snapshot, shared by all viewers)",
             description="Remade every `refresh_s` (setting); `seq` rises with each. Sorted offline first, "
                         "then e-stopped. Answers 304 to If-None-Match with the current ETag.")
    def robots():
        snapshot = watcher.snapshot()
        if snapshot is None:
            raise Unavailable("the fleet's state is not read yet, try again", code="not_ready")
        key, urls_for = robot_urls(package)
        # the snapshot is everyone's; in a request, package.robots are the viewer's (a robot scope)
        names = frozenset(link.name for link in package.robots.links) if package.robots else frozenset()
        body = encoded.body(snapshot, key, urls_for, names)
        scope = hashlib.sha256("\n".join(sorted(names)).encode()).hexdigest()[:8]
        tag = f'{snapshot["seq"]}-{int(key[0])}{int(key[1])}-{scope}'
        headers = {"ETag": f'"{tag}"', "Cache-Control": "no-cache"}
        if request.if_none_match.contains(tag):
            return Response(status=304, headers=headers)
        return Response(body, mimetype="application/json", headers=headers)

    return api


_running: dict[int, FleetWatcher] = {}  # per Package (tests build many apps in one process)


@hookimpl
def dashboard_settings_model(package):
    return Settings


@hookimpl
def dashboard_setup(package):
    watcher = FleetWatcher(links=lambda: package.robots.links if package.robots else [],
                           period_s=lambda: package.settings.refresh_s,
                           battery_every_s=lambda: package.settings.battery_every_s)
    package.add_blueprint(create_blueprint(package, watcher))
    watcher.start(current_app._get_current_object().app_context)
    _running[id(package)] = watcher


@hookimpl
def dashboard_shutdown(package):
    watcher = _running.pop(id(package), None)
    if watcher is not None:
        watcher.stop()


@hookimpl
def dashboard_page_context(package, page):
    return {"snapshot_url": url_for("fleet.robots"), "poll_ms": int(package.settings.page_poll_s * 1000)}
