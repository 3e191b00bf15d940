"""Safety, owned by the agent: every motion command passes here.

- Commands are validated (finite numbers) and clamped to the configured limits.
- Only one client drives at a time; another client's command is held while the driver is live.
- Speed-ups are acceleration-limited; slowing down and stopping are never delayed.
- Deadman: no valid command from the driver for ``deadman_s`` (default 0.5 s, at most 1 s)
  means zero, and so does the driver's link closing, at once.
- E-stop is latched until cleared; it zeroes the output immediately.
"""

from __future__ import annotations

import math
import threading
from dataclasses import dataclass
from typing import Callable


@dataclass
class Limits:
    max_v: float = 0.7  # m/s
    max_omega: float = 8.0  # rad/s
    max_accel: float = 1.5  # m/s^2, for speeding up
    max_alpha: float = 20.0  # rad/s^2, for turning faster
    deadman_s: float = 0.5

    def __post_init__(self):
        if not 0.05 <= self.deadman_s <= 1.0:
            raise ValueError("deadman_s must be between 0.05 and 1.0 seconds")
        for name in ("max_v", "max_omega", "max_accel", "max_alpha"):
            if not (math.isfinite(getattr(self, name)) and getattr(self, name) > 0):
                raise ValueError(f"{name} must be a positive number")


@dataclass
class Decision:
    v: float
    omega: float
    held: str | None = None  # why the command is not being applied


@dataclass
class SafetyState:
    estop: bool = False
    estop_reason: str = ""
    driver: str | None = None
    last_command_at: float = -math.inf
    target: tuple[float, float] = (0.0, 0.0)  # validated, clamped command
    output: tuple[float, float] = (0.0, 0.0)  # what the robot is told, after limits
    deadman_tripped: bool = True


def _clamp(value: float, limit: float) -> float:
    return max(-limit, min(limit, value))


def _toward(current: float, target: float, step: float) -> float:
    """Slowing down (toward zero, same direction) is immediate; speeding up, at most ``step``."""
    if target * current >= 0 and abs(target) <= abs(current):
        return target
    if target * current < 0:  # reversing: stop first, then speed up from zero
        current = 0.0
    return current + max(-step, min(step, target - current))


class Safety:
    def __init__(self, limits: Limits | None = None, on_event: Callable[[str, dict], None] | None = None):
        self.limits = limits or Limits()
        self.state = SafetyState()
        self._lock = threading.Lock()
        self._on_event = on_event or (lambda name, data: None)
        self._last_tick: float | None = None

    def command(self, client: str, v, omega, now: float) -> Decision:
        if not (isinstance(v, (int, float)) and isinstance(omega, (int, float))
                and not isinstance(v, bool) and not isinstance(omega, bool)
                and math.isfinite(v) and math.isfinite(omega)):
            return Decision(0.0, 0.0, "invalid command (numbers must be finite)")
        v, omega = _clamp(float(v), self.limits.max_v), _clamp(float(omega), self.limits.max_omega)
        with self._lock:
            s = self.state
            if s.estop:
                return Decision(0.0, 0.0, "e-stop is engaged")
            driver_live = s.driver is not None and now - s.last_command_at <= self.limits.deadman_s
            if driver_live and s.driver != client:
                return Decision(0.0, 0.0, f"{s.driver} is driving")
            s.driver, s.last_command_at, s.target = client, now, (v, omega)
            s.deadman_tripped = False
        return Decision(v, omega)

    def tick(self, now: float) -> tuple[float, float]:
        """Called by the control loop; returns the velocity to send to the robot now."""
        events = []
        with self._lock:
            s = self.state
            dt = 0.0 if self._last_tick is None else max(0.0, now - self._last_tick)
            self._last_tick = now
            if not s.deadman_tripped and now - s.last_command_at > self.limits.deadman_s:
                s.deadman_tripped, s.target = True, (0.0, 0.0)
                events.append(("deadman", {"driver": s.driver}))
            target = (0.0, 0.0) if s.estop else s.target
            v = _toward(s.output[0], target[0], self.limits.max_accel * dt)
            w = _toward(s.output[1], target[1], self.limits.max_alpha * dt)
            s.output = (v, w)
            out = s.output
        for name, data in events:
            self._on_event(name, data)
        return out

    def client_lost(self, client: str) -> bool:
        """The client's link closed: if it was driving, stop at once. True if it was."""
        with self._lock:
            s = self.state
            if s.driver != client:
                return False
            s.driver, s.target, s.output, s.deadman_tripped = None, (0.0, 0.0), (0.0, 0.0), True
        self._on_event("driver_lost", {"driver": client})
        return True

    def estop(self, reason: str = "") -> None:
        with self._lock:
            s = self.state
            s.estop, s.estop_reason = True, reason[:200]
            s.target, s.output = (0.0, 0.0), (0.0, 0.0)
        self._on_event("estop", {"engaged": True, "reason": reason[:200]})

    def clear_estop(self) -> None:
        with self._lock:
            self.state.estop, self.state.estop_reason = False, ""
            self.state.deadman_tripped, self.state.target = True, (0.0, 0.0)
        self._on_event("estop", {"engaged": False, "reason": ""})

    def stop_all(self) -> None:
        with self._lock:
            self.state.target, self.state.output, self.state.driver = (0.0, 0.0), (0.0, 0.0), None
            self.state.deadman_tripped = True

    def snapshot(self) -> dict:
        with self._lock:
            s = self.state
            return {"estop": s.estop, "estop_reason": s.estop_reason, "driver": s.driver,
                    "commanded": {"v": s.target[0], "omega": s.target[1]},
                    "output": {"v": s.output[0], "omega": s.output[1]}}
