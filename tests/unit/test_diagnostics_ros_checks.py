"""The diagnostics checks made of a ROS robot's bridge status (its ros.status: the hold reason
of drive commands, the robot's nodes, other topics) and of the agent's sensor health. The
status shapes are the agent's own; tests/integration/test_ros_duckietown.py checks them against
a real ROS graph."""

from types import SimpleNamespace

from test_diagnostics_checks import load

checks = load("checks")
SETTINGS = SimpleNamespace(latency_warn_ms=50, latency_fail_ms=200, battery_warn_pct=20, battery_fail_pct=10,
                           temperature_warn_c=70, temperature_fail_c=80)
DASHBOARD = {"host": {"disk": {"percent": 10.0}}}
WRONG_TYPE = ("/wrongbot/joy_mapper_node/car_cmd is subscribed as geometry_msgs/msg/TwistStamped, not "
              "duckietown_msgs/msg/Twist2DStamped: commands would reach no one")


def robot(**extra):
    return {"name": "wrongbot", "status": "online", "latency_ms": 1.0, "host": {}, "battery": None, **extra}


def by_id(result):
    return {c["id"]: c for c in result}


def status(drive_problem=None, drive_hint=None, problem=None, nodes=("/wrongbot/car_cmd_switch_node",), others=()):
    topics = [{"role": "drive", "topic": "/wrongbot/joy_mapper_node/car_cmd", "type": "duckietown_msgs/msg/Twist2DStamped",
               "direction": "out", "subscribers": 1, "problem": drive_problem, "hint": drive_hint}, *others]
    return {"profile": "duckietown", "robot_nodes": list(nodes), "topics": topics, "problem": problem}


def evaluate(*robots):
    return by_id(checks.evaluate(SETTINGS, DASHBOARD, list(robots), [], []))


def test_a_held_drive_is_a_failed_check_with_its_reason_and_what_to_do():
    result = evaluate(robot(ros=status(WRONG_TYPE, "give the bridge the subscriber's type or another topic "
                                                   "(--ros-cmd-type or --ros-topic drive=TOPIC)")))
    drive = result["wrongbot.drive"]
    assert drive["status"] == "fail" and drive["value"] == "held" and drive["name"] == "wrongbot drive commands"
    assert drive["message"].startswith(WRONG_TYPE)
    assert "To fix: give the bridge the subscriber's type" in drive["message"] and "--ros-cmd-type" in drive["message"]
    assert result["wrongbot.ros"]["status"] == "ok" and "/wrongbot/car_cmd_switch_node" in result["wrongbot.ros"]["message"]


def test_drive_commands_that_reach_the_robot_say_where():
    drive = evaluate(robot(ros=status()))["wrongbot.drive"]
    assert drive["status"] == "ok" and drive["message"] == \
        "reach /wrongbot/joy_mapper_node/car_cmd (duckietown_msgs/msg/Twist2DStamped)"


def test_no_robot_nodes_fails_the_graph_check_and_holds_the_drive():
    lonely = "no robot nodes found: the ROS 2 graph has only the bridge in it (...)"
    result = evaluate(robot(ros=status(lonely, "start the robot's ROS 2 stack", problem=lonely, nodes=())))
    assert result["wrongbot.ros"]["status"] == "fail" and result["wrongbot.ros"]["message"] == lonely
    assert result["wrongbot.drive"]["status"] == "fail" and result["wrongbot.drive"]["message"].startswith(lonely)
    assert "wrongbot.ros.topics" not in result  # every topic reaches nobody: the graph check says why


def test_other_topics_that_reach_nobody_are_a_warning_naming_each():
    imu = {"role": "imu", "topic": "/wrongbot/imu_node/data", "direction": "in", "publishers": [],
           "problem": "nobody publishes /wrongbot/imu_node/data", "hint": "start the robot's node that publishes it"}
    leds = {"role": "leds", "topic": "/wrongbot/led_driver_node/led_pattern", "direction": "out", "subscribers": 0,
            "problem": "nobody subscribes to /wrongbot/led_driver_node/led_pattern", "hint": None}
    fine = {"role": "camera", "topic": "/wrongbot/camera_node/image/compressed", "problem": None}
    topics = evaluate(robot(ros=status(others=(imu, leds, fine))))["wrongbot.ros.topics"]
    assert topics["status"] == "warn" and topics["value"] == 2
    assert "imu: nobody publishes /wrongbot/imu_node/data. To fix: start" in topics["message"]
    assert "leds: nobody subscribes to /wrongbot/led_driver_node/led_pattern" in topics["message"]
    assert "camera" not in topics["message"]


def test_a_bridge_that_does_not_answer_is_unknown_with_the_error():
    result = evaluate(robot(ros={"error": "ros.status: no answer from wrongbot within 2.0 s"}))
    assert result["wrongbot.ros"]["status"] == "unknown" and "no answer" in result["wrongbot.ros"]["message"]


def test_a_sim_robot_has_no_ros_checks_and_its_sensors_are_checked():
    sensors = {"tof": {"status": "ok", "age_s": 0.01, "message": ""},
               "imu": {"status": "warn", "age_s": 4.2, "message": "no IMU data for 4.2 s (the simulator)"}}
    result = evaluate(robot(name="duckiebot", sensors=sensors))
    assert not any(".ros" in key or key.endswith(".drive") for key in result)
    assert result["duckiebot.tof"]["status"] == "ok" and result["duckiebot.tof"]["name"] == "duckiebot ToF"
    assert result["duckiebot.imu"]["status"] == "warn" and result["duckiebot.imu"]["message"].startswith("no IMU data")
