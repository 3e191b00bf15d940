"""The ROS bridge's logic without ROS: when drive commands go on the wire, odometry from encoder
ticks, robot profiles and their overrides (the ROS parts are in tests/integration)."""

import math

import pytest

from helpers import ROOT
from robot_agent.backends.ros_drive import DriveGate
from robot_agent.backends.ros_odometry import WheelOdometry
from robot_agent.backends.ros_profiles import (TWIST_STAMPED, WHEELS_CMD_STAMPED, Kinematics, resolve,
                                               table)


def sends(gate, values, start=0.0, step=0.02):
    """Feed (v, omega) at 50 Hz like the agent's control loop: the times something was sent."""
    return [round(start + i * step, 3) for i, (v, w) in enumerate(values) if gate.should_send(v, w, start + i * step)]


def test_nothing_is_sent_while_nobody_drives():
    gate = DriveGate()
    assert sends(gate, [(0.0, 0.0)] * 500) == []
    assert gate.silent


def test_every_change_goes_at_once_and_a_constant_command_at_10_hz():
    gate = DriveGate()
    assert sends(gate, [(0.1, 0.0), (0.2, 0.0), (0.2, 0.5)]) == [0.0, 0.02, 0.04]
    held = sends(gate, [(0.2, 0.5)] * 50, start=0.06)  # one second of the same command
    assert len(held) == 10 and all(b - a >= 0.095 for a, b in zip(held, held[1:]))


def test_after_stopping_the_final_zeros_then_silence():
    gate = DriveGate()
    sends(gate, [(0.3, 0.0)] * 10)
    zeros = sends(gate, [(0.0, 0.0)] * 500, start=0.2)  # ten seconds of zero
    assert zeros[0] == 0.2 and len(zeros) == 3 and zeros[-1] < 0.2 + 0.25
    assert gate.silent
    assert sends(gate, [(0.1, 0.0)], start=20.0) == [20.0]  # the next drive goes at once


def test_odometry_takes_signed_steps_across_the_uint32_wrap():
    odometry = WheelOdometry(Kinematics())
    start = 2**32 - 10
    for i in range(31):  # 1 s at 30 Hz, 135 ticks per revolution, forward
        t = i / 30
        odometry.on_ticks("left", (start + 4 * i) % 2**32, 135, t)
        odometry.on_ticks("right", (start + 4 * i) % 2**32, 135, t)
    angles = odometry.odometry()
    assert angles["left_ticks"] == angles["right_ticks"] == 120
    assert angles["axis_left_rad"] == pytest.approx(120 * 2 * math.pi / 135)
    v, omega = odometry.speed(1.0)
    assert v == pytest.approx(0.0318 * 120 * 2 * math.pi / 135, rel=0.01) and omega == pytest.approx(0)


def test_speed_is_zero_when_the_ticks_stop_and_unknown_when_the_encoders_go_silent():
    odometry = WheelOdometry(Kinematics())
    for i in range(10):
        odometry.on_ticks("left", 100 - i, 135, i / 30)  # backwards
        odometry.on_ticks("right", 100 + i, 135, i / 30)
    v, omega = odometry.speed(9 / 30)
    assert v == pytest.approx(0, abs=1e-9) and omega > 0  # turning on the spot, to the left
    odometry.on_ticks("left", 91, 135, 0.8)
    odometry.on_ticks("right", 109, 135, 0.8)
    assert odometry.speed(0.8) == (0.0, 0.0)  # no new tick for 0.5 s: standing still
    assert odometry.speed(5.0) is None
    assert not odometry.on_ticks("left", 5, 0, 6.0)  # a resolution of 0 cannot be right: ignored


def test_kinematics_round_trip():
    k = Kinematics()
    left, right = k.wheels(0.2, 1.0)
    v, omega = k.body(left * k.k, right * k.k)
    assert v == pytest.approx(0.2) and omega == pytest.approx(1.0)
    assert k.wheels(5.0, 0.0) == (1.0, 1.0)  # clamped to the driver's limit


def test_overrides_rename_drop_and_retype_topics():
    p = resolve("duckietown", ["drive=wheels_driver_node/wheels_cmd", "tof=off", "battery=battery/state"])
    assert p.topic("drive").type == WHEELS_CMD_STAMPED  # a stock Duckietown topic brings its type
    assert p.topic("tof") is None and p.topic("battery").type == "sensor_msgs/msg/BatteryState"
    assert resolve("duckietown", [], "twist_stamped").topic("drive").type == TWIST_STAMPED
    assert resolve("generic", ["drive=/cmd_vel"], "twist").topic("drive").name == "/cmd_vel"


@pytest.mark.parametrize("profile, overrides, drive_type, error", [
    ("turtlebot", [], None, "--ros-profile"),
    ("duckietown", ["wheels=x"], None, "ROLE one of"),
    ("duckietown", ["drive=bad name"], None, "not a ROS topic name"),
    ("duckietown", [], "pwm", "--ros-cmd-type"),
    ("duckietown", ["drive=off"], "twist", "needs a drive topic"),
])
def test_bad_profiles_and_overrides_are_refused_naming_the_flag(profile, overrides, drive_type, error):
    with pytest.raises(ValueError, match=error):
        resolve(profile, overrides, drive_type)


def test_the_docs_carry_the_profile_table():
    assert table() in (ROOT / "docs" / "robot-agent.md").read_text()
