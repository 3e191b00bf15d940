"""The simulated robot's LEDs (the robot.set_leds call as the ROS backend answers it) and the
agent's sensor health (ToF, IMU, with staleness), through a real robot-agent process and link."""

import time

import pytest
from helpers import wait_for
from servers import AgentProcess

from dashboard.robots.link import LinkError, RobotLink
from robot_agent.backends import leds as led_rules
from robot_agent.backends.base import SENSOR_STALE_S, sensor_status
from robot_agent.backends.sim.backend import SimBackend

OFF = {"r": 0.0, "g": 0.0, "b": 0.0}
RED = {"r": 1.0, "g": 0.0, "b": 0.0}


@pytest.fixture(scope="module")
def robot(tmp_path_factory):
    proc = AgentProcess(tmp_path_factory.mktemp("agent"), robot="ledbot")
    link = RobotLink(proc.address, proc.token, "test")
    events = []
    link.on_event(lambda e: events.append(e) if e.name == "leds" else None)
    link.subscribe("telemetry")
    link.start()
    assert link.wait_online(10)
    yield link, events
    link.stop()
    proc.stop()


def test_set_leds_answers_all_five_and_telemetry_state_and_an_event_show_them(robot):
    link, events = robot
    assert "leds" in link.description["capabilities"]
    result = link.call("robot.set_leds", {"leds": {"front_left": RED, "center": {"r": 0, "g": 0.5, "b": 1}}})
    assert result == {"leds": {"front_left": RED, "back_left": OFF, "center": {"r": 0.0, "g": 0.5, "b": 1.0},
                               "back_right": OFF, "front_right": OFF}}
    assert wait_for(lambda: "telemetry" in link.latest and link.latest["telemetry"].payload["leds"] == result["leds"], 5)
    assert link.call("state")["measured"]["leds"] == result["leds"]
    assert wait_for(lambda: events, 3) and events[-1].data == {"robot": "ledbot", "leds": result["leds"]}
    # a later call changes only the LEDs it names
    again = link.call("robot.set_leds", {"leds": {"back_right": {"r": 0, "g": 1, "b": 0}}})
    assert again["leds"]["front_left"] == RED and again["leds"]["back_right"] == {"r": 0.0, "g": 1.0, "b": 0.0}


@pytest.mark.parametrize("params, problem", [
    ({}, "leds must map one or more LED names"),
    ({"leds": {}}, "leds must map one or more LED names"),
    ({"leds": "red"}, "leds must map one or more LED names"),
    ({"leds": {"nose": RED}}, "no LED 'nose'"),
    ({"leds": {"front_left": RED, "nose": RED}}, "no LED 'nose'"),  # the valid one is not applied either
    ({"leds": {"front_left": {"r": 1, "g": 0}}}, "leds.front_left: give exactly r, g and b"),
    ({"leds": {"front_left": {"r": 1, "g": 0, "b": 0, "a": 1}}}, "leds.front_left: give exactly r, g and b"),
    ({"leds": {"front_left": {"r": 2, "g": 0, "b": 0}}}, "leds.front_left.r: 2 is not a number from 0 to 1"),
    ({"leds": {"front_left": {"r": -0.1, "g": 0, "b": 0}}}, "leds.front_left.r: -0.1"),
    ({"leds": {"front_left": {"r": "max", "g": 0, "b": 0}}}, "leds.front_left.r: 'max'"),
    ({"leds": {"front_left": {"r": True, "g": 0, "b": 0}}}, "leds.front_left.r: True"),
    ({"leds": {"front_left": [1, 0, 0]}}, "leds.front_left: give exactly r, g and b"),
])
def test_bad_leds_are_a_clear_error_and_nothing_changes(robot, params, problem):
    link, _ = robot
    before = link.call("state")["measured"]["leds"]
    with pytest.raises(LinkError) as err:
        link.call("robot.set_leds", params)
    assert problem in str(err.value)
    assert link.call("state")["measured"]["leds"] == before


def test_health_reports_fresh_tof_and_imu(robot):
    link, _ = robot
    sensors = link.call("health")["sensors"]
    assert set(sensors) == {"tof", "imu"}
    for sensor in sensors.values():
        assert sensor["status"] == "ok" and 0 <= sensor["age_s"] < SENSOR_STALE_S and sensor["message"] == ""


def test_sensors_of_a_stalled_simulator_are_stale():
    backend = SimBackend("stalled")  # never started: its lab's clock does not step
    backend.lab.stepped_at = time.time() - 10
    for name, sensor in backend.sensor_health().items():
        assert sensor["status"] == "warn", name
        assert f"data for 10.0 s (the simulator) (stale after {SENSOR_STALE_S:g} s)" in sensor["message"]


def test_sensor_status_without_data_and_at_the_bound():
    assert sensor_status("ToF", None, "/duck/tof") == {"status": "warn", "age_s": None,
                                                       "message": "no ToF data yet (/duck/tof)"}
    assert sensor_status("IMU", SENSOR_STALE_S - 0.01)["status"] == "ok"
    assert sensor_status("IMU", SENSOR_STALE_S + 0.01)["status"] == "warn"


def test_aido_led_commands_are_cleaned_not_refused():
    backend = SimBackend("aidobot")
    backend.set_leds({"front_left": {"r": 3, "g": -1, "b": 0.5}, "center": {"r": "x"}, "nose": RED, "back_left": 7})
    assert backend.leds()["front_left"] == {"r": 1.0, "g": 0.0, "b": 0.5}
    assert backend.leds()["center"] == OFF and "nose" not in backend.leds()
    assert list(backend.leds()) == list(led_rules.LED_NAMES)


def test_reading_the_imu_does_not_change_a_run():
    from robot_agent.backends.sim.robot import SimRobot
    from robot_agent.backends.sim.world import load_map

    def run(read_imu):
        robot = SimRobot(load_map("loop"), seed=3)
        robot.set_velocity(0.3, 0.5)
        for _ in range(100):
            robot.step(0.01)
            if read_imu:
                robot.imu()
        return robot.state.x, robot.state.y, robot.state.yaw

    assert run(True) == run(False)


def test_the_ready_agent_froze_its_start_up_objects_for_the_gc(robot):
    """Once ready, the agent moves its start-up objects out of the cyclic GC's sight (a full
    collection over them held a drive command for 15 ms): its health call says how many."""
    link, _ = robot
    frozen = link.call("health")["process"]["gc_frozen"]
    assert frozen > 5000, frozen  # the modules, the map, the world: tens of thousands of objects
