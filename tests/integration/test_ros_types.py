"""duckietown_msgs as built by robot_agent.ros_types.build (make install-test runs it): current,
hashed as REP-2011 says, and byte-compatible with an independent CDR implementation (rosbags).
Serialisation only: no DDS participant is started."""

import json
from pathlib import Path

import pytest

from robot_agent.ros_types import build

DEFINITIONS = sorted((Path(build.__file__).parent / "duckietown_msgs" / "msg").glob("*.msg"))


@pytest.fixture(scope="module")
def store():
    from rosbags.typesys import Stores, get_types_from_msg, get_typestore

    s = get_typestore(Stores.ROS2_JAZZY)
    types = {}
    for path in DEFINITIONS:
        types.update(get_types_from_msg(path.read_text(), f"duckietown_msgs/msg/{path.stem}"))
    s.register(types)
    return s


def test_the_build_is_installed_and_current(capsys):
    assert build.main(["--check"]) == 0, capsys.readouterr().out


@pytest.mark.parametrize("definition", DEFINITIONS, ids=lambda p: p.stem)
def test_type_hashes_are_rosidls_and_match_rosbags(store, definition):
    install = build.RosInstall.find()
    described = json.loads((install.prefix / "share" / "duckietown_msgs" / "msg" / f"{definition.stem}.json").read_text())
    name = f"duckietown_msgs/msg/{definition.stem}"
    assert described["type_hashes"][0]["type_name"] == name
    assert described["type_hashes"][0]["hash_string"] == store.hash_rihs01(name)


def test_rclpy_and_rosbags_read_each_others_bytes(store):
    from duckietown_msgs.msg import LEDPattern, Twist2DStamped, WheelEncoderStamped
    from rclpy.serialization import deserialize_message, serialize_message
    from std_msgs.msg import ColorRGBA

    twist = Twist2DStamped(v=0.25, omega=-1.5)
    twist.header.stamp.sec, twist.header.frame_id = 17, "base"
    decoded = store.deserialize_cdr(serialize_message(twist), "duckietown_msgs/msg/Twist2DStamped")
    assert (decoded.v, decoded.omega, decoded.header.stamp.sec, decoded.header.frame_id) == (0.25, -1.5, 17, "base")

    pattern = LEDPattern(color_list=["red", ""], rgb_vals=[ColorRGBA(r=1.0, a=1.0)], color_mask=[1, -1],
                         frequency=2.0, frequency_mask=[0])
    decoded = store.deserialize_cdr(serialize_message(pattern), "duckietown_msgs/msg/LEDPattern")
    assert decoded.color_list == ["red", ""] and decoded.rgb_vals[0].r == 1.0 and list(decoded.color_mask) == [1, -1]

    cls = store.types["duckietown_msgs/msg/WheelEncoderStamped"]
    header = store.types["std_msgs/msg/Header"](stamp=store.types["builtin_interfaces/msg/Time"](sec=3, nanosec=4),
                                                frame_id="")
    raw = bytes(store.serialize_cdr(cls(header=header, data=2**32 - 1, resolution=135, type=1),
                                    "duckietown_msgs/msg/WheelEncoderStamped"))
    ticks = deserialize_message(raw, WheelEncoderStamped)
    assert (ticks.data, ticks.resolution, ticks.type, ticks.header.stamp.nanosec) == (2**32 - 1, 135, 1, 4)
    assert WheelEncoderStamped.ENCODER_TYPE_INCREMENTAL == 1
