"""An episode's rerun recording (``recording.rrd`` in its folder), on one timeline ``episode``
(seconds from the episode's start): every robot's camera frames (the JPEG bytes as they came,
never re-encoded) while the episode runs, then its poses on the map, the agent's wheel
commands, the metrics' running totals and the lighting. The map is drawn in view coordinates
(metres, y down: y_view = map height - y) so that it looks like the Lab page."""

from __future__ import annotations

import json
import logging
import threading
from pathlib import Path

from .lab import CAMERA


def _rerun():
    """rerun-sdk costs about 88 MiB of memory once imported: only a dashboard that records pays it."""
    import rerun

    return rerun


log = logging.getLogger("dashboard.pkg.autolab")
FILE = "recording.rrd"
TIMELINE = "episode"
GROUND = {"floor": (154, 160, 166), "grass": (76, 140, 70), "asphalt": (85, 85, 85), "empty": (34, 34, 34)}
ROAD = (43, 43, 43)
ROBOT_COLORS = [(31, 111, 235), (232, 89, 12), (156, 54, 181), (43, 138, 62), (201, 42, 42), (12, 133, 153)]


class EpisodeRecording:
    """Records camera frames of ``links`` from ``t0`` (dashboard clock) until closed."""

    def __init__(self, folder: Path, links: list, t0: float, job_id: int, index: int):
        self.rr = rr = _rerun()
        self.path, self.links, self.t0 = folder / FILE, links, t0
        self.rec = rr.RecordingStream("autolab", recording_id=f"job-{job_id}-episode-{index}")
        self.rec.save(str(self.path))
        self._lock = threading.Lock()  # rerun's time is per thread; one writer at a time keeps set_time + log together
        self._callbacks: dict[str, object] = {}
        self.frames = 0

    def __enter__(self) -> "EpisodeRecording":
        for link in self.links:
            callback = (lambda msg, link=link: self._frame(link, msg))
            self._callbacks[link.name] = callback
            link.subscribe(CAMERA, callback)
        return self

    def __exit__(self, *exc) -> None:
        for link in self.links:
            callback = self._callbacks.pop(link.name, None)
            if callback is not None:
                link.unsubscribe(CAMERA, callback)

    def _frame(self, link, msg) -> None:
        t = float(msg.stamp) - link.clock_offset() - self.t0
        if t < 0 or not isinstance(msg.payload, (bytes, bytearray, memoryview)):
            return
        with self._lock:
            self.rec.set_time(TIMELINE, duration=t)
            self.rec.log(f"robots/{link.name}/camera", self.rr.EncodedImage(contents=bytes(msg.payload), media_type="image/jpeg"))
            self.frames += 1

    def finish(self, described_map: dict | None, trajectory: dict, commands: list[dict], series: dict | None,
               lights: dict[str, list[tuple[float, float]]]) -> Path:
        """Add what the episode's records hold (after the run) and close the file."""
        with self._lock:
            height = 0.0
            if described_map:
                height = self._map(described_map)
            for i, (name, poses) in enumerate(sorted(trajectory["robots"].items())):
                color = ROBOT_COLORS[i % len(ROBOT_COLORS)]
                path = f"map/robots/{name}"
                for p in poses:
                    self.rec.set_time(TIMELINE, duration=p["t"])
                    self.rec.log(path, self.rr.Points2D([[p["x"], height - p["y"]]], radii=0.075, colors=[color],
                                                   labels=[name]))
                    self.rec.log(f"robots/{name}/pose", self.rr.Scalars([p["x"], p["y"], p["yaw"]]))
            for c in commands:
                if c.get("at_time") is None or c.get("motor_left") is None:
                    continue
                self.rec.set_time(TIMELINE, duration=max(0.0, float(c["at_time"])))
                self.rec.log(f"robots/{c['robot']}/commands", self.rr.Scalars([c["motor_left"], c["motor_right"]]))
            for name, robot_series in sorted((series or {}).items()):
                keys = [k for k in robot_series if k != "t"]
                for k, t in enumerate(robot_series["t"]):
                    self.rec.set_time(TIMELINE, duration=t)
                    for key in keys:
                        self.rec.log(f"robots/{name}/metrics/{key}", self.rr.Scalars(robot_series[key][k]))
            for name, levels in sorted(lights.items()):
                for t, level in levels:
                    if level is None:
                        continue
                    self.rec.set_time(TIMELINE, duration=max(0.0, t))
                    self.rec.log(f"lighting/{name}", self.rr.Scalars(level))
            self.rec.flush()
            self.rec.disconnect()
        return self.path

    def _map(self, described: dict) -> float:
        ts, tiles = float(described["tile_size"]), described["tiles"]
        height = len(tiles) * ts
        mins, colors = [], []
        for r, row in enumerate(tiles):
            for c, cell in enumerate(row):
                kind = str(cell).split("/")[0]
                mins.append([c * ts, r * ts])
                colors.append(GROUND.get(kind, ROAD))
        self.rec.log("map/tiles", self.rr.Boxes2D(mins=mins, sizes=[[ts, ts]] * len(mins), colors=colors), static=True)
        return height


def finish_episode(recording: EpisodeRecording, folder: Path, lab_map, lights: dict[str, list[tuple[float, float]]]) -> None:
    """Complete an episode's recording from what the episode folder holds; a recording that
    cannot be written is logged and the episode's other data is kept as it is."""
    from .metrics_service import as_gd1, maps, robot_series

    try:
        trajectory = json.loads((folder / "trajectory.json").read_text())
        commands = json.loads((folder / "commands.json").read_text()) if (folder / "commands.json").exists() else []
        described = lab_map.describe() if lab_map is not None else None
        series = None
        if described is not None:
            m = maps.parse_map(as_gd1(described), trajectory.get("map", "map"))
            series = {name: robot_series(m, poses) for name, poses in trajectory["robots"].items()}
        recording.finish(described, trajectory, commands, series, lights)
    except Exception:
        log.exception("the recording of %s could not be written", folder)
