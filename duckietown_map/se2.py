"""Planar rigid motions (SE(2)) as plain ``(x, y, theta)`` tuples.

The lane centre lines are SE(2) geodesics between control poses (q(a) = q0 exp(a log(q0^-1 q1))),
so this module has exactly the group operations they need: compose, inverse, log and exp.
"""

from __future__ import annotations

import math
from typing import NamedTuple


class Pose(NamedTuple):
    x: float
    y: float
    theta: float  # radians, counter-clockwise from +x


class Twist(NamedTuple):
    """A Lie-algebra element: body velocity (vx, vy) and angular velocity omega, per unit time."""

    vx: float
    vy: float
    omega: float


_SMALL = 1e-9


def wrap_angle(a: float) -> float:
    """``a`` in (-pi, pi]."""
    w = math.atan2(math.sin(a), math.cos(a))
    return math.pi if w == -math.pi else w


def compose(a: Pose, b: Pose) -> Pose:
    """``a * b``: ``b`` expressed in ``a``'s frame, brought to the world frame."""
    c, s = math.cos(a.theta), math.sin(a.theta)
    return Pose(a.x + c * b.x - s * b.y, a.y + s * b.x + c * b.y, wrap_angle(a.theta + b.theta))


def inverse(a: Pose) -> Pose:
    c, s = math.cos(a.theta), math.sin(a.theta)
    return Pose(-c * a.x - s * a.y, s * a.x - c * a.y, wrap_angle(-a.theta))


def relative(a: Pose, b: Pose) -> Pose:
    """``a^-1 * b``: ``b`` seen from ``a``."""
    return compose(inverse(a), b)


def _v_coefficients(theta: float) -> tuple[float, float]:
    # exp's translation is V(theta) @ (vx, vy) with V = [[A, -B], [B, A]].
    if abs(theta) < _SMALL:
        return 1.0 - theta * theta / 6.0, theta / 2.0
    return math.sin(theta) / theta, (1.0 - math.cos(theta)) / theta


def exp(v: Twist) -> Pose:
    a, b = _v_coefficients(v.omega)
    return Pose(a * v.vx - b * v.vy, b * v.vx + a * v.vy, wrap_angle(v.omega))


def log(q: Pose) -> Twist:
    """The twist whose exp is ``q``, with omega = q.theta in (-pi, pi]."""
    a, b = _v_coefficients(q.theta)
    det = a * a + b * b
    return Twist((a * q.x + b * q.y) / det, (-b * q.x + a * q.y) / det, q.theta)

