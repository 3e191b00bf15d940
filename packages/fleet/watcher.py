"""One thread that reads every linked robot's state once per period and keeps the result as one
snapshot, which every Fleet viewer then shares: the cost grows with the robots, not with the
viewers. While nobody has asked for a snapshot for IDLE_S, the thread only notes when robots go
online or offline (no calls to the agents), so a dashboard nobody watches this way pays nothing.

Per robot and period: one ``state`` call (e-stop, whether it moves), in parallel over the robots
with a short timeout, so one slow robot delays its own row only; every ``battery_every_s`` one
``health`` call (the battery changes slowly; ``health`` is the agent's documented source of it).
Link latency and camera rate come from the link itself (no call)."""

from __future__ import annotations

import logging
import threading
import time
from concurrent.futures import Future, ThreadPoolExecutor, wait
from typing import Callable

log = logging.getLogger("dashboard.pkg.fleet")
IDLE_S = 30.0  # no snapshot asked for this long: stop calling the agents
STATE_TIMEOUT_S = 1.0
HEALTH_TIMEOUT_S = 2.0
# calls in flight at once: threads that mostly wait; enough that twenty robots that do not answer
# (each holding one until its timeout) leave room for the others' reads
CALL_WORKERS = 32
LIVE_CAMERA_S = 1.0  # a camera frame older than this is not "live" (as the camera package says)

# Rows are sorted with what needs a person first: offline, then e-stopped, then the rest.
ORDER = {"offline": 0, "estop": 1, "online": 2}


def _number(value) -> float | None:
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        return None
    return float(value) if value == value and abs(value) != float("inf") else None


def _moving(safety: dict) -> bool | None:
    output = safety.get("output")
    if not isinstance(output, dict):
        return None
    v, omega = _number(output.get("v")), _number(output.get("omega"))
    if v is None or omega is None:
        return None
    return abs(v) > 1e-3 or abs(omega) > 1e-3


def _first_camera(link) -> tuple[str, str] | None:
    for cam in link.description.get("cameras", []) or []:
        if isinstance(cam, dict) and isinstance(cam.get("stream"), str):
            return str(cam.get("id", "camera")), cam["stream"]
    return None


class RobotReading:
    """What the thread knows of one robot between periods (keyed by its address: the name
    changes from the address to the robot's own once it has answered)."""

    def __init__(self, now: float, online: bool):
        self.online, self.since = online, now
        self.estop: bool | None = None
        self.estop_reason: str | None = None
        self.moving: bool | None = None
        self.checked_at: float | None = None  # when the robot last answered ``state``
        self.battery: float | None = None
        self.battery_at = float("-inf")  # monotonic; the next health call is due after battery_every_s


class FleetWatcher:
    def __init__(self, links: Callable[[], list], period_s: Callable[[], float], battery_every_s: Callable[[], float],
                 clock: Callable[[], float] = time.time):
        self.links, self.period_s, self.battery_every_s, self.clock = links, period_s, battery_every_s, clock
        self._readings: dict[str, RobotReading] = {}
        self._snapshot: dict | None = None
        self._seq = 0
        self._asked = float("-inf")  # monotonic time of the last request for a snapshot
        self._wake = threading.Event()
        self._fresh = threading.Condition()
        self._stop = threading.Event()
        self._pool = ThreadPoolExecutor(max_workers=CALL_WORKERS, thread_name_prefix="fleet call")
        self._in_flight: dict[tuple[str, str], Future] = {}  # (address, call) -> the read not finished yet
        self._thread: threading.Thread | None = None

    # -- life cycle ----------------------------------------------------------------------------
    def start(self, app_context: Callable[[], object]) -> None:
        """Run the thread inside ``app_context()`` (the package's robots need it)."""
        self._thread = threading.Thread(target=self._run, args=(app_context,), daemon=True, name="fleet watcher")
        self._thread.start()

    def stop(self) -> None:
        self._stop.set()
        self._wake.set()
        if self._thread is not None:
            self._thread.join(timeout=5)
        self._pool.shutdown(wait=False, cancel_futures=True)

    # -- what the REST route uses ----------------------------------------------------------------
    def snapshot(self, wait_s: float = 3.0) -> dict | None:
        """The newest snapshot. After an idle spell (no viewer), wake the thread and wait up to
        ``wait_s`` for one made now rather than hand out an old one."""
        now = time.monotonic()
        idle = now - self._asked > IDLE_S
        self._asked = now
        if not idle and self._snapshot is not None:
            return self._snapshot
        with self._fresh:
            seq = self._seq
            self._wake.set()
            self._fresh.wait_for(lambda: self._seq != seq or self._stop.is_set(), timeout=wait_s)
        return self._snapshot

    # -- the thread ------------------------------------------------------------------------------
    def _run(self, app_context) -> None:
        with app_context():
            next_t = time.monotonic()
            while not self._stop.is_set():
                try:
                    self._beat()
                except Exception:  # one bad period must not end the fleet view
                    log.exception("fleet watcher: a period failed")
                next_t = max(next_t + self.period_s(), time.monotonic())  # late: the next now, no burst
                self._wake.wait(max(0.0, next_t - time.monotonic()))
                if self._wake.is_set():
                    self._wake.clear()
                    next_t = time.monotonic()

    def _beat(self) -> None:
        links = list(self.links())
        now = self.clock()
        for link in links:  # online/offline changes, noted every period even with nobody watching
            reading = self._readings.get(link.address)
            if reading is None:
                self._readings[link.address] = RobotReading(now, link.online)
            elif reading.online != link.online:
                reading.online, reading.since = link.online, now
                if not link.online:
                    reading.moving = None  # unknown while unreachable; the e-stop is kept as last known
        if time.monotonic() - self._asked > IDLE_S:
            return
        self._read_agents([link for link in links if link.online])
        snapshot = self._build(links)
        with self._fresh:
            self._seq += 1
            snapshot["seq"] = self._seq
            self._snapshot = snapshot
            self._fresh.notify_all()

    def _read_agents(self, links: list) -> None:
        due = time.monotonic() - self.battery_every_s()
        jobs = [self._submit(link, "state", self._read_state) for link in links]
        jobs += [self._submit(link, "health", self._read_battery) for link in links
                 if self._readings[link.address].battery_at <= due]
        wait([job for job in jobs if job is not None], timeout=STATE_TIMEOUT_S + HEALTH_TIMEOUT_S)

    def _submit(self, link, call: str, read) -> Future | None:
        """One read per robot and call at a time: robots that do not answer must not pile up
        reads faster than they time out (their rows keep the last known values meanwhile)."""
        key = (link.address, call)
        running = self._in_flight.get(key)
        if running is not None and not running.done():
            return None
        self._in_flight[key] = job = self._pool.submit(read, link)
        return job

    def _read_state(self, link) -> None:
        reading = self._readings[link.address]
        try:
            safety = link.call("state", timeout=STATE_TIMEOUT_S).get("safety") or {}
        except Exception:  # a LinkError, or an agent that answers something else: unknown, not a crash
            return
        if isinstance(safety.get("estop"), bool):
            reading.estop = safety["estop"]
            reason = safety.get("estop_reason")
            reading.estop_reason = str(reason)[:200] if reason and reading.estop else None
        reading.moving = _moving(safety)
        reading.checked_at = self.clock()

    def _read_battery(self, link) -> None:
        reading = self._readings[link.address]
        reading.battery_at = time.monotonic()
        try:
            battery = link.call("health", timeout=HEALTH_TIMEOUT_S).get("battery") or {}
        except Exception:
            return
        percentage = _number(battery.get("percentage")) if isinstance(battery, dict) else None
        reading.battery = None if percentage is None else round(max(0.0, min(100.0, percentage)), 1)

    def _build(self, links: list) -> dict:
        rows = []
        for link in links:
            reading = self._readings[link.address]
            online = link.online
            state = "offline" if not online else "estop" if reading.estop else "online"
            camera = None
            found = _first_camera(link)
            if found is not None:
                camera_id, stream = found
                rate = link.rate(stream) if online else None
                age = link.age(stream)
                fps = round(rate[0], 1) if rate else None
                camera = {"id": f"{link.name}/{camera_id}", "camera": camera_id, "fps": fps,
                          "age_ms": None if age is None else round(age * 1000, 1),
                          "live": bool(online and age is not None and age < LIVE_CAMERA_S)}
            rows.append({
                "name": link.name, "address": link.address, "online": online, "state": state,
                "since": reading.since, "estop": reading.estop, "estop_reason": reading.estop_reason,
                "moving": reading.moving if online else None, "checked_at": reading.checked_at,
                "battery": reading.battery, "latency_ms": link.latency_ms() if online else None,
                "error": None if online else link.status(with_pose=False).get("error"),
                "camera": camera,
            })
        rows.sort(key=lambda r: (ORDER[r["state"]], r["name"]))
        counts = {s: sum(1 for r in rows if r["state"] == s) for s in ORDER}
        return {"generated_at": self.clock(), "period_s": self.period_s(), "counts": counts, "robots": rows}
