"""A differential-drive Duckiebot (DB21-like): wheel PWM -> wheel speed, acceleration limit,
a little seeded noise, wheel encoders, ToF range, IMU and battery. Stepped with a fixed dt,
so a run is a pure function of the seed and the commands."""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from .world import DuckietownMap

WHEEL_RADIUS = 0.0318  # m
BASELINE = 0.1  # m, distance between the wheels
TICKS_PER_REV = 135
MAX_WHEEL_SPEED = 0.7  # m/s at PWM 1
MAX_WHEEL_ACCEL = 3.0  # m/s^2
TOF_MAX = 1.2  # m
ROBOT_RADIUS = 0.07  # m, for staying inside the map


@dataclass
class RobotState:
    x: float
    y: float
    yaw: float
    wheel_left: float = 0.0  # m/s, measured
    wheel_right: float = 0.0
    target_left: float = 0.0  # m/s, from the last command
    target_right: float = 0.0
    angle_left: float = 0.0  # rad, cumulative wheel angle (positive forward)
    angle_right: float = 0.0
    accel_x: float = 0.0
    battery: float = 100.0  # percent
    t: float = 0.0  # simulated seconds
    leds: dict = field(default_factory=dict)

    @property
    def v(self) -> float:
        return (self.wheel_left + self.wheel_right) / 2

    @property
    def omega(self) -> float:
        return (self.wheel_right - self.wheel_left) / BASELINE


def wheels_for(v: float, omega: float) -> tuple[float, float]:
    """Wheel speeds for a body velocity; scaled down together (same curvature) when too fast."""
    left, right = v - omega * BASELINE / 2, v + omega * BASELINE / 2
    peak = max(abs(left), abs(right))
    if peak > MAX_WHEEL_SPEED:
        left, right = left * MAX_WHEEL_SPEED / peak, right * MAX_WHEEL_SPEED / peak
    return left, right


def velocity_for_pwm(left: float, right: float) -> tuple[float, float]:
    """Body velocity (v, omega) that wheel duty cycles in [-1, 1] ask for."""
    vl, vr = left * MAX_WHEEL_SPEED, right * MAX_WHEEL_SPEED
    return (vl + vr) / 2, (vr - vl) / BASELINE


class SimRobot:
    def __init__(self, world: DuckietownMap, seed: int = 0, noise: float = 0.01):
        self.world = world
        self.rng = np.random.default_rng(seed)
        self.noise = noise
        self.state = RobotState(*world.start)

    def set_velocity(self, v: float, omega: float) -> None:
        self.state.target_left, self.state.target_right = wheels_for(v, omega)

    def stop_now(self) -> None:
        self.state.target_left = self.state.target_right = 0.0

    def step(self, dt: float) -> None:
        s = self.state
        before = s.v
        for side in ("left", "right"):
            current, target = getattr(s, f"wheel_{side}"), getattr(s, f"target_{side}")
            delta = max(-MAX_WHEEL_ACCEL * dt, min(MAX_WHEEL_ACCEL * dt, target - current))
            new = current + delta
            if target == 0.0 and abs(new) < 1e-3:
                new = 0.0
            setattr(s, f"wheel_{side}", new)
        # the ground is never perfect: a small multiplicative slip on each wheel
        slip_l = 1 + self.noise * self.rng.standard_normal() if s.wheel_left else 1.0
        slip_r = 1 + self.noise * self.rng.standard_normal() if s.wheel_right else 1.0
        vl, vr = s.wheel_left * slip_l, s.wheel_right * slip_r
        v, omega = (vl + vr) / 2, (vr - vl) / BASELINE
        # exact integration of a constant-curvature arc over dt
        if abs(omega) < 1e-9:
            dx, dy = v * dt * math.cos(s.yaw), v * dt * math.sin(s.yaw)
        else:
            r = v / omega
            dx = r * (math.sin(s.yaw + omega * dt) - math.sin(s.yaw))
            dy = -r * (math.cos(s.yaw + omega * dt) - math.cos(s.yaw))
        width, height = self.world.size_m
        s.x = min(max(s.x + dx, ROBOT_RADIUS), width - ROBOT_RADIUS)
        s.y = min(max(s.y + dy, ROBOT_RADIUS), height - ROBOT_RADIUS)
        s.yaw = math.atan2(math.sin(s.yaw + omega * dt), math.cos(s.yaw + omega * dt))
        s.angle_left += vl * dt / WHEEL_RADIUS
        s.angle_right += vr * dt / WHEEL_RADIUS
        s.accel_x = (s.v - before) / dt
        s.battery = max(0.0, s.battery - dt * (0.002 + 0.01 * (abs(vl) + abs(vr))))
        s.t += dt

    # -- sensors ------------------------------------------------------------------------------
    def tof_range(self) -> float:
        """Distance ahead to the edge of the drivable area (the ToF sees the curb), max 1.2 m."""
        s = self.state
        c, sn = math.cos(s.yaw), math.sin(s.yaw)
        d = 0.0
        while d < TOF_MAX:
            if not self.world.drivable_at(s.x + c * (d + 0.05), s.y + sn * (d + 0.05)):
                return round(d, 3)
            d += 0.01
        return TOF_MAX

    def encoders(self) -> dict:
        s = self.state
        to_ticks = TICKS_PER_REV / (2 * math.pi)
        return {"left_ticks": int(s.angle_left * to_ticks), "right_ticks": int(s.angle_right * to_ticks),
                "resolution_rad": 2 * math.pi / TICKS_PER_REV,
                "axis_left_rad": s.angle_left, "axis_right_rad": s.angle_right}

    def imu(self) -> dict:
        s = self.state
        n = self.rng.normal(0, 0.01, 3)
        return {"angular_velocity": [float(n[0]), float(n[1]), s.omega + float(n[2])],
                "linear_acceleration": [s.accel_x + float(n[0]), float(n[1]), 9.81 + float(n[2])]}
