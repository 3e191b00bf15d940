"""sensor_msgs/msg/Imu read from its serialized bytes (CDR, as rclpy hands them to a raw
subscription): the angular velocity and linear acceleration the telemetry shows.

Why not rclpy's message object: its covariances are fixed-size arrays, which rclpy builds as
numpy arrays, so the first IMU message would load numpy (~13 MiB) into an agent that never uses
it otherwise (ros_memory.py defers it). The layout is fixed by the message definition; a test
checks this reader against rclpy's own serialization (tests/integration/test_ros_memory.py).
"""

from __future__ import annotations

import math
import struct

# the encapsulation header's second byte: plain CDR, big or little endian (XCDR1, what
# rmw_fastrtps writes for ROS 2 types)
BYTE_ORDER = {0: ">", 1: "<"}
HEADER = 4  # encapsulation: 2 bytes kind, 2 bytes options; CDR alignment counts from after it
MAX_FRAME_ID = 4096
# after header.frame_id, aligned to 8: orientation (4), its covariance (9), angular velocity (3),
# its covariance (9), linear acceleration (3), its covariance (9)
DOUBLES = 37
ANGULAR_VELOCITY, LINEAR_ACCELERATION = 4 + 9, 4 + 9 + 3 + 9


def read_imu(raw: bytes) -> dict:
    """``{"angular_velocity": [x, y, z], "linear_acceleration": [x, y, z]}`` (rad/s, m/s^2;
    None for a value that is not finite). ValueError for bytes that are not an Imu message."""
    if len(raw) < HEADER + 12 or raw[0] != 0 or raw[1] not in BYTE_ORDER:
        raise ValueError("not a plain-CDR message (encapsulation header)")
    order = BYTE_ORDER[raw[1]]
    body = memoryview(raw)[HEADER:]
    (frame_id_length,) = struct.unpack_from(order + "I", body, 8)  # after stamp.sec, stamp.nanosec
    if frame_id_length > MAX_FRAME_ID:
        raise ValueError(f"header.frame_id of {frame_id_length} bytes")
    start = 12 + frame_id_length
    start += -start % 8
    if len(body) < start + 8 * DOUBLES:
        raise ValueError(f"{len(raw)} bytes: too short for an Imu message")
    values = struct.unpack_from(f"{order}{DOUBLES}d", body, start)

    def vector(at: int) -> list:
        return [v if math.isfinite(v) else None for v in values[at:at + 3]]

    return {"angular_velocity": vector(ANGULAR_VELOCITY), "linear_acceleration": vector(LINEAR_ACCELERATION)}
