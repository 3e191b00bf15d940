"""ros_imu.read_imu on bytes built here (both byte orders, bad input); against rclpy's own bytes:
tests/integration/test_ros_memory.py."""

import struct

import pytest

from robot_agent.backends.ros_imu import read_imu


def imu_bytes(order: str, frame_id: bytes, doubles: list[float], kind: int | None = None) -> bytes:
    head = bytes([0, {"<": 1, ">": 0}[order] if kind is None else kind, 0, 0])
    body = struct.pack(order + "iI", 1, 2) + struct.pack(order + "I", len(frame_id) + 1) + frame_id + b"\0"
    body += b"\0" * (-len(body) % 8)
    return head + body + struct.pack(f"{order}37d", *doubles)


DOUBLES = [float(i) for i in range(37)]  # orientation 0-3, ..., angular velocity 13-15, acceleration 25-27


@pytest.mark.parametrize("order", ["<", ">"])
@pytest.mark.parametrize("frame_id", [b"", b"imu", b"imu_link_7"])
def test_reads_angular_velocity_and_linear_acceleration(order, frame_id):
    assert read_imu(imu_bytes(order, frame_id, DOUBLES)) == {"angular_velocity": [13.0, 14.0, 15.0],
                                                             "linear_acceleration": [25.0, 26.0, 27.0]}


def test_values_that_are_not_finite_are_none():
    doubles = DOUBLES[:13] + [float("nan"), float("inf"), 1.0] + DOUBLES[16:]
    assert read_imu(imu_bytes("<", b"", doubles))["angular_velocity"] == [None, None, 1.0]


@pytest.mark.parametrize("raw, message", [
    (b"", "encapsulation"),
    (imu_bytes("<", b"imu", DOUBLES, kind=7), "encapsulation"),  # XCDR2: not what it reads
    (imu_bytes("<", b"imu", DOUBLES)[:-8], "too short"),
    (bytes([0, 1, 0, 0]) + struct.pack("<iII", 1, 2, 1 << 20) + b"\0" * 400, "frame_id"),
])
def test_bytes_that_are_not_an_imu_message_are_refused(raw, message):
    with pytest.raises(ValueError, match=message):
        read_imu(raw)
