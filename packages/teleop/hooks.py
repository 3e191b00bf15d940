"""Teleoperation: a control lease per robot, drive commands checked and forwarded to the robot
agent (whose deadman is the backstop), e-stop, and the drive page (touch, keyboard, gamepad)."""

from __future__ import annotations

import functools
import math
import threading
import time
from pathlib import Path

from flask import current_app, request, send_file, url_for
from pydantic import BaseModel, Field

from dashboard.api import (ApiBlueprint, Conflict, Forbidden, Invalid, LinkError, NotFound, PackageNamespace,
                           RateLimited, Unavailable, audit, check, current_principal, hookimpl, require,
                           socket_principal)

from .connections import Connection, Connections
from . import lease
from .lease import Leases
from .recording import RecordingFiles, TeleopRecording
from .state_loop import StateLoop

CAMERA_STREAM = "camera/front"
MAX_ABS = 100.0  # anything larger is not a velocity, it is a bug or an attack
LED_NAMES = ("front_left", "back_left", "center", "back_right", "front_right")  # docs/robot-agent.md
VIEWER_ENDPOINT = "autolab_mount.viewer_files"  # the Autolab's rerun web viewer, when it is active
COMMAND_FACTOR = 1.5  # drive commands per second sent to the robot, x command_rate_hz
INPUT_FACTOR = 4  # events per second a connection may send, x command_rate_hz; beyond it floods


class Settings(BaseModel):
    max_speed: float = Field(0.5, gt=0, le=2.0, title="Maximum speed (m/s)")
    max_turn: float = Field(4.0, gt=0, le=10.0, title="Maximum turn rate (rad/s)")
    lease_timeout_s: float = Field(30, ge=5, le=3600, title="Control lease lapses after (s) without commands")
    hand_on: bool = Field(False, title="When the driver releases or leaves, the first who asked drives next (a queue)")
    stale_video_s: float = Field(0.5, ge=0.1, le=5, title="Hold motion when the video is older than (s)")
    max_rtt_ms: float = Field(250, ge=10, le=5000, title="Hold motion when the link round trip exceeds (ms)")
    command_rate_hz: float = Field(20, ge=5, le=30, title="Commands per second while driving")
    record_max_s: float = Field(600, ge=10, le=3600, title="A drive recording stops after (s)")
    record_max_mb: float = Field(500, ge=1, le=4096, title="A drive recording stops at (MiB)")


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
    rev: int | None = None  # rises with every lease read: the page keeps the newest it was told


class RecordingInfo(BaseModel):
    id: str
    robot: str
    user: str
    started: float
    ended: float | None
    duration_s: float
    frames: int
    poses: int
    commands: int
    size: int
    recording: bool
    stopped_because: str | None
    urls: dict[str, str] = {}


class TeleopState(BaseModel):
    robot: str
    online: bool
    pose: Pose | None
    pose_source: str | None = None  # the stream it comes from: localization (map frame) or telemetry
    commanded: Velocity | None
    measured: Velocity | None
    lease: LeaseInfo
    estop: bool | None
    estop_reason: str | None = None
    telemetry: dict | None = None  # measured: wheels, tof, imu, battery (what the robot reports)
    leds: dict | None = None  # the colours the robot reports, {name: {r, g, b}}
    recording: RecordingInfo | None = None  # the drive recording running on this robot


def _number(value) -> float | None:
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        return None
    value = float(value)
    return value if math.isfinite(value) and abs(value) <= MAX_ABS else None


def _seq(value) -> int | None:
    return value if isinstance(value, int) and not isinstance(value, bool) else None


def led_colours(value) -> dict[str, dict[str, float]]:
    """``{name: {r, g, b}}`` with known LED names and finite channels in [0, 1]; else Invalid."""
    if not isinstance(value, dict) or not value:
        raise Invalid(f"give 'leds': {{name: {{r, g, b}}}} for some of {', '.join(LED_NAMES)}")
    clean = {}
    for name, colour in value.items():
        if name not in LED_NAMES:
            raise Invalid(f"no LED {name!r}: the LEDs are {', '.join(LED_NAMES)}")
        if not isinstance(colour, dict) or set(colour) != {"r", "g", "b"}:
            raise Invalid(f"LED {name}: give exactly r, g and b")
        channels = {k: _number(colour[k]) for k in ("r", "g", "b")}
        if any(c is None or not 0.0 <= c <= 1.0 for c in channels.values()):
            raise Invalid(f"LED {name}: r, g and b are numbers from 0 to 1")
        clean[name] = channels
    return clean


def described_map(link) -> dict | None:
    """The robot's map as it describes it (gd1 tiles and tile size), if it is well formed."""
    m = link.description.get("map")
    if not isinstance(m, dict) or _number(m.get("tile_size")) is None or m["tile_size"] <= 0:
        return None
    tiles = m.get("tiles")
    if (not isinstance(tiles, list) or not tiles or not all(isinstance(r, list) and r for r in tiles)
            or not all(isinstance(c, str) for r in tiles for c in r)):
        return None
    return {"name": str(m.get("name", "map")), "tile_size": float(m["tile_size"]), "tiles": tiles}


def pose_stream(link) -> str | None:
    """Where the robot's pose comes from: an overhead localization (the map frame) if it has
    one, else its own telemetry; None for a robot that reports no pose stream."""
    streams = link.description.get("streams") or {}
    return next((s for s in ("localization", "telemetry") if s in streams), None)


class Teleop:
    def __init__(self, package, clock=time.monotonic):
        self.pkg = package
        self.leases = Leases(exists=lambda robot: self.link(robot) is not None,
                             timeout_s=lambda: self.settings.lease_timeout_s, clock=clock,
                             store=lease.store_for(package.db),  # shared by dashboard processes on PostgreSQL
                             hand_on=lambda: self.settings.hand_on)
        self.connections = Connections(command_rate=lambda: self.settings.command_rate_hz * COMMAND_FACTOR,
                                       input_rate=lambda: self.settings.command_rate_hz * INPUT_FACTOR, clock=clock)
        self.files = RecordingFiles(Path(package.data_dir) / "recordings")
        self.recordings: dict[str, TeleopRecording] = {}  # robot -> its running recording
        self._recordings_lock = threading.Lock()
        self._rev, self._rev_lock = 0, threading.Lock()

    @property
    def settings(self) -> Settings:
        return self.pkg.settings

    def link(self, robot: str):
        return self.pkg.robots.get(robot) if self.pkg.robots else None

    def lease_view(self, robot: str, connection: str | None = None) -> dict:
        """The lease as ``connection`` sees it, numbered: a later read has a higher ``rev`` (one
        lock over the count and the read), so a page that keeps only the highest it got never
        takes a state read before its acquire, delivered after it, for the newer news."""
        with self._rev_lock:
            self._rev += 1
            return {**self.leases.view(robot, connection), "rev": self._rev}

    def state(self, robot: str, connection: str | None = None) -> dict:
        link = self.link(robot)
        if link is None:
            raise NotFound(f"no robot {robot!r}")
        lease = self.lease_view(robot, connection)
        telemetry = link.wanted("telemetry")  # pose and measured velocity flow while someone looks
        payload = telemetry.payload if telemetry is not None and isinstance(telemetry.payload, dict) else {}
        pose, source = payload.get("pose"), "telemetry" if isinstance(payload.get("pose"), dict) else None
        if pose_stream(link) == "localization":
            located = link.wanted("localization")
            if located is not None and isinstance(located.payload, dict):
                pose, source = located.payload, "localization"
        if isinstance(pose, dict) and all(_number(pose.get(k)) is not None for k in ("x", "y", "yaw")):
            pose = {k: float(pose[k]) for k in ("x", "y", "yaw")}
        else:
            pose, source = None, None
        safety = None
        if link.online:
            try:
                safety = link.call("state", timeout=1.0)["safety"]
            except Exception:
                safety = None
        return {
            "robot": robot, "online": link.online, "pose": pose, "pose_source": source,
            "commanded": (safety or {}).get("commanded"), "measured": payload.get("velocity"),
            "lease": lease, "estop": None if safety is None else safety["estop"],
            "estop_reason": None if safety is None else safety.get("estop_reason"),
            "telemetry": {k: payload[k] for k in ("wheels", "tof", "imu", "battery") if k in payload} or None,
            "leds": payload.get("leds") if isinstance(payload.get("leds"), dict) else None,
            "recording": self.recording_info(robot),
        }

    # -- recordings --------------------------------------------------------------------------------
    def recording_info(self, robot: str) -> dict | None:
        rec = self.recordings.get(robot)
        return None if rec is None else rec.info()

    def start_recording(self, robot: str, user: str, connection: str) -> dict:
        link = self.link(robot)
        folder = self.files.folder(robot)
        if folder is None:
            raise Invalid(f"robot name {robot!r} cannot name a folder: recording refused", code="bad_robot_name")
        with self._recordings_lock:
            if robot in self.recordings:
                raise Conflict(f"{robot} is being recorded already", code="recording")
            s = self.settings
            rec = TeleopRecording(folder, link, user, connection, s.record_max_s, int(s.record_max_mb * 2**20),
                                  pose_stream(link), described_map(link))
            self.recordings[robot] = rec
        return rec.info()

    def stop_recording(self, robot: str, reason: str, watched: bool = True) -> dict | None:
        """Stop ``robot``'s recording, if one runs; ``watched``: a Drive page still shows the robot."""
        with self._recordings_lock:
            rec = self.recordings.get(robot)
        if rec is None:
            return None
        info = rec.stop(reason, keep_streams=watched)  # the first call only; listed as running until closed
        with self._recordings_lock:
            if self.recordings.get(robot) is rec:
                del self.recordings[robot]
        return info

    def check_recordings(self, watched: set[str]) -> list[str]:
        """Stop the recordings that must end now; the robots whose recording stopped."""
        ended = []
        for robot, rec in list(self.recordings.items()):
            link = self.link(robot)
            reason = ("the robot went offline" if link is None or not link.online
                      else "the lease ended" if not self.leases.holds(robot, rec.connection)
                      else rec.over_bound())
            if reason and self.stop_recording(robot, reason, robot in watched) is not None:
                ended.append(robot)
        return ended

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
        self.loop = StateLoop(watched=lambda: [r for r, sids in list(self.watchers.items()) if sids],
                              read=teleop.state, push=self._push, housekeeping=self._housekeeping)

    def connected(self, principal) -> None:
        self.teleop.connections.open(request.sid)

    # helpers
    def _push(self, robot: str, state: dict) -> None:
        """``state`` to every connection watching ``robot``, each told whether it drives."""
        for sid in list(self.watchers.get(robot, ())):
            self.emit("state", {**state, "lease": self.teleop.lease_view(robot, sid)}, room=sid)

    def _broadcast(self, robot: str) -> None:
        """The new state now (after a lease or e-stop change), not at the next beat."""
        try:
            state = self.teleop.state(robot)
        except NotFound:
            return
        self._push(robot, state)

    def _housekeeping(self) -> None:
        watched = {r for r, sids in list(self.watchers.items()) if sids}
        for robot in self.teleop.check_recordings(watched):
            self._broadcast(robot)

    def _end_recording(self, robot: str, reason: str) -> None:
        if self.teleop.stop_recording(robot, reason, bool(self.watchers.get(robot))) is not None:
            audit("teleop_record_stop", robot, reason=reason)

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
            self._end_recording(robot, "the lease ended")
            self._broadcast(robot)
        conn.closed = True
        self.disconnect(sid)

    # events
    @require("teleop.view")
    @for_robot
    def on_join(self, robot, data):
        self.watchers.setdefault(robot, set()).add(request.sid)
        # the state comes pushed from now on; the loop's thread runs in this app's context (a
        # thread of its own has none): the app's own bound app_context, taken through the proxy
        self.loop.ensure(current_app.app_context)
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
            self._end_recording(robot, "the lease ended")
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
        self._end_recording(robot, "the lease ended")
        audit("teleop_grant", robot, to=to)
        self._broadcast(robot)
        return {"ok": True}

    @require("teleop.override")
    @for_robot
    def on_takeover(self, robot, data):
        previous = self.teleop.leases.take_over(robot, socket_principal().name, request.sid)
        self.teleop.stop(robot)  # after the lease moved: no command of the previous driver follows
        self._end_recording(robot, "the lease ended")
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
        recording = self.teleop.recordings.get(robot)
        if recording is not None:
            recording.command(v, omega)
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
    def on_leds(self, robot, data):
        """Set the robot's LED colours (the driver only; checked here, the agent checks again)."""
        leds = led_colours(data.get("leds"))
        if not self.teleop.leases.holds(robot, request.sid):
            raise Conflict("take control first", code="not_driver")
        link = self.teleop.link(robot)
        if "leds" not in (link.description.get("capabilities") or []):
            raise Invalid(f"{robot} has no LEDs", code="no_leds")
        try:
            result = link.call("robot.set_leds", {"leds": leds}, timeout=2.0)
        except LinkError as exc:
            raise Unavailable(str(exc), code="robot_unreachable") from None
        audit("teleop_leds", robot)
        return {"ok": True, "leds": result.get("leds", leds) if isinstance(result, dict) else leds}

    @require("teleop.drive")
    @for_robot
    def on_record_start(self, robot, data):
        """Record this drive (the driver only): until record_stop, the lease ends, the robot goes
        offline, or the time or size bound."""
        if not self.teleop.leases.holds(robot, request.sid):
            raise Conflict("take control first", code="not_driver")
        info = self.teleop.start_recording(robot, socket_principal().name, request.sid)
        audit("teleop_record_start", robot, recording=info["id"])
        self._broadcast(robot)
        return {"ok": True, "recording": info}

    @require("teleop.drive")
    @for_robot
    def on_record_stop(self, robot, data):
        rec = self.teleop.recordings.get(robot)
        if rec is None:
            return {"ok": True, "recording": None}
        if rec.connection != request.sid and not self.teleop.leases.holds(robot, request.sid):
            raise Conflict("only the driver stops the recording", code="not_driver")
        info = self.teleop.stop_recording(robot, "stopped", bool(self.watchers.get(robot)))
        audit("teleop_record_stop", robot, reason="stopped")
        self._broadcast(robot)
        return {"ok": True, "recording": info}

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
            self._end_recording(robot, "the lease ended")
            self._broadcast(robot)
        if conn is not None:
            conn.closed = True


def create_blueprint(teleop: Teleop) -> ApiBlueprint:
    api = ApiBlueprint("teleop", __name__)

    @api.get("/<robot>/state", permission=teleop.pkg.permission("view"), response=TeleopState,
             summary="Pose, commanded and measured velocity, lease holder and e-stop of a robot")
    def robot_state(robot: str):
        return teleop.state(robot)

    def known(robot: str) -> None:
        if teleop.link(robot) is None:
            raise NotFound(f"no robot {robot!r}")

    def may_delete(info: dict) -> bool:
        return info.get("user") == current_principal.name or current_principal.can(teleop.pkg.permission("override"))

    def with_urls(info: dict) -> dict:
        robot, rid = info["robot"], info["id"]
        urls = {"file": url_for("teleop.recording_file", robot=robot, recording_id=rid)}
        if may_delete(info) and not info.get("recording"):
            urls["delete"] = url_for("teleop.delete_recording", robot=robot, recording_id=rid)
        # the Autolab's rerun web viewer, if that package is active and this user may open it; it
        # loads the file from this dashboard's route (same origin, the user's session)
        if VIEWER_ENDPOINT in current_app.view_functions and current_principal.can("autolab.view") \
                and not info.get("recording"):
            urls["viewer"] = url_for(VIEWER_ENDPOINT, subpath="",
                                     url=url_for("teleop.recording_file", robot=robot, recording_id=rid, _external=True))
        return {**info, "urls": urls}

    @api.get("/<robot>/recordings", permission=teleop.pkg.permission("view"), response=list[RecordingInfo],
             summary="The drive recordings of a robot (rerun .rrd), newest first, the running one included")
    def list_recordings(robot: str):
        known(robot)
        running = teleop.recordings.get(robot)
        listed = []
        for info in teleop.files.list(robot):
            if running is not None and running.id == info["id"]:
                info = running.info()
            elif info.get("recording"):  # written as running by a dashboard that stopped without closing it
                info = {**info, "recording": False, "stopped_because": info.get("stopped_because") or "interrupted"}
            listed.append(with_urls(info))
        return listed

    @api.get("/<robot>/recordings/<recording_id>.rrd", permission=teleop.pkg.permission("view"),
             summary="A drive recording's rerun file (camera frames, poses, commands)")
    def recording_file(robot: str, recording_id: str):
        known(robot)
        found = teleop.files.get(robot, recording_id)
        if found is None:
            raise NotFound(f"{robot} has no recording {recording_id!r}")
        return send_file(found[0], mimetype="application/octet-stream", as_attachment=True,
                         download_name=f"{robot}-{recording_id}.rrd")

    @api.delete("/<robot>/recordings/<recording_id>", permission=teleop.pkg.permission("drive"), status=204,
                summary="Delete a drive recording (whoever recorded it, or an operator with teleop.override)")
    def delete_recording(robot: str, recording_id: str):
        known(robot)
        found = teleop.files.get(robot, recording_id)
        if found is None:
            raise NotFound(f"{robot} has no recording {recording_id!r}")
        info = found[1]
        if not may_delete(info):
            raise Forbidden(f"only {info.get('user')} or an operator with teleop.override deletes this recording")
        running = teleop.recordings.get(robot)
        if running is not None and running.id == recording_id:
            raise Conflict("this recording is running: stop it first", code="recording")
        teleop.files.delete(robot, recording_id)
        audit("teleop_recording_delete", robot, recording=recording_id)
        return None, 204

    return api


@hookimpl
def dashboard_migrations(package):
    return lease.MIGRATIONS


@hookimpl
def dashboard_settings_model(package):
    return Settings


@hookimpl
def dashboard_setup(package):
    teleop = Teleop(package)
    package.add_blueprint(create_blueprint(teleop))
    namespace = TeleopNamespace(teleop)
    package.add_namespace(namespace)
    _running[id(package)] = (teleop, namespace)


_running: dict[int, tuple[Teleop, TeleopNamespace]] = {}  # per Package: what setup started, ended at shutdown


@hookimpl
def dashboard_shutdown(package):
    teleop, namespace = _running.pop(id(package), (None, None))
    if namespace is not None:
        namespace.loop.stop()
        for robot in list(teleop.recordings):
            teleop.stop_recording(robot, "the dashboard stopped", watched=False)


@hookimpl
def dashboard_page_context(package, page):
    from flask import url_for

    robots = [link.name for link in package.robots.links] if package.robots else []
    chosen = request.args.get("robot") or (robots[0] if robots else None)
    if chosen not in robots:
        chosen = robots[0] if robots else None
    cameras, resettable, has_leds, robot_map, poses = [], False, False, None, None
    if chosen:
        link = package.robots.get(chosen)
        cameras = [f"{chosen}/{c.get('id')}" for c in link.description.get("cameras", [])]
        capabilities = link.description.get("capabilities") or []
        resettable = "placement" in capabilities  # the simulator
        has_leds = "leds" in capabilities
        robot_map, poses = described_map(link), pose_stream(link)
    return {"robot_names": robots, "robot": chosen, "resettable": resettable, "camera_id": cameras[0] if cameras else None,
            "settings": package.settings, "has_leds": has_leds, "led_names": LED_NAMES,
            "robot_map": robot_map, "pose_stream": poses,
            "state_url": url_for("teleop.robot_state", robot=chosen) if chosen else None,
            "recordings_url": url_for("teleop.list_recordings", robot=chosen) if chosen else None,
            "camera_js": package.peer_static_url("camera", "camera-view.js")}
