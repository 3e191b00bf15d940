"""A Duckiebot over ROS 2: the duckietown profile against a Duckietown-like robot written from
the duckietown_msgs definitions (duckietown_robot.py), real rclpy (Fast DDS), the dashboard's
Drive page in real Chromium and an unmodified AIDO agent, all inside a private network namespace
(scripts/netns-run; needs root, as `make test` has)."""

import json
import os
import subprocess
import sys

import pytest
from helpers import ROOT

pytestmark = pytest.mark.slow


@pytest.fixture(scope="module")
def seen():
    env = {**os.environ, "ROS_DOMAIN_ID": "46", "ROS_AUTOMATIC_DISCOVERY_RANGE": "LOCALHOST",
           "ROS_STATIC_PEERS": "127.0.0.1"}
    result = subprocess.run([str(ROOT / "scripts" / "netns-run"), sys.executable,
                             str(ROOT / "tests" / "integration" / "ros_duckietown_scenario.py")],
                            capture_output=True, text=True, timeout=300, env=env, cwd=ROOT)
    line = next((l for l in result.stdout.splitlines() if l.startswith("RESULT ")), None)
    assert line, f"the scenario did not finish:\n{result.stdout[-3000:]}\n{result.stderr[-3000:]}"
    return json.loads(line[len("RESULT "):])


def test_the_bridge_speaks_duckietown_types_with_rosidl_type_hashes(seen):
    assert seen["matched"]
    for topic, endpoint in seen["hashes"].items():
        assert endpoint["type"] == endpoint["expected_type"], topic
        assert endpoint["hash"] == endpoint["expected_hash"], topic  # rosbags' REP-2011 hash of the .msg


def test_driving_reaches_joy_mapper_as_twist2d_stamped(seen):
    assert seen["drive_held"] == []
    assert seen["car_cmd_last"] == [0.3, 0.5]
    assert seen["robot_distance"] > 0.2  # the robot moved (about 0.3 m/s for 1 s)


def test_wheels_cmd_profile_drives_the_wheels_driver(seen):
    left, right = seen["wheels_cmd_last"]
    assert left == right == pytest.approx(0.3 / 0.0318 / 27, abs=1e-3)  # Duckietown's kinematics
    assert seen["wheelie_car_cmds"] == 0


def test_nothing_is_published_before_driving_nor_for_5_s_after_release(seen):
    assert seen["car_cmds_before_driving"] == 0
    assert seen["release_zero_after_s"] is not None and seen["release_zero_after_s"] < 0.1
    assert 1 <= seen["final_zeros"] <= 4
    assert seen["after_release_5s"] == 0
    assert seen["deadman_zero_after_s"] is not None and seen["deadman_zero_after_s"] < 0.6
    assert seen["after_deadman_2s"] == 0
    assert seen["car_cmds_at_shutdown"] == 0  # nobody was driving: no zero to fight autonomy with


def test_the_estop_reaches_the_robots_emergency_stop_topic(seen):
    assert seen["estop_engaged"] == [True]
    assert seen["estop_after_clear"] == [True, False]


def test_encoder_ticks_come_back_as_odometry_and_measured_speed(seen):
    encoders = seen["encoders_while_driving"]
    assert encoders["axis_left_rad"] > 0 and encoders["axis_right_rad"] > encoders["axis_left_rad"]  # turning left
    measured = seen["state_measured"]
    assert measured["v"] == pytest.approx(0.3, abs=0.05) and measured["omega"] == pytest.approx(0.5, abs=0.15)
    assert seen["measured_after_release"] == {"v": 0.0, "omega": 0.0}


def test_tof_imu_and_battery_reach_telemetry_and_health(seen):
    assert seen["tof"]["range"] == pytest.approx(0.42, abs=1e-4)
    assert seen["imu"]["angular_velocity"][2] == pytest.approx(0.25)
    assert seen["imu"]["linear_acceleration"][2] == pytest.approx(9.81)
    assert seen["agent_maps_numpy"] is False  # ~13 MiB the agent does not need (ros_memory.py)
    assert seen["battery_health"] == {"percentage": 87.0}
    sensors = seen["sensor_health"]
    assert sensors["tof"]["status"] == "ok" and sensors["tof"]["topic"] == "/duckie/front_center_tof_driver_node/range"
    assert sensors["imu"]["status"] == "ok" and 0 <= sensors["imu"]["age_s"] < 2


def test_a_sensor_that_stops_is_stale_in_health(seen):
    sensors = seen["sensor_health_tof_stopped"]
    assert sensors["tof"]["status"] == "warn" and sensors["tof"]["age_s"] > 2
    assert sensors["tof"]["message"].startswith("no ToF data for ")
    assert "(/duckie/front_center_tof_driver_node/range) (stale after 2 s)" in sensors["tof"]["message"]
    assert sensors["imu"]["status"] == "ok"


def test_sensors_nobody_publishes_are_a_warning_in_health_and_diagnostics(seen):
    sensors = seen["lonely_sensor_health"]
    assert sensors["tof"] == {"status": "warn", "age_s": None, "topic": "/lonely/front_center_tof_driver_node/range",
                              "message": "no ToF data yet (/lonely/front_center_tof_driver_node/range)"}
    assert sensors["imu"]["status"] == "warn"
    assert seen["lonely_checks"]["lonely.tof"]["status"] == "warn"
    assert seen["lonely_checks"]["lonely.imu"]["message"].startswith("no IMU data yet")


def test_leds_become_an_led_pattern_and_bad_names_are_refused(seen):
    front_left, back_left, center, back_right, front_right = seen["led_pattern"]
    assert front_left == [1.0, 0.0, 0.0] and center == [0.0, 0.0, 1.0] and back_right == [0.0, 0.0, 0.0]
    assert "front_left" in seen["bad_leds_error"] and "no LED 'nose'" in seen["bad_leds_error"]
    assert "leds.front_left.r: 2 is not a number from 0 to 1" in seen["bad_led_value_error"]
    assert seen["patterns_after_bad"] == 0  # nothing applied, not even the valid centre of the same call
    off = {"r": 0.0, "g": 0.0, "b": 0.0}
    assert seen["leds_result"] == {"topic": "/duckie/led_driver_node/led_pattern", "leds": {
        "front_left": {"r": 1.0, "g": 0.0, "b": 0.0}, "back_left": off, "center": {"r": 0.0, "g": 0.0, "b": 1.0},
        "back_right": off, "front_right": off}}
    assert seen["leds_in_telemetry"] == seen["leds_result"]["leds"]


def test_a_wrong_type_subscriber_holds_the_drive_and_the_drive_page_says_why(seen):
    assert seen["wrong_type_ack"]["v"] == 0.0
    assert "geometry_msgs/msg/TwistStamped, not duckietown_msgs/msg/Twist2DStamped" in seen["wrong_type_ack"]["held"]
    assert "not duckietown_msgs/msg/Twist2DStamped" in seen["drive_page_hold_reason"]


def test_the_hold_reason_is_a_diagnostics_check_with_what_to_do(seen):
    status = seen["wrong_type_status_drive"]
    assert "--ros-cmd-type" in status["hint"]
    check = seen["diagnostics_checks_api"]["wrongbot.drive"]
    assert check["status"] == "fail" and check["value"] == "held"
    assert "subscribed as geometry_msgs/msg/TwistStamped, not duckietown_msgs/msg/Twist2DStamped" in check["message"]
    assert "To fix: give the bridge the subscriber's type or another topic (--ros-cmd-type" in check["message"]
    assert seen["diagnostics_checks_api"]["wrongbot.ros"]["status"] == "ok"  # its robot's nodes are there
    row = seen["diagnostics_drive_check"]
    assert row["status"] == "fail" and "not duckietown_msgs/msg/Twist2DStamped" in row["text"] and "To fix" in row["text"]


def test_a_graph_with_only_the_bridge_says_no_robot_nodes_found(seen):
    for key in ("lonely_ack_held", "lonely_graph_warning", "lonely_status_problem"):
        assert seen[key].startswith("no robot nodes found"), key
    checks = seen["lonely_checks"]
    assert checks["lonely.ros"]["status"] == "fail" and checks["lonely.ros"]["message"].startswith("no robot nodes found")
    assert checks["lonely.drive"]["status"] == "fail" and "To fix: start the robot's ROS 2 stack" in checks["lonely.drive"]["message"]


def test_an_unmodified_aido_agent_drives_the_ros_robot_with_nonzero_odometry(seen):
    assert seen["aido_returncode"] == 0, seen.get("aido_stderr")
    assert any("60 steps, completed" in line for line in seen["aido_episode"])
    assert seen["aido_observations"] == 60
    odometry = seen["aido_last_odometry"]
    assert odometry["axis_left_rad"] > 1 and odometry["axis_right_rad"] > 1
    assert seen["aido_robot_distance"] > 0.2
