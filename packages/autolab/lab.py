"""The lab as the console sees it, over the robot links: the map, every robot's live pose (the
``localization`` stream where the robot offers it, else the telemetry pose), lights, and the
few robot actions the workflow needs (stop, e-stop, place, reset). Poses are kept on the
dashboard's clock, so that poses of different robots compare."""

from __future__ import annotations

import math
import threading
import time
from collections import deque
from dataclasses import dataclass
from typing import Callable

LOCALIZATION = "localization"
TELEMETRY = "telemetry"
CAMERA = "camera/front"
TRAIL_S = 20.0  # seconds of trail kept per robot for the page
DRIVABLE = {"straight", "curve_left", "curve_right", "3way_left", "3way_right", "4way"}


class HostError(Exception):
    """The lab cannot do what the job needs (a robot offline, a capability missing): ours, not
    the agent's (the job's state is ``host-error``)."""


@dataclass(frozen=True)
class PoseSample:
    t: float  # dashboard clock (UNIX s)
    x: float
    y: float
    yaw: float


def latest_value(link, stream: str):
    """The newest value of a stream (the link client offers it as a dict or, newer, a method)."""
    latest = link.latest
    return latest(stream) if callable(latest) else latest.get(stream)


class LabMap:
    """A gd1 map as a robot describes it: tiles [row][col] "kind/ORIENT", row 0 at the top."""

    def __init__(self, described: dict):
        self.name = described.get("name", "map")
        self.tile_size = float(described["tile_size"])
        self.tiles = [[str(t) for t in row] for row in described["tiles"]]
        self.rows, self.cols = len(self.tiles), len(self.tiles[0]) if self.tiles else 0

    def drivable_at(self, x: float, y: float) -> bool:
        i, j = math.floor(x / self.tile_size), math.floor(y / self.tile_size)
        if not (0 <= i < self.cols and 0 <= j < self.rows):
            return False
        return self.tiles[self.rows - 1 - j][i].split("/")[0] in DRIVABLE

    def describe(self) -> dict:
        return {"name": self.name, "tile_size": self.tile_size, "rows": self.rows, "cols": self.cols,
                "tiles": self.tiles}


class Lab:
    def __init__(self, robots: Callable[[], list]):
        self._robots = robots  # -> the robot links (read each time: tests swap apps)
        self._watched: set[int] = set()
        self._lock = threading.Lock()
        self.trails: dict[str, deque[PoseSample]] = {}
        self.frames: dict[str, deque[float]] = {}  # camera frame stamps (dashboard clock)
        self.estopped: dict[str, bool] = {}
        self.listeners: list[Callable[[str, str, object], None]] = []  # (robot, kind, value)

    # -- links ----------------------------------------------------------------------------------
    def links(self) -> list:
        links = list(self._robots() or [])
        for link in links:
            self._watch(link)
        return links

    def link(self, name: str):
        return next((link for link in self.links() if link.name == name), None)

    def _watch(self, link) -> None:
        """Keep the robot's pose and camera times coming for as long as the dashboard runs:
        the lab page and every job need them (one subscription per stream, never dropped)."""
        with self._lock:
            if id(link) in self._watched:
                return
            self._watched.add(id(link))
        # every pose, not only the newest: a trajectory must have no gap while the stream thread is busy
        link.subscribe(LOCALIZATION, lambda msg, link=link: self._pose(link, msg, LOCALIZATION), every=True)
        link.subscribe(TELEMETRY, lambda msg, link=link: self._pose(link, msg, TELEMETRY), every=True)
        link.subscribe(CAMERA, lambda msg, link=link: self._frame(link, msg))
        link.on_event(lambda event, link=link: self._event(link, event))

    def _pose(self, link, msg, stream: str) -> None:
        payload = msg.payload if isinstance(msg.payload, dict) else {}
        if stream == TELEMETRY:
            if LOCALIZATION in (link.description.get("streams") or {}):
                return  # the localization stream is the pose source; telemetry's is the robot's own
            payload = payload.get("pose") or {}
        try:
            x, y, yaw = (float(payload[k]) for k in ("x", "y", "yaw"))
        except (KeyError, TypeError, ValueError):
            return
        if not all(map(math.isfinite, (x, y, yaw))):
            return
        stamp = float(payload.get("t", msg.stamp)) if stream == LOCALIZATION else float(msg.stamp)
        sample = PoseSample(stamp - link.clock_offset(), x, y, yaw)
        trail = self.trails.setdefault(link.name, deque())
        trail.append(sample)
        while trail and sample.t - trail[0].t > TRAIL_S:
            trail.popleft()
        self._tell(link.name, "pose", sample)

    def _frame(self, link, msg) -> None:
        t = float(msg.stamp) - link.clock_offset()
        frames = self.frames.setdefault(link.name, deque(maxlen=64))
        frames.append(t)
        self._tell(link.name, "frame", t)

    def _event(self, link, event) -> None:
        if event.name == "estop" and isinstance(event.data, dict):
            self.estopped[link.name] = bool(event.data.get("engaged"))
        if event.name in ("collision", "lights", "estop", "driver_lost"):
            self._tell(link.name, event.name, event.data)

    def _tell(self, robot: str, kind: str, value) -> None:
        for listener in list(self.listeners):
            try:
                listener(robot, kind, value)
            except Exception:  # a recorder's bug must not stop the pose stream
                pass

    # -- reading --------------------------------------------------------------------------------
    def pose(self, name: str) -> PoseSample | None:
        trail = self.trails.get(name)
        return trail[-1] if trail else None

    def map(self) -> LabMap | None:
        for link in self.links():
            described = link.description.get("map")
            if isinstance(described, dict) and described.get("tiles"):
                return LabMap(described)
        return None

    def lights(self, link) -> float | None:
        """The room's light level as the robot reports it (1 = normal room light)."""
        telemetry = latest_value(link, TELEMETRY)
        payload = telemetry.payload if telemetry is not None and isinstance(telemetry.payload, dict) else {}
        for key in ("lights", "illumination"):
            value = payload.get(key)
            if isinstance(value, dict):
                value = value.get("level")
            if isinstance(value, (int, float)) and not isinstance(value, bool):
                return float(value)
        return None

    def chips(self, link) -> dict:
        telemetry = latest_value(link, TELEMETRY)
        payload = telemetry.payload if telemetry is not None and isinstance(telemetry.payload, dict) else {}
        velocity = payload.get("velocity") or {}
        battery = (payload.get("battery") or {}).get("percentage")
        moving = abs(float(velocity.get("v", 0) or 0)) > 0.01 or abs(float(velocity.get("omega", 0) or 0)) > 0.05
        return {"online": bool(link.online), "driving": bool(link.online and moving),
                "estop": self.estopped.get(link.name, False), "battery": battery}

    def snapshot(self) -> dict:
        now = time.time()
        robots = []
        for link in self.links():
            pose = self.pose(link.name)
            trail = [[round(s.x, 3), round(s.y, 3)] for s in list(self.trails.get(link.name, ()))[::4]]
            cameras = link.description.get("cameras") or []
            robots.append({
                "name": link.name, **self.chips(link),
                "pose": None if pose is None else {"x": pose.x, "y": pose.y, "yaw": pose.yaw,
                                                   "age_s": round(now - pose.t, 3)},
                "trail": trail, "lights": self.lights(link),
                "camera": f"{link.name}/{cameras[0].get('id', 'front')}" if cameras else None,
                "sim": link.description.get("backend") == "sim",
                "latency_ms": link.latency_ms(),
            })
        lab_map = self.map()
        levels = [r["lights"] for r in robots if r["lights"] is not None]
        return {"map": lab_map.describe() if lab_map else None, "robots": robots,
                "lights": {"level": levels[0] if levels else None}, "t": now}

    # -- acting ---------------------------------------------------------------------------------
    def stop(self, link) -> None:
        """Zero velocity now; the robot's deadman is the backstop if this does not arrive."""
        if link.online:
            try:
                link.drive(0.0, 0.0)
            except Exception:
                pass

    def stop_all_when_online(self, within_s: float = 30.0) -> None:
        """After a restart: tell every robot to stop as soon as its link is up."""

        def run():
            pending = self.links()
            deadline = time.monotonic() + within_s
            while pending and time.monotonic() < deadline:
                for link in [link for link in pending if link.online]:
                    self.stop(link)
                    pending.remove(link)
                time.sleep(0.1)

        threading.Thread(target=run, daemon=True, name="autolab stop robots").start()

    def estop_all(self, reason: str) -> list[str]:
        reached = []
        for link in self.links():
            try:
                link.estop(reason)
                reached.append(link.name)
            except Exception:
                pass
        return reached

    def place(self, placements: dict[str, tuple[float, float, float]]) -> None:
        """Place robots at poses in the shared world: all at once where the lab offers it."""
        links = {name: self.link(name) for name in placements}
        for name, link in links.items():
            if link is None or not link.online:
                raise HostError(f"robot {name} is offline")
        first = next(iter(links.values()))
        poses = {n: {"x": x, "y": y, "yaw": yaw} for n, (x, y, yaw) in placements.items()}
        if "placement" in (first.description.get("capabilities") or []):
            try:
                first.call("lab.place", {"poses": poses}, timeout=5)
                return
            except Exception as exc:
                raise HostError(f"the lab could not place the robots: {exc}") from exc
        for name, link in links.items():
            try:
                link.call("sim.set_pose", poses[name], timeout=5)
            except Exception as exc:
                raise HostError(f"robot {name} cannot be placed: {exc}") from exc

    def reset(self, link) -> dict:
        try:
            return link.call("sim.reset", {}, timeout=5)
        except Exception as exc:
            raise HostError(f"robot {link.name} cannot be reset: {exc}") from exc
