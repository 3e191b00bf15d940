"""What every backend provides to the agent."""

from __future__ import annotations

from abc import ABC, abstractmethod
from typing import Any, Awaitable, Callable

from ..streams import StreamHub

CAMERA_STREAM = "camera/front"
TELEMETRY_STREAM = "telemetry"
LOCALIZATION_STREAM = "localization"  # poses in the map frame, each with its time (docs/robot-agent.md)

SENSOR_STALE_S = 2.0  # a sensor without new data for this long is a warning in the health

EventSink = Callable[[str, dict], None]


def sensor_status(label: str, age_s: float | None, where: str = "") -> dict[str, Any]:
    """A sensor's health from the age of its newest data (None: none yet); ``where`` says where
    the data comes from (a topic), for the message."""
    source = f" ({where})" if where else ""
    if age_s is None:
        return {"status": "warn", "age_s": None, "message": f"no {label} data yet{source}"}
    if age_s > SENSOR_STALE_S:
        return {"status": "warn", "age_s": round(age_s, 3),
                "message": f"no {label} data for {age_s:.1f} s{source} (stale after {SENSOR_STALE_S:g} s)"}
    return {"status": "ok", "age_s": round(age_s, 3), "message": ""}


class Backend(ABC):
    kind: str = "?"

    def __init__(self, robot: str):
        self.robot = robot
        self._event_sink: EventSink | None = None

    def set_event_sink(self, sink: EventSink) -> None:
        """Where the backend's own events (a collision, a lights change) go: the agent's link."""
        self._event_sink = sink

    def emit(self, name: str, data: dict) -> None:
        if self._event_sink is not None:
            self._event_sink(name, data)

    @abstractmethod
    def describe(self) -> dict[str, Any]:
        """Robot name, type, capabilities, cameras, sensors, streams (the welcome message)."""

    @abstractmethod
    async def start(self, hub: StreamHub) -> None:
        """Start producing streams into ``hub``."""

    @abstractmethod
    async def stop(self) -> None:
        """Stop producing; the robot must be stopped by then."""

    @abstractmethod
    def apply_velocity(self, v: float, omega: float) -> None:
        """Send the (already safety-checked) velocity to the robot."""

    @abstractmethod
    def measured(self) -> dict[str, Any]:
        """Measured velocity {"v", "omega"} and, where known, "pose" {"x", "y", "yaw"}."""

    def set_leds(self, leds: dict[str, Any]) -> None:
        """LED colours by name, each {r, g, b} in 0..1 (AIDO commands: leds.clean them); optional."""

    def leds(self) -> dict[str, Any] | None:
        """The LEDs as last set through the agent (all five names), None where unknown."""
        return None

    def sensor_health(self) -> dict[str, dict[str, Any]]:
        """Per sensor (``tof``, ``imu``): {status ok|warn, age_s, message}, for the agent's health."""
        return {}

    def battery(self) -> dict[str, Any] | None:
        """{"percentage": 0-100} where the robot reports it."""
        return None

    def odometry(self) -> dict[str, Any] | None:
        """Cumulative wheel angles for AIDO observations, where the robot has encoders."""
        return None

    def drive_blocked(self) -> str | None:
        """Why drive commands would reach nobody right now (the agent holds them with this
        reason instead of saying they were applied); None when they reach the robot."""
        return None

    def on_estop(self, engaged: bool, reason: str = "") -> None:
        """The agent's e-stop was engaged or cleared; robots with their own e-stop follow it."""

    def calls(self) -> dict[str, Callable[[dict], Awaitable[Any] | Any]]:
        """Extra RPC methods this backend answers (name -> handler(params))."""
        return {}
