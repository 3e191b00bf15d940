"""The diagnostics monitor: one background thread that samples camera frames for illumination
(a subsample, off the hot path), records a history point every second, evaluates the checks
and writes every status change to the event log."""

from __future__ import annotations

import json
import threading
import time
from collections import deque

from sqlalchemy import text

from dashboard.api import server_health

from . import checks, illumination
from .cpu import ProcessCpu
from .health import robot_health

HISTORY_POINTS = 600  # ten minutes at one point per second
TICK_S = 0.5  # at most this long between looks (app gone, robots unlinked)
UNWATCHED_STOP_S = 60.0  # a dashboard without robots stops watching this long after the last look
LOOKING_S = 30.0  # the diagnostics page or API was used this recently: cameras are streamed for it


def create_events_table(conn) -> None:
    conn.execute(text(
        "CREATE TABLE diagnostics_events (id INTEGER PRIMARY KEY AUTOINCREMENT, t REAL NOT NULL, "
        "check_id TEXT NOT NULL, name TEXT NOT NULL, status TEXT NOT NULL, previous TEXT, "
        "value TEXT, message TEXT NOT NULL DEFAULT '')"))
    conn.execute(text("CREATE INDEX diagnostics_events_t ON diagnostics_events (t)"))


def _advance(deadline: float, period: float, now: float) -> float:
    """The next deadline on the task's own grid, so that tasks whose periods are multiples of
    each other fall due together, one wake-up for all; a task that fell behind skips ahead."""
    deadline += period
    return deadline if deadline > now else now + period


class Monitor:
    def __init__(self, package):
        self.pkg = package  # no reference to the app: the thread ends when the app goes
        self.illumination: dict[str, illumination.IlluminationMonitor] = {}
        self.history: deque[dict] = deque(maxlen=HISTORY_POINTS)
        self.current: list[dict] = []
        self.robots: list[dict] = []
        self._seen: dict[str, int] = {}
        self._lock = threading.Lock()
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self._last_demand = time.monotonic()
        self._last_look = -LOOKING_S  # nobody has looked at the diagnostics yet
        self.cpu = ProcessCpu()
        self.hysteresis = checks.Hysteresis(lambda: self.settings.check_hold_s)

    @property
    def settings(self):
        return self.pkg.settings

    # -- cameras ---------------------------------------------------------------------------
    def cameras(self) -> list[tuple[str, object, dict]]:
        robots = self.pkg.robots
        out = []
        for link in robots.links if robots else []:
            for cam in link.description.get("cameras", []) if link.online else []:
                if isinstance(cam.get("stream"), str):
                    out.append((f"{link.name}/{cam.get('id', 'camera')}", link, cam))
        return out

    def looked(self) -> None:
        """Someone looks at the diagnostics (page, API): stream the cameras for them."""
        self._last_look = time.monotonic()

    @property
    def looking(self) -> bool:
        return time.monotonic() - self._last_look < LOOKING_S

    def sample_illumination(self) -> None:
        """Analyse the newest frame of each camera. While someone looks at the diagnostics the
        monitor asks for frames itself (on demand: the link unsubscribes once nobody reads);
        otherwise it uses only frames that arrive anyway, for a camera or drive page, so an
        unwatched robot renders and sends nothing for the monitor."""
        looking = self.looking
        for key, link, cam in self.cameras():
            frame = link.wanted(cam["stream"], wait_s=0) if looking else link.latest.get(cam["stream"])
            if frame is None or self._seen.get(key) == frame.seq:
                continue
            self._seen[key] = frame.seq
            monitor = self.illumination.setdefault(key, illumination.IlluminationMonitor())
            monitor.thresholds = self.settings.thresholds_for(key)
            try:
                monitor.add(illumination.analyse_jpeg(frame.payload, frame.stamp, monitor.thresholds))
            except ValueError:
                self.pkg.log.warning("camera %s sent a frame that does not decode", key)

    def illumination_report(self) -> list[dict]:
        out = []
        for key, monitor in sorted(self.illumination.items()):
            v = monitor.verdict()
            stamp = v.pop("stamp", None)
            out.append({"camera": key, **v, "age_s": None if stamp is None else round(time.time() - stamp, 3)})
        return out

    def camera_states(self) -> list[dict]:
        out = []
        looking = self.looking
        for key, link, cam in self.cameras():
            age = link.age(cam["stream"])
            # frames that stopped are judged only while someone wants them: the monitor's own
            # on-demand look, or frames still arriving for a viewer
            watched = looking or link.rate(cam["stream"]) is not None
            out.append({"id": key, "online": link.online, "watched": watched,
                        "age_s": None if age is None else round(age, 3)})
        return out

    # -- history ----------------------------------------------------------------------------
    def record_point(self) -> dict:
        values: dict[str, float | None] = {"dashboard.cpu": self.cpu.percent()}
        robots = self.pkg.robots
        for link in robots.links if robots else []:
            rtts = list(link.rtts)
            values[f"{link.name}.latency_ms"] = round(rtts[-1] * 1000, 3) if rtts and link.online else None
            values[f"{link.name}.clock_offset_ms"] = round(link.clock_offset() * 1000, 3)
        for key, link, cam in self.cameras():
            frame = link.latest.get(cam["stream"])
            if frame is not None:  # capture (agent clock, corrected by the ping offset) to now
                values[f"{key}.frame_age_ms"] = round((time.time() - (frame.stamp - link.clock_offset())) * 1000, 1)
        for key, monitor in self.illumination.items():
            if monitor.samples:
                values[f"{key}.luminance"] = monitor.samples[-1].mean
        for r in self.robots:
            host = r.get("host") or {}
            if host.get("cpu"):
                values[f"{r['name']}.cpu"] = host["cpu"].get("percent")
            temps = list((host.get("temperatures") or {}).values())
            if temps:
                values[f"{r['name']}.temperature"] = max(temps)
        point = {"t": round(time.time(), 3), "values": values}
        self.history.append(point)
        return point

    def history_since(self, since: float) -> list[dict]:
        return [p for p in list(self.history) if p["t"] > since]

    # -- checks and the event log ----------------------------------------------------------
    def evaluate(self) -> list[dict]:
        self.robots = robot_health(self.pkg.robots)
        result = self.hysteresis.apply(checks.evaluate(
            self.settings, server_health(), self.robots, self.camera_states(), self.illumination_report(),
            process_cpu=self.cpu.percent(), pid=self.cpu.pid))
        # An event when a check's status changes, or its verdict (unstable -> too_dark).
        state = lambda c: (c["status"], c["value"] if isinstance(c["value"], str) else None)  # noqa: E731
        previous = {c["id"]: c for c in self.current}
        changes = [c for c in result if (c["id"] in previous and state(previous[c["id"]]) != state(c))
                   or (c["id"] not in previous and c["status"] not in ("ok", "unknown"))]
        if changes:
            with self.pkg.db.transaction() as conn:
                for c in changes:
                    conn.execute(text(
                        "INSERT INTO diagnostics_events (t, check_id, name, status, previous, value, message) "
                        "VALUES (:t, :id, :name, :status, :previous, :value, :message)"),
                        {"t": c["t"], "id": c["id"], "name": c["name"], "status": c["status"],
                         "previous": previous[c["id"]]["status"] if c["id"] in previous else None,
                         "value": json.dumps(c["value"]), "message": c["message"]})
        with self._lock:
            self.current = result
        return result

    def events(self, limit: int) -> list[dict]:
        with self.pkg.db.transaction() as conn:
            rows = conn.execute(text("SELECT t, check_id, name, status, previous, value, message FROM diagnostics_events "
                                     "ORDER BY id DESC LIMIT :n"), {"n": limit}).mappings().all()
        return [{**dict(r), "value": json.loads(r["value"]) if r["value"] else None} for r in rows]

    # -- the thread -----------------------------------------------------------------------
    def _run(self, app_ref) -> None:
        next_sample = next_point = next_check = time.monotonic()
        # sleep until the next task is due (at most TICK_S): no idle wake-ups on a small robot
        while not self._stop.wait(min(max(min(next_sample, next_point, next_check) - time.monotonic(), 0.01), TICK_S)):
            app = app_ref()
            if app is None:  # the app is gone (tests make many): so is the monitor
                return
            now = time.monotonic()
            with app.app_context():
                robots = self.pkg.robots
            if not (robots and robots.links) and now - self._last_demand > UNWATCHED_STOP_S:
                with self._lock:
                    self._thread = None  # started again by the next look (page, API, alerts)
                return
            try:
                with app.app_context():
                    if now >= next_sample:
                        next_sample = _advance(next_sample, 1.0 / self.settings.sample_hz, now)
                        self.sample_illumination()
                    if now >= next_point:
                        next_point = _advance(next_point, 1.0, now)
                        self.record_point()
                    if now >= next_check:
                        next_check = _advance(next_check, self.settings.check_interval_s, now)
                        self.evaluate()
            except Exception:  # a diagnostics problem must not end the monitor
                self.pkg.log.exception("diagnostics monitor")
            del app

    def ensure_started(self) -> None:
        """Start the thread on first use (a page, an API call, an alerts poll), not at import."""
        self._last_demand = time.monotonic()
        if self._thread is not None:
            return
        import weakref

        from flask import current_app

        with self._lock:
            if self._thread is None:
                self._thread = threading.Thread(target=self._run, args=(weakref.ref(current_app._get_current_object()),),
                                                name="diagnostics-monitor", daemon=True)
                self._thread.start()

    def stop(self) -> None:
        self._stop.set()
