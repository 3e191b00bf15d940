"""A DB21 Duckiebot's drive as AIDO agents command it: wheel duty cycles in [-1, 1] -> body
velocity. The simulator moves its robots by it and the AIDO endpoint turns an agent's PWM
commands into the agent's velocity commands with it, on every backend (so this module stays
free of numpy: a ROS robot's agent never loads it)."""

from __future__ import annotations

WHEEL_RADIUS = 0.0318  # m
BASELINE = 0.1  # m, distance between the wheels
MAX_WHEEL_SPEED = 0.7  # m/s at PWM 1


def velocity_for_pwm(left: float, right: float) -> tuple[float, float]:
    """Body velocity (v, omega) that wheel duty cycles in [-1, 1] ask for."""
    vl, vr = left * MAX_WHEEL_SPEED, right * MAX_WHEEL_SPEED
    return (vl + vr) / 2, (vr - vl) / BASELINE
