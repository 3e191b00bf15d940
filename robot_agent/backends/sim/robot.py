"""A differential-drive Duckiebot (DB21-like): wheel PWM -> wheel speed, acceleration limit,
a little seeded noise, wheel encoders, ToF range, IMU and battery. Stepped with a fixed dt,
so a run is a pure function of the seed and the commands."""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from ..db21 import BASELINE, MAX_WHEEL_SPEED, WHEEL_RADIUS
from .world import DuckietownMap

TICKS_PER_REV = 135
MAX_WHEEL_ACCEL = 3.0  # m/s^2
TOF_MAX = 1.2  # m
ROBOT_RADIUS = 0.07  # m, for staying inside the map
# The body, a box around the robot's origin (the middle of the wheel axle), as other robots'
# cameras see it and as collisions are checked: a DB21 is about 18 x 13 cm and 12 cm tall.
BODY_LENGTH, BODY_WIDTH, BODY_HEIGHT = 0.18, 0.13, 0.12
BODY_BACK = 0.06  # m behind the axle; the rest is in front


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


def body_corners(x: float, y: float, yaw: float) -> np.ndarray:
    c, s = math.cos(yaw), math.sin(yaw)
    front, back, half = BODY_LENGTH - BODY_BACK, -BODY_BACK, BODY_WIDTH / 2
    local = ((back, -half), (front, -half), (front, half), (back, half))
    return np.array([(x + c * a - s * b, y + s * a + c * b) for a, b in local])


def bodies_overlap(a: np.ndarray, b: np.ndarray) -> bool:
    """Whether two convex polygons (corners in order) overlap: the separating axis test."""
    for poly in (a, b):
        for k in range(len(poly)):
            edge = poly[(k + 1) % len(poly)] - poly[k]
            axis = (-edge[1], edge[0])
            pa, pb = a @ axis, b @ axis
            if pa.max() <= pb.min() or pb.max() <= pa.min():
                return False
    return True


class SimRobot:
    def __init__(self, world: DuckietownMap, seed: int = 0, noise: float = 0.01,
                 pose: tuple[float, float, float] | None = None):
        self.world = world
        self.rng = np.random.default_rng(seed)
        # the IMU's noise has its own generator: reading the sensor does not change a run
        self.imu_rng = np.random.default_rng([seed, 2])
        self.noise = noise
        self.state = RobotState(*(pose or world.start))

    def place(self, x: float, y: float, yaw: float) -> None:
        """Put the robot down at a pose, standing still."""
        s = self.state
        s.x, s.y, s.yaw = x, y, math.atan2(math.sin(yaw), math.cos(yaw))
        s.wheel_left = s.wheel_right = s.target_left = s.target_right = 0.0

    def footprint(self, x: float | None = None, y: float | None = None, yaw: float | None = None) -> np.ndarray:
        """The body's four ground corners (4 x 2, metres, counter-clockwise) at the robot's pose
        or at the one given."""
        s = self.state
        return body_corners(s.x if x is None else x, s.y if y is None else y, s.yaw if yaw is None else yaw)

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
        n = self.imu_rng.normal(0, 0.01, 3)
        return {"angular_velocity": [float(n[0]), float(n[1]), s.omega + float(n[2])],
                "linear_acceleration": [s.accel_x + float(n[0]), float(n[1]), 9.81 + float(n[2])]}
