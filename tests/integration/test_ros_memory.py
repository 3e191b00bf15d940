"""The ROS backend's memory settings (robot_agent/backends/ros_memory.py) on real rclpy: the
agent's process loads message type support without rosidl's code generator, and Fast DDS reads
the agent's profile without an error and still delivers every kind of message between processes
(participants inside scripts/netns-run; needs root, as `make test` has). That the whole bridge
works with both: tests/integration/test_ros.py and test_ros_duckietown.py."""

import json
import os
import subprocess
import sys
import textwrap

import pytest
from helpers import ROOT

from robot_agent.backends import ros_memory

ROS_ENV = {"ROS_DOMAIN_ID": "47", "ROS_AUTOMATIC_DISCOVERY_RANGE": "LOCALHOST", "ROS_STATIC_PEERS": "127.0.0.1"}
GENERATOR_MODULES = ("lark", "em", "rosidl_pycommon", "rosidl_parser.parser", ros_memory.GENERATOR)


def python(code: str) -> subprocess.CompletedProcess:
    """A fresh interpreter (no DDS participant: no network namespace needed)."""
    clean = {k: v for k, v in os.environ.items() if k not in ros_memory.FASTDDS_SETTINGS}
    return subprocess.run([sys.executable, "-c", textwrap.dedent(code)], capture_output=True, text=True,
                          timeout=90, cwd=ROOT, env={**clean, **ROS_ENV})


def last_json(result: subprocess.CompletedProcess):
    assert result.returncode == 0, f"{result.stdout[-2000:]}\n{result.stderr[-3000:]}"
    return json.loads(result.stdout.strip().splitlines()[-1])


def test_the_backend_gets_every_type_support_without_the_code_generator():
    """What create_publisher, create_subscription and the node's services do with each type,
    in the agent's process: none of them imports lark or empy."""
    seen = last_json(python("""
        import json, sys
        from robot_agent.backends.ros import RosBackend
        from robot_agent.backends.ros_messages import message_class
        from robot_agent.backends.ros_profiles import DUCKIETOWN
        backend = RosBackend("duck")  # the duckietown profile: every bridged type
        from rclpy.serialization import deserialize_message, serialize_message
        from rcl_interfaces.srv import GetParameters
        from type_description_interfaces.srv import GetTypeDescription
        names = sorted({t.type for t in DUCKIETOWN.topics.values() if t})
        round_trips = {}
        for cls in [message_class(n) for n in names] + [GetParameters.Request, GetTypeDescription.Response]:
            type(cls).__import_type_support__()  # what rclpy's check_for_type_support does
            assert cls._TYPE_SUPPORT is not None, cls
            round_trips[cls.__name__] = deserialize_message(serialize_message(cls()), cls) == cls()
        print(json.dumps({"round_trips": round_trips, "types": len(names),
                          "loaded": [m for m in %r if sys.modules.get(m) is not None]}))
        """ % (GENERATOR_MODULES,)))
    assert seen["types"] >= 7 and len(seen["round_trips"]) == seen["types"] + 2, seen
    assert all(seen["round_trips"].values()), seen
    assert seen["loaded"] == []


def test_a_duckietown_msgs_build_runs_as_a_subprocess_and_its_failure_is_reported(tmp_path):
    """The agent's process cannot run the generators: a build due on start goes to
    `python -m robot_agent.ros_types.build` (here an interpreter that fails as a missing
    compiler would), and what it said comes back in the error."""
    builder = tmp_path / "python"
    builder.write_text(f'#!/bin/sh\necho "$@" > {tmp_path / "argv"}\necho "cc: not found" >&2\nexit 1\n')
    builder.chmod(0o755)
    seen = last_json(python(f"""
        import json, sys
        from robot_agent.backends import ros
        from robot_agent.ros_types import build
        build.is_current = lambda package, install: False  # as after a definition changed
        sys.executable = {str(builder)!r}
        try:
            ros._ensure_duckietown_types()
            print(json.dumps(None))
        except ImportError as exc:
            print(json.dumps(str(exc)))
        """))
    assert seen and "cc: not found" in seen and "python -m robot_agent.ros_types.build" in seen
    assert (tmp_path / "argv").read_text().split() == ["-m", "robot_agent.ros_types.build"]


def test_type_support_still_works_where_the_generator_is_imported():
    """The control: without the agent's setting, the same import loads the generator (so the
    test above measures something)."""
    seen = last_json(python("""
        import json, sys
        from sensor_msgs.msg import Range
        type(Range).__import_type_support__()
        print(json.dumps([m for m in ("lark", "em") if sys.modules.get(m) is not None]))
        """))
    assert seen == ["lark", "em"]


PEERS = """
    import json, subprocess, sys, time
    import rclpy
    from geometry_msgs.msg import Twist
    from sensor_msgs.msg import CompressedImage
    from std_msgs.msg import String
    from rclpy.qos import QoSProfile, ReliabilityPolicy, qos_profile_sensor_data
    RELIABLE = QoSProfile(depth=50, reliability=ReliabilityPolicy.RELIABLE)  # keeps all 20 for resending
    TOPICS = {"/twist": (Twist, RELIABLE), "/image": (CompressedImage, qos_profile_sensor_data),
              "/text": (String, RELIABLE)}
    FRAME = bytes(range(256)) * 160  # 40 KB, as a camera frame

    def message(cls, i):
        m = cls()
        if cls is Twist:
            m.linear.x = float(i)
        elif cls is CompressedImage:
            m.format, m.data = "jpeg", FRAME
        else:
            m.data = f"text {i}"
        return m

    rclpy.init()
    if sys.argv[1:] == ["publisher"]:
        node = rclpy.create_node("publisher")
        pubs = [node.create_publisher(cls, topic, qos) for topic, (cls, qos) in TOPICS.items()]
        deadline = time.time() + 20
        while any(p.get_subscription_count() == 0 for p in pubs) and time.time() < deadline:
            time.sleep(0.05)
        time.sleep(1)  # the subscriber's side of discovery (best effort drops what comes before)
        for i in range(20):
            for pub, (cls, _) in zip(pubs, TOPICS.values()):
                pub.publish(message(cls, i))
            time.sleep(0.05)
        time.sleep(1)
        sys.exit(0)
    node = rclpy.create_node("subscriber")
    got = {topic: [] for topic in TOPICS}
    for topic, (cls, qos) in TOPICS.items():
        node.create_subscription(cls, topic, got[topic].append, qos)
    publisher = subprocess.Popen([sys.executable, "-c", sys.argv[1], "publisher"])
    deadline = time.time() + 30
    while publisher.poll() is None and time.time() < deadline:
        rclpy.spin_once(node, timeout_sec=0.05)
    publisher.wait(timeout=10)
    for _ in range(20):
        rclpy.spin_once(node, timeout_sec=0.05)
    print(json.dumps({"twist": [m.linear.x for m in got["/twist"]], "texts": len(got["/text"]),
                      "frames": len(got["/image"]),
                      "frames_intact": all(bytes(m.data) == FRAME for m in got["/image"])}))
"""


def delivered(profile) -> tuple[dict, str]:
    """A subscriber process and a publisher process (its child) with the given Fast DDS profile:
    what arrived, and what Fast DDS and rclpy printed."""
    code = textwrap.dedent(PEERS)
    env = {"FASTRTPS_DEFAULT_PROFILES_FILE": str(profile), "RMW_FASTRTPS_USE_QOS_FROM_XML": "1"}
    argv = [str(ROOT / "scripts" / "netns-run"), sys.executable, "-c", code, code]
    clean = {k: v for k, v in os.environ.items() if k not in ros_memory.FASTDDS_SETTINGS}
    result = subprocess.run(argv, capture_output=True, text=True, timeout=120, cwd=ROOT,
                            env={**clean, **ROS_ENV, **env})
    return last_json(result), result.stdout + result.stderr


def test_fast_dds_reads_the_agents_profile_and_delivers_every_kind_of_message():
    seen, output = delivered(ros_memory.FASTDDS_PROFILE)
    assert "XMLPARSER" not in output and " Error]" not in output, output[-3000:]
    assert seen["twist"] == [float(i) for i in range(20)]  # reliable, a bounded type (no data sharing)
    assert seen["texts"] == 20  # reliable, unbounded
    assert seen["frames"] >= 10 and seen["frames_intact"]  # best effort, 40 KB, over shared memory


def test_a_broken_profile_is_reported(tmp_path):
    """The control: Fast DDS says so when it cannot read a profile (which the test above checks
    it does not say)."""
    broken = tmp_path / "broken.xml"
    broken.write_text(ros_memory.FASTDDS_PROFILE.read_text().replace("DYNAMIC_REUSABLE", "DYNAMIC_SOMETIMES"))
    _, output = delivered(broken)
    assert "XMLPARSER" in output and "Error parsing" in output


def test_the_backend_points_fast_dds_at_the_profile_before_rclpy_starts():
    seen = last_json(python("""
        import json, os
        from robot_agent.backends.ros import RosBackend
        RosBackend("duck")
        names = ("FASTRTPS_DEFAULT_PROFILES_FILE", "RMW_FASTRTPS_USE_QOS_FROM_XML")
        print(json.dumps({k: os.environ.get(k) for k in names}))
        """))
    assert seen == {"FASTRTPS_DEFAULT_PROFILES_FILE": str(ros_memory.FASTDDS_PROFILE),
                    "RMW_FASTRTPS_USE_QOS_FROM_XML": "1"}


@pytest.mark.parametrize("setting", [{"FASTRTPS_DEFAULT_PROFILES_FILE": "/etc/robot/fastdds.xml"},
                                     {"RMW_FASTRTPS_USE_QOS_FROM_XML": "0"},
                                     {"RMW_FASTRTPS_PUBLICATION_MODE": "ASYNCHRONOUS"},
                                     {"RMW_IMPLEMENTATION": "rmw_cyclonedds_cpp"}])
def test_an_operators_middleware_configuration_is_left_alone(setting, tmp_path):
    environ = dict(setting)
    assert not ros_memory.use_fastdds_profile(environ, cwd=tmp_path)
    assert environ == setting


def test_a_default_profile_file_in_the_working_directory_is_left_alone(tmp_path):
    (tmp_path / "DEFAULT_FASTRTPS_PROFILES.xml").write_text("<dds/>")
    environ = {}
    assert not ros_memory.use_fastdds_profile(environ, cwd=tmp_path)
    assert environ == {}
    (tmp_path / "elsewhere").mkdir()
    assert ros_memory.use_fastdds_profile(environ, cwd=tmp_path / "elsewhere")  # the agent's, then
    assert environ["FASTRTPS_DEFAULT_PROFILES_FILE"] == str(ros_memory.FASTDDS_PROFILE)


def test_imu_bytes_are_read_as_rclpy_writes_them():
    """ros_imu.read_imu against rclpy's own serialization of sensor_msgs/Imu: every alignment of
    the doubles after header.frame_id (its length 0 to 9), values that are not finite."""
    seen = last_json(python("""
        import json, math
        from rclpy.serialization import serialize_message
        from sensor_msgs.msg import Imu
        from robot_agent.backends.ros_imu import read_imu
        cases = []
        for n in range(10):
            msg = Imu()
            msg.header.frame_id = "f" * n
            msg.header.stamp.sec, msg.header.stamp.nanosec = 1_700_000_000 + n, 999_999_999
            msg.orientation.w = 0.5
            msg.orientation_covariance[0] = msg.linear_acceleration_covariance[8] = 7.0
            msg.angular_velocity.x, msg.angular_velocity.y, msg.angular_velocity.z = 0.1 * n, -2.5, float("nan")
            msg.linear_acceleration.x, msg.linear_acceleration.y, msg.linear_acceleration.z = 1e-3, 0.0, 9.81 + n
            read = read_imu(serialize_message(msg))
            cases.append([read, [0.1 * n, -2.5, None], [1e-3, 0.0, 9.81 + n]])
        print(json.dumps(cases))
        """))
    assert len(seen) == 10
    for read, angular, linear in seen:
        assert read == {"angular_velocity": angular, "linear_acceleration": linear}


def test_numpy_and_pyyaml_wait_until_used():
    """The backend defers numpy and PyYAML: rclpy and every bridged type load without them, and
    the first real use (a message with a fixed-size array, a numpy submodule) loads them."""
    seen = last_json(python("""
        import json, sys
        from robot_agent.backends.ros import RosBackend
        from robot_agent.backends.ros_messages import message_class
        from robot_agent.backends.ros_profiles import DUCKIETOWN
        RosBackend("duck")
        import rclpy.node, rclpy.parameter
        from rcl_interfaces.srv import GetParameters
        from service_msgs.msg import ServiceEventInfo
        for name in {t.type for t in DUCKIETOWN.topics.values() if t}:
            message_class(name)
        mapped = lambda lib: any(lib in line for line in open("/proc/self/maps"))
        before = {"numpy": mapped("numpy"), "yaml": "yaml.loader" in sys.modules,
                  "stand_in": type(sys.modules["numpy"]).__name__}
        from robot_agent.backends import ros_memory
        ros_memory.stop_deferring()  # as the backend's start does once its node runs
        import yaml.constructor  # a submodule first: an ordinary import now, each module run once
        one_class = yaml.constructor.SafeConstructor is sys.modules["yaml.loader"].SafeConstructor
        from sensor_msgs.msg import CameraInfo
        shape = list(CameraInfo().k.shape)
        import numpy.linalg
        print(json.dumps({"before": before, "shape": shape, "norm": float(numpy.linalg.norm([3.0, 4.0])),
                          "numpy": mapped("numpy"), "real": type(sys.modules["numpy"]).__name__,
                          "one_class": one_class, "yaml": rclpy.parameter.yaml.safe_load("a: 1")}))
        """))
    assert seen["before"] == {"numpy": False, "yaml": False, "stand_in": "DeferredModule"}, seen
    assert seen["shape"] == [9] and seen["norm"] == 5.0 and seen["numpy"] and seen["real"] == "module"
    assert seen["one_class"] and seen["yaml"] == {"a": 1}  # rclpy's stand-in lends it the real PyYAML
