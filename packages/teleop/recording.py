"""A teleop session's rerun recording: the robot's camera frames (the JPEG bytes as they came,
stored as rerun EncodedImage, never decoded or re-encoded), its poses on the map and the drive
commands sent, on one timeline ``teleop`` (seconds from the start of the recording), plus a
JSON file beside it that says who recorded what, when, and why it stopped.

Files live in ``<package data>/recordings/<robot>/<id>.rrd`` (and ``<id>.json``). A recording
is bounded in time and size, and it stops when its driver's lease ends or the robot goes
offline (the drive namespace's state loop checks that, see hooks)."""

from __future__ import annotations

import json
import re
import secrets
import threading
import time
from pathlib import Path

CAMERA = "camera/front"
TIMELINE = "teleop"
RECORDING_ID = re.compile(r"^[0-9]{8}-[0-9]{6}-[0-9a-f]{6}$")
SAFE_ROBOT = re.compile(r"^[A-Za-z0-9_][A-Za-z0-9_.-]{0,63}$")
MESSAGE_OVERHEAD = 200  # bytes per logged message beyond its payload: an estimate, for the size bound
GROUND = {"floor": (154, 160, 166), "grass": (76, 140, 70), "asphalt": (85, 85, 85), "empty": (34, 34, 34)}
ROAD = (43, 43, 43)


def _rerun():
    """rerun-sdk costs about 88 MiB of memory once imported: only a dashboard that records pays it."""
    import rerun

    return rerun


class TeleopRecording:
    """Records ``link``'s camera and poses from now until ``stop``; ``command`` adds a drive command.

    Stream callbacks run on the link's stream thread and commands on Socket.IO threads; rerun's
    time is per thread, so one lock keeps each ``set_time`` with its ``log``."""

    def __init__(self, folder: Path, link, user: str, connection: str, max_s: float, max_bytes: int,
                 pose_stream: str | None, described_map: dict | None):
        rr = self.rr = _rerun()
        folder.mkdir(parents=True, exist_ok=True)
        self.id = time.strftime("%Y%m%d-%H%M%S", time.gmtime()) + "-" + secrets.token_hex(3)
        self.path, self.meta_path = folder / f"{self.id}.rrd", folder / f"{self.id}.json"
        self.link, self.user, self.connection = link, user, connection
        self.max_s, self.max_bytes, self.pose_stream = max_s, max_bytes, pose_stream
        self.started = time.time()
        self.counts = {"frames": 0, "poses": 0, "commands": 0}
        self.logged_bytes = 0
        self.reason: str | None = None  # why it stopped, once it has
        self._lock = threading.Lock()
        self.rec = rr.RecordingStream("teleop", recording_id=f"teleop-{link.name}-{self.id}")
        self.rec.save(str(self.path))
        self._height = self._map(described_map) if described_map else None
        self._write_meta()
        link.subscribe(CAMERA, self._frame, every=True)  # every frame, in order, not only the newest
        if pose_stream:
            link.subscribe(pose_stream, self._pose, every=True)

    # -- what is recorded -----------------------------------------------------------------------
    def _at(self, agent_stamp) -> float | None:
        """Seconds from the start, for a time on the agent's clock (None before the start)."""
        try:
            t = float(agent_stamp) - self.link.clock_offset() - self.started
        except (TypeError, ValueError):
            return None
        return t if t >= 0 else None

    def _frame(self, msg) -> None:
        t = self._at(msg.stamp)
        if t is None or not isinstance(msg.payload, (bytes, bytearray, memoryview)):
            return
        with self._lock:
            if self.reason:
                return
            self.rec.set_time(TIMELINE, duration=t)
            self.rec.log("robot/camera", self.rr.EncodedImage(contents=bytes(msg.payload), media_type="image/jpeg"))
            self.counts["frames"] += 1
            self.logged_bytes += len(msg.payload) + MESSAGE_OVERHEAD

    def _pose(self, msg) -> None:
        p = msg.payload if isinstance(msg.payload, dict) else {}
        pose = p.get("pose") if isinstance(p.get("pose"), dict) else p  # telemetry nests it, localization does not
        try:
            x, y, yaw = float(pose["x"]), float(pose["y"]), float(pose["yaw"])
        except (KeyError, TypeError, ValueError):
            return
        t = self._at(pose.get("t", msg.stamp))
        if t is None:
            return
        with self._lock:
            if self.reason:
                return
            self.rec.set_time(TIMELINE, duration=t)
            if self._height is not None:  # on the map, drawn y down like the Drive page
                self.rec.log("map/robot", self.rr.Points2D([[x, self._height - y]], radii=0.05, colors=[(31, 111, 235)]))
            self.rec.log("robot/pose", self.rr.Scalars([x, y, yaw]))
            self.counts["poses"] += 1
            self.logged_bytes += MESSAGE_OVERHEAD

    def command(self, v: float, omega: float) -> None:
        t = time.time() - self.started
        with self._lock:
            if self.reason:
                return
            self.rec.set_time(TIMELINE, duration=max(0.0, t))
            self.rec.log("robot/command", self.rr.Scalars([v, omega]))
            self.counts["commands"] += 1
            self.logged_bytes += MESSAGE_OVERHEAD

    def _map(self, described: dict) -> float | None:
        try:
            ts, tiles = float(described["tile_size"]), described["tiles"]
            mins, colors = [], []
            for r, row in enumerate(tiles):
                for c, cell in enumerate(row):
                    mins.append([c * ts, r * ts])
                    colors.append(GROUND.get(str(cell).split("/")[0], ROAD))
        except (KeyError, TypeError, ValueError):
            return None
        self.rec.log("map/tiles", self.rr.Boxes2D(mins=mins, sizes=[[ts, ts]] * len(mins), colors=colors), static=True)
        return len(tiles) * ts

    # -- bounds and the end -----------------------------------------------------------------------
    def over_bound(self) -> str | None:
        if time.time() - self.started >= self.max_s:
            return f"time limit ({self.max_s:.0f} s)"
        if self.logged_bytes >= self.max_bytes:
            return f"size limit ({self.max_bytes / 2**20:.0f} MiB)"
        return None

    def stop(self, reason: str, keep_streams: bool = True) -> dict | None:
        """End the recording (the first call only) and close its file; its listing entry.
        ``keep_streams``: others still read the streams (the Drive page's view and state)."""
        with self._lock:
            if self.reason:
                return None
            self.reason = reason
        for stream, callback in ((CAMERA, self._frame), (self.pose_stream, self._pose)):
            if stream:
                self.link.unsubscribe(stream, callback)
                if keep_streams:
                    # the link drops a stream with its last callback, also for readers that
                    # subscribed without one (the drive's video check, on-demand state reads);
                    # the on-demand reaper ends it once nobody reads
                    self.link.subscribe(stream)
        with self._lock:
            self.rec.flush()
            self.rec.disconnect()
        return self._write_meta()

    def info(self) -> dict:
        ended = None if not self.reason else time.time()
        return {"id": self.id, "robot": self.link.name, "user": self.user, "started": self.started, "ended": ended,
                "duration_s": round((ended or time.time()) - self.started, 2), **self.counts,
                "size": self.path.stat().st_size if self.path.exists() else 0,
                "recording": self.reason is None, "stopped_because": self.reason}

    def _write_meta(self) -> dict:
        info = self.info()
        tmp = self.meta_path.with_suffix(".tmp")
        tmp.write_text(json.dumps(info))
        tmp.replace(self.meta_path)
        return info


class RecordingFiles:
    """The stored recordings of every robot under ``root``; ids are checked before any path is made."""

    def __init__(self, root: Path):
        self.root = root

    def folder(self, robot: str) -> Path | None:
        return self.root / robot if SAFE_ROBOT.match(robot) else None

    def list(self, robot: str) -> list[dict]:
        folder = self.folder(robot)
        if folder is None or not folder.is_dir():
            return []
        found = []
        for meta in folder.glob("*.json"):
            try:
                info = json.loads(meta.read_text())
            except (OSError, ValueError):
                continue
            rrd = meta.with_suffix(".rrd")
            if isinstance(info, dict) and RECORDING_ID.match(str(info.get("id"))) and rrd.exists():
                found.append({**info, "size": rrd.stat().st_size})
        return sorted(found, key=lambda i: i.get("started") or 0, reverse=True)

    def get(self, robot: str, recording_id: str) -> tuple[Path, dict] | None:
        folder = self.folder(robot)
        if folder is None or not RECORDING_ID.match(recording_id):
            return None
        rrd, meta = folder / f"{recording_id}.rrd", folder / f"{recording_id}.json"
        if not rrd.is_file() or not meta.is_file():
            return None
        try:
            return rrd, json.loads(meta.read_text())
        except (OSError, ValueError):
            return None

    def delete(self, robot: str, recording_id: str) -> None:
        folder = self.folder(robot)
        for suffix in (".rrd", ".json"):
            (folder / f"{recording_id}{suffix}").unlink(missing_ok=True)
