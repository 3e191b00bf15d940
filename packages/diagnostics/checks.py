"""The checks: every threshold rule with its status (ok, warn, fail, unknown) and value. The
monitor evaluates them periodically; alerts and the autolab's gates read the result."""

from __future__ import annotations

import time


def grade(value, warn, fail, higher_is_worse=True) -> str:
    if value is None:
        return "unknown"
    worse = (lambda a, b: a >= b) if higher_is_worse else (lambda a, b: a <= b)
    return "fail" if worse(value, fail) else "warn" if worse(value, warn) else "ok"


class Hysteresis:
    """A check's shown status changes only after the new status held for ``hold_s`` (every
    evaluation in that time said so), so a value near a threshold does not flap. Leaving
    "unknown" (the first data arrived) is shown at once."""

    def __init__(self, hold_s, clock=time.monotonic):
        self.hold_s = hold_s  # a number, or a callable returning one (the live setting)
        self.clock = clock
        self._shown: dict[str, str] = {}
        self._pending: dict[str, tuple[str, float]] = {}  # check id -> (new status, since)

    def apply(self, results: list[dict]) -> list[dict]:
        now = self.clock()
        hold = self.hold_s() if callable(self.hold_s) else self.hold_s
        for c in results:
            cid, measured = c["id"], c["status"]
            shown = self._shown.get(cid)
            if shown is None or shown == "unknown" or measured == shown:
                self._shown[cid] = measured
                self._pending.pop(cid, None)
                continue
            status, since = self._pending.get(cid, (None, now))
            if status != measured:
                since = now
                self._pending[cid] = (measured, now)
            if now - since >= hold:
                self._shown[cid] = measured
                self._pending.pop(cid, None)
            else:
                c["status"] = shown
                c["message"] = (f"{c['message']}; " if c["message"] else "") + f"now {measured}, shown after {hold:g} s"
        return results


def evaluate(settings, dashboard: dict, robots: list[dict], cameras: list[dict], illumination: list[dict],
             process_cpu: float | None = None, pid: int | None = None) -> list[dict]:
    s = settings
    host = dashboard["host"]
    out = [
        {"id": "dashboard.cpu", "name": "Dashboard process CPU", "value": process_cpu,
         "status": grade(process_cpu, 85, 97),
         "message": f"percent of one core used by the dashboard process (pid {pid}), not the whole host"},
        {"id": "dashboard.disk", "name": "Dashboard disk", "value": host["disk"]["percent"],
         "status": grade(host["disk"]["percent"], 90, 97), "message": "percent used of /"},
    ]
    for r in robots:
        rid = r["name"]
        out.append({"id": f"{rid}.link", "name": f"{rid} link", "value": r["status"],
                    "status": "ok" if r["status"] == "online" else "fail",
                    "message": "" if r["status"] == "online" else "the robot agent does not answer"})
        out.append({"id": f"{rid}.latency", "name": f"{rid} link latency", "value": r["latency_ms"],
                    "status": grade(r["latency_ms"], s.latency_warn_ms, s.latency_fail_ms),
                    "message": "ms, median round trip"})
        battery = (r["battery"] or {}).get("percentage")
        out.append({"id": f"{rid}.battery", "name": f"{rid} battery", "value": battery,
                    "status": grade(battery, s.battery_warn_pct, s.battery_fail_pct, higher_is_worse=False),
                    "message": "percent"})
        temps = list(((r["host"] or {}).get("temperatures") or {}).values())
        hottest = max(temps) if temps else None
        out.append({"id": f"{rid}.temperature", "name": f"{rid} temperature", "value": hottest,
                    "status": grade(hottest, s.temperature_warn_c, s.temperature_fail_c),
                    "message": "degrees C, hottest sensor"})
        out += sensor_checks(rid, r.get("sensors"))
        if r.get("ros") is not None:
            out += ros_checks(rid, r["ros"])
    for cam in cameras:  # a stream that stopped (sim streams; ROS topics behind them)
        age = cam["age_s"]
        watched = cam["online"] and cam.get("watched", True)
        out.append({"id": f"{cam['id']}.frames", "name": f"{cam['id']} frames", "value": age if watched else None,
                    "status": grade(age, s.frame_age_warn_s, s.frame_age_fail_s) if watched else "unknown",
                    "message": "seconds since the newest frame" if watched else "not streamed: nobody watches this camera"})
    for report in illumination:
        verdict = report["verdict"]
        out.append({"id": f"{report['camera']}.illumination", "name": f"{report['camera']} illumination",
                    "value": verdict, "status": {"ok": "ok", "unknown": "unknown"}.get(verdict, "fail"),
                    "message": report.get("reason", "")})
    stamp = time.time()
    for check in out:
        check["t"] = stamp
    return out


SENSOR_NAMES = {"tof": "ToF", "imu": "IMU"}


def sensor_checks(rid: str, sensors: dict | None) -> list[dict]:
    """A check per sensor the agent's health reports: warn when its data stopped (stale)."""
    out = []
    for key, sensor in sorted((sensors or {}).items()):
        if not isinstance(sensor, dict):
            continue
        status = sensor.get("status")
        out.append({"id": f"{rid}.{key}", "name": f"{rid} {SENSOR_NAMES.get(key, key)}", "value": sensor.get("age_s"),
                    "status": status if status in ("ok", "warn", "fail") else "unknown",
                    "message": sensor.get("message") or "seconds since its newest data"})
    return out


def _with_hint(problem: str, hint: str | None) -> str:
    return f"{problem}. To fix: {hint}" if hint else problem


def ros_checks(rid: str, status: dict) -> list[dict]:
    """The ROS bridge as it sees the graph (the agent's ros.status): whether the robot's nodes
    are there, whether drive commands reach a subscriber (or why they are held), and the other
    bridged topics that reach nobody or that nobody publishes; each with what to do about it."""
    if status.get("error"):
        return [{"id": f"{rid}.ros", "name": f"{rid} ROS graph", "value": None, "status": "unknown",
                 "message": f"the bridge did not say: {status['error']}"}]
    problem = status.get("problem")
    nodes = status.get("robot_nodes") or []
    out = [{"id": f"{rid}.ros", "name": f"{rid} ROS graph", "value": len(nodes),
            "status": "fail" if problem else "ok",
            "message": problem or f"robot nodes (profile {status.get('profile')}): {', '.join(nodes)}"}]
    topics = [t for t in status.get("topics") or [] if isinstance(t, dict)]
    drive = next((t for t in topics if t.get("role") == "drive"), None)
    if drive is not None:
        held = drive.get("problem")
        out.append({"id": f"{rid}.drive", "name": f"{rid} drive commands", "value": "held" if held else "reach",
                    "status": "fail" if held else "ok",
                    "message": (_with_hint(held, drive.get("hint")) if held
                                else f"reach {drive.get('topic')} ({drive.get('type')})")})
    if problem:  # without the robot's nodes every topic reaches nobody: the graph check says why
        return out
    others = [t for t in topics if t.get("role") != "drive" and t.get("problem")]
    out.append({"id": f"{rid}.ros.topics", "name": f"{rid} ROS topics", "value": len(others),
                "status": "warn" if others else "ok",
                "message": "; ".join(f"{t.get('role')}: {_with_hint(t['problem'], t.get('hint'))}" for t in others)
                or "every bridged topic has its publisher or subscriber"})
    return out
