"""When the ROS bridge publishes a drive command, and how each drive type carries (v, omega).

Silence when nobody drives: a robot's autonomy stack (lane following) shares the command path,
so the bridge publishes only while the commanded velocity is not zero, plus the final zeros
after it stops (release, deadman, link loss, e-stop, shutdown), then nothing."""

from __future__ import annotations

from .ros_profiles import TWIST, TWIST2D_STAMPED, TWIST_STAMPED, WHEELS_CMD_STAMPED, Kinematics

KEEPALIVE_S = 0.1  # a constant non-zero command is repeated at 10 Hz (robot-side timeouts)
FINAL_ZEROS_S = 0.25  # after stopping, zeros for this long (3 messages), then silence
SLACK_S = 0.005  # the control loop's ticks jitter: 99.9 ms after the last send counts as due


class DriveGate:
    """Decides, for each velocity the agent applies, whether it goes on the wire."""

    def __init__(self, keepalive_s: float = KEEPALIVE_S, final_zeros_s: float = FINAL_ZEROS_S):
        self.keepalive_s, self.final_zeros_s = keepalive_s, final_zeros_s
        self._last: tuple[float, float] = (0.0, 0.0)
        self._sent_at = float("-inf")
        self._stopped_at: float | None = None  # None: silent (nothing to finish)

    @property
    def silent(self) -> bool:
        return self._last == (0.0, 0.0) and self._stopped_at is None

    def should_send(self, v: float, omega: float, now: float) -> bool:
        value = (float(v), float(omega))
        moving = value != (0.0, 0.0)
        if value != self._last:
            send = True
        elif moving:
            send = now - self._sent_at >= self.keepalive_s - SLACK_S
        elif self._stopped_at is not None and now - self._stopped_at < self.final_zeros_s:
            send = now - self._sent_at >= self.keepalive_s - SLACK_S
        else:
            self._stopped_at = None
            send = False
        if send:
            if not moving and self._last != (0.0, 0.0):
                self._stopped_at = now
            self._last, self._sent_at = value, now
        return send


def fill(msg, type_name: str, v: float, omega: float, stamp, kinematics: Kinematics) -> None:
    """Write (v, omega) into a drive message of ``type_name`` (an instance of its class)."""
    if type_name == TWIST2D_STAMPED:
        msg.header.stamp, msg.v, msg.omega = stamp, float(v), float(omega)
    elif type_name == WHEELS_CMD_STAMPED:
        msg.header.stamp = stamp
        msg.vel_left, msg.vel_right = kinematics.wheels(v, omega)
    elif type_name == TWIST_STAMPED:
        msg.header.stamp = stamp
        msg.twist.linear.x, msg.twist.angular.z = float(v), float(omega)
    elif type_name == TWIST:
        msg.linear.x, msg.angular.z = float(v), float(omega)
    else:
        raise ValueError(f"not a drive type: {type_name}")
