"""Teleoperation: a control lease per robot, drive commands checked and forwarded to the robot
agent (whose deadman is the backstop), e-stop, and the drive page (touch, keyboard, gamepad)."""

from __future__ import annotations

import functools
import math
import time

from flask import request
from pydantic import BaseModel, Field

from dashboard.api import (ApiBlueprint, Conflict, Invalid, LinkError, NotFound, PackageNamespace, RateLimited,
                           Unavailable, audit, check, hookimpl, require, socket_principal)

from .connections import Connection, Connections
from .lease import Leases

CAMERA_STREAM = "camera/front"
MAX_ABS = 100.0  # anything larger is not a velocity, it is a bug or an attack
COMMAND_FACTOR = 1.5  # drive commands per second sent to the robot, x command_rate_hz
INPUT_FACTOR = 4  # events per second a connection may send, x command_rate_hz; beyond it floods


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
    telemetry: dict | None = None  # measured: wheels, tof, imu, battery (what the robot reports)


def _number(value) -> float | None:
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        return None
    value = float(value)
    return value if math.isfinite(value) and abs(value) <= MAX_ABS else None


def _seq(value) -> int | None:
    return value if isinstance(value, int) and not isinstance(value, bool) else None


class Teleop:
    def __init__(self, package, clock=time.monotonic):
        self.pkg = package
        self.leases = Leases(exists=lambda robot: self.link(robot) is not None,
                             timeout_s=lambda: self.settings.lease_timeout_s, clock=clock)
        self.connections = Connections(command_rate=lambda: self.settings.command_rate_hz * COMMAND_FACTOR,
                                       input_rate=lambda: self.settings.command_rate_hz * INPUT_FACTOR, clock=clock)

    @property
    def settings(self) -> Settings:
        return self.pkg.settings

    def link(self, robot: str):
        return self.pkg.robots.get(robot) if self.pkg.robots else None

    def state(self, robot: str, connection: str | None = None) -> dict:
        link = self.link(robot)
        if link is None:
            raise NotFound(f"no robot {robot!r}")
        lease = self.leases.view(robot, connection)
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
            "telemetry": {k: payload[k] for k in ("wheels", "tof", "imu", "battery") if k in payload} or None,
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

    def stop(self, robot: str, conn: Connection | None = None, seq: int | None = None, close: bool = False) -> None:
        """Stop ``robot`` now; no older command of ``conn`` follows the stop (see connections)."""
        link = self.link(robot)

        def send():
            if link is not None and link.online:
                try:
                    link.drive(0.0, 0.0)
                except LinkError:
                    pass  # the agent's deadman stops the robot anyway

        self.connections.stop(robot, send, conn, seq, close)


def for_robot(handler):
    """Count the event against its connection's input bound (a connection beyond it is cut off
    at once, before its backlog is handled: see connections), then resolve ``data["robot"]``
    to a linked robot's name, or answer not_found."""

    @functools.wraps(handler)
    def wrapper(self, data=None):
        conn = self.teleop.connections.get(request.sid)
        if conn is not None and not conn.inputs.take():
            self.cut_off(request.sid)
            raise RateLimited("this connection sent too many events; it was disconnected", code="flooding")
        robot = data.get("robot") if isinstance(data, dict) else None
        if not isinstance(robot, str) or self.teleop.link(robot) is None:
            raise NotFound(f"no robot {robot!r}")
        return handler(self, robot, data)

    return wrapper


class TeleopNamespace(PackageNamespace):
    """The Socket.IO adapter over the lease and the drive path."""

    def __init__(self, teleop: Teleop):
        super().__init__("/teleop")
        self.teleop = teleop
        self.watchers: dict[str, set[str]] = {}  # robot -> connections that joined it

    def connected(self, principal) -> None:
        self.teleop.connections.open(request.sid)

    # helpers
    def _broadcast(self, robot: str) -> None:
        """The new state to every connection watching ``robot``, each told whether it drives."""
        try:
            state = self.teleop.state(robot)
        except NotFound:
            return
        for sid in list(self.watchers.get(robot, ())):
            lease = self.teleop.leases.view(robot, sid)
            self.emit("state", {**state, "lease": lease}, room=sid)

    def _conn(self) -> Connection:
        conn = self.teleop.connections.get(request.sid)
        if conn is None:
            raise Conflict("this connection is closing", code="disconnected")
        return conn

    def cut_off(self, sid: str) -> None:
        """A flooding connection: its robot stops, its lease and requests go, it is disconnected."""
        conn = self.teleop.connections.close(sid)
        if conn is None:
            return  # another event of this connection cut it off already
        for robot in self.teleop.leases.dropped(sid):
            self.teleop.stop(robot, conn, close=True)
            self._broadcast(robot)
        conn.closed = True
        self.disconnect(sid)

    # events
    @require("teleop.view")
    @for_robot
    def on_join(self, robot, data):
        self.watchers.setdefault(robot, set()).add(request.sid)
        return {"ok": True, "state": self.teleop.state(robot, request.sid)}

    @require("teleop.view")
    @for_robot
    def on_ping(self, robot, data):
        """The page's round-trip probe (counted like every event), so a slow-link hold can clear."""
        return {"ok": True}

    @require("teleop.drive")
    @for_robot
    def on_acquire(self, robot, data):
        try:
            self.teleop.leases.acquire(robot, socket_principal().name, request.sid)
        finally:
            self._broadcast(robot)  # the driver sees the request, or everyone the new driver
        audit("teleop_acquire", robot)
        return {"ok": True, "state": self.teleop.state(robot, request.sid)}  # handled after any broadcast

    @require("teleop.drive")
    @for_robot
    def on_release(self, robot, data):
        if self.teleop.leases.release(robot, request.sid):
            self.teleop.stop(robot, self._conn())
        self._broadcast(robot)
        return {"ok": True}

    @require("teleop.drive")
    @for_robot
    def on_grant(self, robot, data):
        to = data.get("to")
        if not isinstance(to, str) or not to:
            raise Invalid("give 'to': the user who gets control")
        may_override = not self.teleop.leases.holds(robot, request.sid)
        if may_override:  # not the driver: only with the override, and a recent login
            check("teleop.override", socket_principal())
        self.teleop.leases.grant(robot, request.sid, to, may_override)
        self.teleop.stop(robot)
        audit("teleop_grant", robot, to=to)
        self._broadcast(robot)
        return {"ok": True}

    @require("teleop.override")
    @for_robot
    def on_takeover(self, robot, data):
        previous = self.teleop.leases.take_over(robot, socket_principal().name, request.sid)
        self.teleop.stop(robot)  # after the lease moved: no command of the previous driver follows
        audit("teleop_takeover", robot, previous=previous)
        self._broadcast(robot)
        return {"ok": True, "previous": previous, "state": self.teleop.state(robot, request.sid)}

    @require("teleop.drive")
    @for_robot
    def on_drive(self, robot, data):
        sid, conn, s = request.sid, self._conn(), self.teleop.settings
        if not conn.commands.take():
            raise RateLimited("too many commands")
        v, omega, seq = _number(data.get("v")), _number(data.get("omega")), _seq(data.get("seq"))
        if v is None or omega is None or seq is None:
            if self.teleop.leases.holds(robot, sid):
                self.teleop.stop(robot, conn)  # when in doubt, stop
            raise Invalid("v and omega must be finite numbers and seq an integer")
        if not self.teleop.leases.touch(robot, sid):
            holder = self.teleop.leases.view(robot)["holder"]
            raise Conflict(f"{holder} is driving" if holder else "take control first", code="not_driver")
        link = self.teleop.link(robot)
        held = self.teleop.hold_reason(link)
        if held:
            self.teleop.stop(robot, conn, seq)
            return {"ok": True, "seq": seq, "held": held, "applied": {"v": 0.0, "omega": 0.0}}
        v = max(-s.max_speed, min(s.max_speed, v))
        omega = max(-s.max_turn, min(s.max_turn, omega))
        sent = time.monotonic()
        try:
            link_seq = self.teleop.connections.drive(robot, conn, seq, lambda: self.teleop.leases.holds(robot, sid),
                                                     lambda: link.drive(v, omega))
        except LinkError as exc:
            raise Unavailable(str(exc), code="robot_unreachable") from None
        if link_seq is None:  # a newer command, or a stop, was handled first
            return {"ok": True, "seq": seq, "superseded": True, "held": None, "applied": None}
        ack = link.wait_ack(link_seq, timeout=0.25)
        if ack is None:
            return {"ok": True, "seq": seq, "held": "no acknowledgement from the robot", "applied": None}
        return {"ok": True, "seq": seq, "held": ack.held, "applied": {"v": ack.v, "omega": ack.omega},
                "robot_ms": round((time.monotonic() - sent) * 1000, 2)}

    @require("teleop.drive")
    @for_robot
    def on_reset(self, robot, data):
        """Put a simulated robot back at its start pose (the driver only; it is stopped first)."""
        if not self.teleop.leases.holds(robot, request.sid):
            raise Conflict("take control first", code="not_driver")
        link = self.teleop.link(robot)
        if "placement" not in (link.description.get("capabilities") or []):
            raise Invalid(f"{robot} is not a simulated robot: it cannot be reset", code="not_simulated")
        self.teleop.stop(robot, self._conn())
        try:
            pose = link.call("sim.reset", timeout=2.0)
        except LinkError as exc:
            raise Unavailable(str(exc), code="robot_unreachable") from None
        audit("teleop_reset", robot)
        return {"ok": True, "pose": pose}

    @require("teleop.drive")
    @for_robot
    def on_stop(self, robot, data):
        if self.teleop.leases.holds(robot, request.sid):
            self.teleop.stop(robot, self._conn(), _seq(data.get("seq")))
        return {"ok": True}

    def _latch(self, robot: str, send, action: str) -> dict:
        """Send an e-stop change to the robot, audit it, and show everyone the new state."""
        try:
            send(self.teleop.link(robot))
        except LinkError as exc:
            raise Unavailable(str(exc), code="robot_unreachable") from None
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
        sid = request.sid
        for watchers in self.watchers.values():
            watchers.discard(sid)
        conn = self.teleop.connections.close(sid)
        for robot in self.teleop.leases.dropped(sid):
            self.teleop.stop(robot, conn, close=True)
            self._broadcast(robot)
        if conn is not None:
            conn.closed = True


def create_blueprint(teleop: Teleop) -> ApiBlueprint:
    api = ApiBlueprint("teleop", __name__)

    @api.get("/<robot>/state", permission=teleop.pkg.permission("view"), response=TeleopState,
             summary="Pose, commanded and measured velocity, lease holder and e-stop of a robot")
    def robot_state(robot: str):
        return teleop.state(robot)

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
    cameras, resettable = [], False
    if chosen:
        link = package.robots.get(chosen)
        cameras = [f"{chosen}/{c.get('id')}" for c in link.description.get("cameras", [])]
        resettable = "placement" in (link.description.get("capabilities") or [])  # the simulator
    return {"robot_names": robots, "robot": chosen, "resettable": resettable, "camera_id": cameras[0] if cameras else None,
            "settings": package.settings,
            "state_url": url_for("teleop.robot_state", robot=chosen) if chosen else None,
            "camera_js": package.peer_static_url("camera", "camera-view.js")}
