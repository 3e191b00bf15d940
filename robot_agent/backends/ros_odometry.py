"""Wheel odometry from Duckietown encoder ticks (WheelEncoderStamped): cumulative wheel angles
for AIDO observations, and the measured speed of the robot."""

from __future__ import annotations

import math
import threading
from collections import deque

from .ros_profiles import Kinematics

WINDOW_S = 0.25  # speed over the ticks of the last quarter second
STILL_S = 0.3  # no new tick for this long: the wheel stands still
LOST_S = 2.0  # no message at all for this long: speed unknown


class _Wheel:
    def __init__(self):
        self.first: int | None = None
        self.last_raw = 0
        self.ticks = 0  # since the first message, signed
        self.resolution = 0
        self.samples: deque[tuple[float, int]] = deque()  # (receipt time, ticks)
        self.heard_at = float("-inf")
        self.moved_at = float("-inf")

    def update(self, raw: int, resolution: int, now: float) -> None:
        if self.first is None:
            self.first = self.last_raw = raw
        # the counter is uint32 on the wire: a step back (reversing) wraps, so take the signed step
        step = (raw - self.last_raw + 2**31) % 2**32 - 2**31
        self.last_raw = raw
        self.ticks += step
        self.resolution = resolution
        self.heard_at = now
        if step or not self.samples:
            self.moved_at = now
        self.samples.append((now, self.ticks))
        while len(self.samples) > 2 and now - self.samples[1][0] >= WINDOW_S:
            self.samples.popleft()

    def angle(self) -> float:
        return self.ticks * 2 * math.pi / self.resolution if self.resolution else 0.0

    def rate(self, now: float) -> float | None:
        """rad/s, or None when the encoder is silent."""
        if now - self.heard_at > LOST_S or not self.resolution:
            return None
        if now - self.moved_at > STILL_S or len(self.samples) < 2:
            return 0.0
        (t0, k0), (t1, k1) = self.samples[0], self.samples[-1]
        return (k1 - k0) * 2 * math.pi / self.resolution / (t1 - t0) if t1 > t0 else 0.0


class WheelOdometry:
    def __init__(self, kinematics: Kinematics):
        self.kinematics = kinematics
        self._wheels = {"left": _Wheel(), "right": _Wheel()}
        self._lock = threading.Lock()

    def on_ticks(self, side: str, raw: int, resolution: int, now: float) -> bool:
        """One WheelEncoderStamped; False (and ignored) if it cannot be right."""
        if not (isinstance(raw, int) and isinstance(resolution, int) and 0 < resolution < 1_000_000):
            return False
        with self._lock:
            self._wheels[side].update(raw, resolution, now)
        return True

    def odometry(self) -> dict | None:
        with self._lock:
            left, right = self._wheels["left"], self._wheels["right"]
            if left.first is None or right.first is None:
                return None
            return {"resolution_rad": 2 * math.pi / left.resolution,
                    "axis_left_rad": left.angle(), "axis_right_rad": right.angle(),
                    "left_ticks": left.ticks, "right_ticks": right.ticks}

    def speed(self, now: float) -> tuple[float, float] | None:
        with self._lock:
            left, right = self._wheels["left"].rate(now), self._wheels["right"].rate(now)
        if left is None or right is None:
            return None
        return self.kinematics.body(left, right)
