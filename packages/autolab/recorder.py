"""What one episode records while it runs: every robot's poses (seconds from the episode start),
camera frame times, collision and lights events; and the checks on that data afterwards."""

from __future__ import annotations

import json
import threading
from pathlib import Path

import cbor2

from .lab import Lab, PoseSample

MAX_POSE_GAP_S = 0.5


class Recorder:
    def __init__(self, lab: Lab, robots: list[str], t0: float):
        self.lab, self.robots, self.t0 = lab, set(robots), t0
        self.poses: dict[str, list[dict]] = {r: [] for r in robots}
        self.frames: dict[str, list[float]] = {r: [] for r in robots}
        self.events: list[dict] = []
        self._lock = threading.Lock()

    def __enter__(self) -> "Recorder":
        self.lab.listeners.append(self._on)
        return self

    def __exit__(self, *exc) -> None:
        if self._on in self.lab.listeners:
            self.lab.listeners.remove(self._on)

    def _on(self, robot: str, kind: str, value) -> None:
        if robot not in self.robots:
            return
        with self._lock:
            if kind == "pose" and isinstance(value, PoseSample) and value.t >= self.t0:
                self.poses[robot].append({"t": round(value.t - self.t0, 4), "x": value.x, "y": value.y, "yaw": value.yaw})
            elif kind == "frame" and value >= self.t0:
                self.frames[robot].append(round(value - self.t0, 4))
            elif kind in ("collision", "lights"):
                self.events.append({"robot": robot, "kind": kind, "data": value})

    def collisions(self) -> list[dict]:
        with self._lock:
            return [e for e in self.events if e["kind"] == "collision" and isinstance(e["data"], dict)
                    and e["data"].get("contact") and e["data"].get("other") in self.robots]

    # -- after the episode ----------------------------------------------------------------------
    def problems(self, duration: float) -> list[str]:
        """Why the recorded data cannot be trusted (empty when it is complete)."""
        found = []
        with self._lock:
            for robot, poses in sorted(self.poses.items()):
                if not poses:
                    found.append(f"no poses from {robot}")
                    continue
                times = [0.0] + [p["t"] for p in poses] + [duration]
                gap = max(b - a for a, b in zip(times, times[1:]))
                if gap > MAX_POSE_GAP_S:
                    found.append(f"a gap of {gap:.2f} s in the poses of {robot} (at most {MAX_POSE_GAP_S} s)")
        return found

    def write(self, folder: Path, map_name: str, commands: list[dict]) -> None:
        with self._lock:
            trajectory = {"map": map_name, "frame": "map", "robots": self.poses}
            (folder / "trajectory.json").write_text(json.dumps(trajectory))
            (folder / "frames.json").write_text(json.dumps({"robots": self.frames}))
            (folder / "events.json").write_text(json.dumps(self.events, default=str))
        (folder / "commands.json").write_text(json.dumps(commands))


def aido_commands(log: Path, t0: float) -> list[dict]:
    """The wheel commands an AIDO log holds, each with the time of the get_commands it answers."""
    commands, at = [], None
    for envelope in read_envelopes(log):
        if envelope.get("topic") == "get_commands":
            at = (envelope.get("data") or {}).get("at_time")
        elif envelope.get("topic") == "commands":
            wheels = (envelope.get("data") or {}).get("wheels") or {}
            commands.append({"at_time": at, "motor_left": wheels.get("motor_left"),
                             "motor_right": wheels.get("motor_right")})
    return commands


def read_envelopes(path: Path) -> list[dict]:
    """The complete envelopes of a (possibly still growing) concatenated-CBOR log."""
    items = []
    try:
        with path.open("rb") as fh:
            decoder = cbor2.CBORDecoder(fh)
            while fh.peek(1):
                item = decoder.decode()
                if isinstance(item, dict):
                    items.append(item)
    except (OSError, cbor2.CBORDecodeError, EOFError):
        pass  # a half-written last envelope: the rest is still good
    return items
