"""Teleoperation: a control lease per robot, drive commands checked and forwarded to the robot
agent (whose deadman is the backstop), e-stop, and the drive page (touch, keyboard, gamepad)."""

from __future__ import annotations

import functools
import math
import threading
import time

from flask import request
from pydantic import BaseModel, Field

from dashboard.api import (ApiBlueprint, PackageNamespace, audit, hookimpl, not_found, require,
                           socket_principal)

from .lease import LeaseError, Leases

CAMERA_STREAM = "camera/front"
MAX_ABS = 100.0  # anything larger is not a velocity, it is a bug or an attack


class Settings(BaseModel):
    max_speed: float = Field(0.5, gt=0, le=2.0, title="Maximum speed (m/s)")
    max_turn: float = Field(4.0, gt=0, le=10.0, title="Maximum turn rate (rad/s)")
    lease_timeout_s: float = Field(30, ge=5, le=3600, title="Control lease lapses after (s) without commands")
    stale_video_s: float = Field(0.5, ge=0.1, le=5, title="Hold motion when the video is older than (s)")
    max_rtt_ms: float = Field(250, ge=10, le=5000, title="Hold motion when the link round trip exceeds (ms)")
    command_rate_hz: float = Field(20, ge=5, le=30, title="Commands per second while driving")


class Velocity(BaseModel):
    v: float | None
    omega: float | None


class Pose(BaseModel):
    x: float
    y: float
    yaw: float


class LeaseInfo(BaseModel):
    holder: str | None
    since: float | None
    requests: list[str]


class TeleopState(BaseModel):
    robot: str
    online: bool
    pose: Pose | None
    commanded: Velocity | None
    measured: Velocity | None
    lease: LeaseInfo
    estop: bool | None
    estop_reason: str | None = None


def _number(value) -> float | None:
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        return None
    value = float(value)
    return value if math.isfinite(value) and abs(value) <= MAX_ABS else None


def _error(code: str, message: str, status: int = 422) -> dict:
    return {"ok": False, "error": {"code": code, "message": message, "status": status}}


class RateLimit:
    """Per connection: at most ``rate`` commands per second on average (burst of one second)."""

    def __init__(self):
        self._buckets: dict[str, tuple[float, float]] = {}
        self._lock = threading.Lock()

    def allow(self, key: str, rate: float) -> bool:
        now = time.monotonic()
        with self._lock:
            tokens, at = self._buckets.get(key, (rate, now))
            tokens = min(rate, tokens + (now - at) * rate)
            ok = tokens >= 1
            self._buckets[key] = (tokens - 1 if ok else tokens, now)
            return ok

    def forget(self, key: str) -> None:
        with self._lock:
            self._buckets.pop(key, None)


class Teleop:
    def __init__(self, package):
        self.pkg = package
        self.leases = Leases(timeout_s=lambda: self.settings.lease_timeout_s)
        self.rate = RateLimit()

    @property
    def settings(self) -> Settings:
        return self.pkg.settings

    def link(self, robot: str):
        return self.pkg.robots.get(robot) if self.pkg.robots else None

    def state(self, robot: str) -> dict:
        link = self.link(robot)
        lease = self.leases.get(robot).public()
        if link is None:
            raise KeyError(robot)
        telemetry = link.wanted("telemetry")  # pose and measured velocity flow while someone looks
        payload = telemetry.payload if telemetry is not None and isinstance(telemetry.payload, dict) else {}
        safety = None
        if link.online:
            try:
                safety = link.call("state", timeout=1.0)["safety"]
            except Exception:
                safety = None
        return {
            "robot": robot, "online": link.online, "pose": payload.get("pose"),
            "commanded": (safety or {}).get("commanded"), "measured": payload.get("velocity"),
            "lease": lease, "estop": None if safety is None else safety["estop"],
            "estop_reason": None if safety is None else safety.get("estop_reason"),
        }

    def hold_reason(self, link) -> str | None:
        """Why motion must be held right now, from what the dashboard itself sees."""
        s = self.settings
        if not link.online:
            return "the robot is offline"
        cameras = link.description.get("cameras") or []
        if cameras:
            stream = cameras[0].get("stream", CAMERA_STREAM)
            link.subscribe(stream)  # idempotent: the dashboard must see the video to judge it
            age = link.age(stream)
            if age is None:
                return "waiting for video"
            if age > s.stale_video_s:
                return f"video is stale ({age * 1000:.0f} ms old)"
        rtt = link.latency_ms()
        if rtt is not None and rtt > s.max_rtt_ms:
            return f"the robot link is slow ({rtt:.0f} ms round trip)"
        return None


def for_robot(handler):
    """Resolve ``data["robot"]`` to a linked robot's name, or answer not_found."""

    @functools.wraps(handler)
    def wrapper(self, data=None):
        robot = data.get("robot") if isinstance(data, dict) else None
        if not isinstance(robot, str) or self.t.link(robot) is None:
            return _error("not_found", f"no robot {robot!r}", 404)
        return handler(self, robot, data)

    return wrapper


class TeleopNamespace(PackageNamespace):
    def __init__(self, teleop: Teleop):
        super().__init__("/teleop")
        self.t = teleop

    # helpers
    def _broadcast(self, robot: str) -> None:
        try:
            self.emit("state", self.t.state(robot), room=f"robot:{robot}")
        except KeyError:
            pass

    def _stop(self, robot: str) -> None:
        link = self.t.link(robot)
        if link is not None and link.online:
            try:
                link.drive(0.0, 0.0)
            except Exception:
                pass  # the agent's deadman stops the robot anyway

    # events
    @require("teleop.view")
    @for_robot
    def on_join(self, robot, data):
        from flask_socketio import join_room

        join_room(f"robot:{robot}")
        return {"ok": True, "state": self.t.state(robot)}

    @require("teleop.drive")
    @for_robot
    def on_acquire(self, robot, data):
        me = socket_principal().name
        try:
            self.t.leases.acquire(robot, me, request.sid)
        except LeaseError as exc:
            self._broadcast(robot)
            return _error("lease_held", str(exc), 409)
        audit("teleop_acquire", robot)
        self._broadcast(robot)
        return {"ok": True}

    @require("teleop.drive")
    @for_robot
    def on_release(self, robot, data):
        if self.t.leases.release(robot, socket_principal().name):
            self._stop(robot)
        self._broadcast(robot)
        return {"ok": True}

    @require("teleop.drive")
    @for_robot
    def on_grant(self, robot, data):
        to = data.get("to")
        if not isinstance(to, str) or not to:
            return _error("invalid", "give 'to': the user who gets control")
        p = socket_principal()
        try:
            self.t.leases.grant(robot, p.name, to, p.can("teleop.override"))
        except LeaseError as exc:
            return _error("forbidden", str(exc), 403)
        self._stop(robot)
        audit("teleop_grant", robot, to=to)
        self._broadcast(robot)
        return {"ok": True}

    @require("teleop.override")
    @for_robot
    def on_takeover(self, robot, data):
        self._stop(robot)
        _, previous = self.t.leases.take_over(robot, socket_principal().name, request.sid)
        audit("teleop_takeover", robot, previous=previous)
        self._broadcast(robot)
        return {"ok": True, "previous": previous}

    @require("teleop.drive")
    @for_robot
    def on_drive(self, robot, data):
        me, sid = socket_principal().name, request.sid
        s = self.t.settings
        if not self.t.rate.allow(sid, s.command_rate_hz * 1.5):
            return _error("rate_limited", "too many commands", 429)
        v, omega, seq = _number(data.get("v")), _number(data.get("omega")), data.get("seq")
        if v is None or omega is None or not isinstance(seq, int) or isinstance(seq, bool):
            if self.t.leases.get(robot).holder == me:
                self._stop(robot)  # when in doubt, stop
            return _error("invalid", "v and omega must be finite numbers and seq an integer")
        if not self.t.leases.touch(robot, me, sid):
            holder = self.t.leases.get(robot).holder
            return _error("not_driver", f"{holder} is driving" if holder else "take control first", 409)
        link = self.t.link(robot)
        held = self.t.hold_reason(link)
        if held:
            self._stop(robot)
            return {"ok": True, "seq": seq, "held": held, "applied": {"v": 0.0, "omega": 0.0}}
        v = max(-s.max_speed, min(s.max_speed, v))
        omega = max(-s.max_turn, min(s.max_turn, omega))
        sent = time.monotonic()
        try:
            link_seq = link.drive(v, omega)
        except Exception as exc:
            return _error("robot_unreachable", str(exc), 503)
        ack = link.wait_ack(link_seq, timeout=0.25)
        if ack is None:
            return {"ok": True, "seq": seq, "held": "no acknowledgement from the robot", "applied": None}
        return {"ok": True, "seq": seq, "held": ack.held, "applied": {"v": ack.v, "omega": ack.omega},
                "robot_ms": round((time.monotonic() - sent) * 1000, 2)}

    @require("teleop.drive")
    @for_robot
    def on_stop(self, robot, data):
        if self.t.leases.get(robot).holder == socket_principal().name:
            self._stop(robot)
        return {"ok": True}

    def _latch(self, robot: str, send, action: str) -> dict:
        """Send an e-stop change to the robot, audit it, and show everyone the new state."""
        try:
            send(self.t.link(robot))
        except Exception as exc:
            return _error("robot_unreachable", str(exc), 503)
        audit(action, robot)
        time.sleep(0.05)  # the agent's e-stop event arrives before the state is broadcast
        self._broadcast(robot)
        return {"ok": True}

    @require("teleop.view")
    @for_robot
    def on_estop(self, robot, data):
        who = socket_principal().name
        return self._latch(robot, lambda link: link.estop(f"e-stop by {who}"), "teleop_estop")

    @require("teleop.override")
    @for_robot
    def on_clear_estop(self, robot, data):
        return self._latch(robot, lambda link: link.clear_estop(), "teleop_clear_estop")

    def disconnected(self) -> None:
        self.t.rate.forget(request.sid)
        for robot in self.t.leases.dropped(request.sid):
            self._stop(robot)
            self._broadcast(robot)


def create_blueprint(teleop: Teleop) -> ApiBlueprint:
    api = ApiBlueprint("teleop", __name__)

    @api.get("/<robot>/state", permission=teleop.pkg.permission("view"), response=TeleopState,
             summary="Pose, commanded and measured velocity, lease holder and e-stop of a robot")
    def robot_state(robot: str):
        try:
            return teleop.state(robot)
        except KeyError:
            raise not_found(f"robot {robot!r}") from None

    return api


@hookimpl
def dashboard_settings_model(package):
    return Settings


@hookimpl
def dashboard_setup(package):
    teleop = Teleop(package)
    package.add_blueprint(create_blueprint(teleop))
    package.add_namespace(TeleopNamespace(teleop))


@hookimpl
def dashboard_page_context(package, page):
    from flask import url_for

    robots = [link.name for link in package.robots.links] if package.robots else []
    chosen = request.args.get("robot") or (robots[0] if robots else None)
    if chosen not in robots:
        chosen = robots[0] if robots else None
    cameras = []
    if chosen:
        link = package.robots.get(chosen)
        cameras = [f"{chosen}/{c.get('id')}" for c in link.description.get("cameras", [])]
    return {"robots": robots, "robot": chosen, "camera_id": cameras[0] if cameras else None,
            "settings": package.settings,
            "state_url": url_for("teleop.robot_state", robot=chosen) if chosen else None,
            "camera_js": url_for("cms.package_static", pkg="camera", filename="camera-view.js")}
