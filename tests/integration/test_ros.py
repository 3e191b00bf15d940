"""The ROS 2 backend with real rclpy (Fast DDS), inside a private network namespace so that
discovery can never leave the machine (scripts/netns-run; needs root, as `make test` has)."""

import json
import os
import subprocess
import sys

import pytest
from helpers import ROOT

ROBOT = "duck"


@pytest.fixture(scope="module")
def scenario():
    env = {**os.environ, "ROS_DOMAIN_ID": "42", "ROS_AUTOMATIC_DISCOVERY_RANGE": "LOCALHOST",
           "ROS_STATIC_PEERS": "127.0.0.1"}
    result = subprocess.run([str(ROOT / "scripts" / "netns-run"), sys.executable,
                             str(ROOT / "tests" / "integration" / "ros_scenario.py")],
                            capture_output=True, text=True, timeout=180, env=env, cwd=ROOT)
    line = next((l for l in result.stdout.splitlines() if l.startswith("RESULT ")), None)
    assert line, f"the ROS scenario did not finish:\n{result.stdout[-3000:]}\n{result.stderr[-3000:]}"
    return json.loads(line[len("RESULT "):])


def test_the_bridge_comes_up_over_the_link(scenario):
    assert scenario["online"] and scenario["describe_backend"] == "ros"
    assert scenario["camera_matched"] and scenario["cmd_matched"]


def test_jpeg_frames_arrive_byte_identical_with_their_stamps(scenario):
    assert scenario["frames_received"] >= 25  # of 30 published at 30 Hz, best effort
    assert scenario["frames_identical"]


def test_drive_commands_arrive_as_twist_stamped(scenario):
    assert scenario["cmd_seen"]
    assert scenario["cmd_last_values"] == [0.2, 0.5]


def test_deadman_publishes_zero_within_0_6_s_and_at_once_on_link_loss(scenario):
    assert scenario["deadman_zero_after_s"] is not None and scenario["deadman_zero_after_s"] < 0.6
    assert scenario["link_loss_zero_after_s"] is not None and scenario["link_loss_zero_after_s"] < 0.1
    assert scenario["zero_on_shutdown"]


def test_graph_introspection_lists_the_test_nodes_topics(scenario):
    topics = scenario["graph_topics"]
    assert topics[f"/{ROBOT}/camera_node/image/compressed"] == ["sensor_msgs/msg/CompressedImage"]
    assert topics[f"/{ROBOT}/car_cmd_switch_node/cmd"] == ["geometry_msgs/msg/TwistStamped"]
    assert "/tester" in scenario["graph_nodes"] and f"/{ROBOT}/robot_agent_bridge" in scenario["graph_nodes"]


def test_generic_topic_echo_converts_messages_to_maps(scenario):
    echo = scenario["echo"]
    assert echo["type"] == "geometry_msgs/msg/TwistStamped"
    assert 8 <= echo["rate_hz"] <= 12  # the 10 Hz keep-alive of the command topic
    assert set(echo["samples"][0]) == {"header", "twist"}


def test_dashboard_teleop_commands_reach_an_rclpy_subscriber(scenario):
    assert scenario["teleop_acquired"]
    assert scenario["teleop_reached_rclpy"], scenario["teleop_acks_held"]


def test_dashboard_diagnostics_measure_a_topic_rate_within_10_percent(scenario):
    graph = scenario["diag_graph"]
    assert graph["source"] == "ros"
    assert graph["topics"]["/tester/range"] == [["sensor_msgs/msg/Range"], 1]
    echo = scenario["diag_echo"]
    assert echo["error"] is None
    published = echo["published_hz"]
    assert abs(published - 20) < 1  # the test's own publisher really ran at 20 Hz
    assert abs(echo["rate_hz"] - published) <= 0.1 * published, echo
    assert echo["bandwidth_bps"] > 0
    assert 0 <= echo["latency_ms"] < 100  # header stamp to receipt, same clock
    assert {"header", "range"} <= set(echo["fields"])
