"""The simulated Duckiebot: maps, kinematics, determinism, sensors, camera."""

import numpy as np
import pytest

from robot_agent.backends.sim.camera import Camera
from robot_agent.backends.db21 import MAX_WHEEL_SPEED, velocity_for_pwm
from robot_agent.backends.sim.robot import MAX_WHEEL_ACCEL, SimRobot
from robot_agent.backends.sim.world import MapError, load_map, parse_map

OPPOSITE = {"N": "S", "S": "N", "E": "W", "W": "E"}
STEP = {"N": (0, -1), "S": (0, 1), "E": (1, 0), "W": (-1, 0)}  # (col, row) offsets


@pytest.mark.parametrize("name", ["loop", "intersections"])
def test_bundled_maps_are_closed_road_networks(name):
    m = load_map(name)
    drivable = [(r, c) for r, row in enumerate(m.tiles) for c, t in enumerate(row) if t.drivable]
    assert drivable
    for r, c in drivable:
        for edge in m.tiles[r][c].edges:
            dc, dr = STEP[edge]
            other = m.tiles[r + dr][c + dc]
            assert other.drivable and OPPOSITE[edge] in other.edges, (name, r, c, edge)
    assert any(len(t.edges) >= 3 for row in m.tiles for t in row) == (name == "intersections")
    x, y, _ = m.start
    assert m.drivable_at(x, y)


@pytest.mark.parametrize("data,problem", [
    ({}, "tiles"), ({"tiles": [["straight/E"], ["straight/E", "floor"]]}, "row 1"),
    ({"tiles": [["spaceship/E"]]}, "unknown kind"), ({"tiles": [["straight/Q"]]}, "orientation"),
    ({"tiles": [[3]]}, "must be a string"), ({"tiles": [["floor"]], "tile_size": -1}, "tile_size"),
])
def test_bad_maps_are_clear_errors(data, problem):
    with pytest.raises(MapError, match=problem):
        parse_map(data)


def run(robot, v, omega, seconds, dt=0.01):
    robot.set_velocity(v, omega)
    for _ in range(int(round(seconds / dt))):
        robot.step(dt)


def test_straight_line():
    robot = SimRobot(load_map("loop"), noise=0)
    x0, y0, yaw0 = robot.state.x, robot.state.y, robot.state.yaw
    run(robot, 0.3, 0, 2.0)
    ramp = 0.3 / MAX_WHEEL_ACCEL  # time to reach speed
    expected = 0.3 * (2.0 - ramp) + 0.5 * MAX_WHEEL_ACCEL * ramp**2
    assert robot.state.x - x0 == pytest.approx(expected, abs=0.005)
    assert robot.state.y == pytest.approx(y0, abs=1e-9) and robot.state.yaw == pytest.approx(yaw0)
    assert robot.state.v == pytest.approx(0.3)


def test_turn_in_place():
    robot = SimRobot(load_map("loop"), noise=0)
    x0, y0 = robot.state.x, robot.state.y
    run(robot, 0, 2.0, 1.0)
    wheel = 2.0 * 0.1 / 2  # wheel speed for omega 2 rad/s
    ramp = wheel / MAX_WHEEL_ACCEL
    expected = 2.0 * (1.0 - ramp) + 0.5 * (MAX_WHEEL_ACCEL * 2 / 0.1) * ramp**2
    assert robot.state.yaw == pytest.approx(expected, abs=0.01)
    assert (robot.state.x, robot.state.y) == pytest.approx((x0, y0), abs=1e-9)


def test_speed_limit_and_acceleration_limit():
    robot = SimRobot(load_map("loop"), noise=0)
    robot.set_velocity(5.0, 0)  # more than a Duckiebot can do
    previous = 0.0
    for _ in range(100):
        robot.step(0.01)
        assert robot.state.wheel_left - previous <= MAX_WHEEL_ACCEL * 0.01 + 1e-9
        previous = robot.state.wheel_left
    assert robot.state.v == pytest.approx(MAX_WHEEL_SPEED)
    assert velocity_for_pwm(1, 1) == (MAX_WHEEL_SPEED, 0)
    assert velocity_for_pwm(-0.5, 0.5)[1] == pytest.approx(MAX_WHEEL_SPEED / 0.1)


def trajectory(seed):
    robot = SimRobot(load_map("loop"), seed=seed)
    for v, w in [(0.3, 0), (0.2, 1.5), (0.4, -0.5)]:
        run(robot, v, w, 0.7)
    return robot.state.x, robot.state.y, robot.state.yaw


def test_deterministic_with_a_seed():
    assert trajectory(7) == trajectory(7)
    assert trajectory(7) != trajectory(8)  # the noise is real, and seeded


def test_sensors():
    m = load_map("loop")
    robot = SimRobot(m, noise=0)
    assert 0 < robot.tof_range() <= 1.2
    run(robot, 0.3, 0, 1.0)
    enc = robot.encoders()
    assert enc["left_ticks"] > 0 and enc["axis_left_rad"] == pytest.approx(enc["axis_right_rad"])
    assert robot.imu()["linear_acceleration"][2] == pytest.approx(9.81, abs=0.1)
    assert robot.state.battery < 100


def test_camera_image_follows_pose_and_illumination():
    m = load_map("loop")
    cam = Camera(m)
    x, y, yaw = m.start
    a = cam.render(x, y, yaw).astype(np.int16)
    b = cam.render(x + 0.2, y, yaw + 0.6).astype(np.int16)
    assert a.shape == (480, 640, 3)
    assert np.abs(a - b).mean() > 10  # another place, another picture
    dark = cam.render(x, y, yaw, illumination=0.3)
    bright = cam.render(x, y, yaw, illumination=1.6)
    assert dark.mean() < 0.5 * a.mean() < bright.mean()
    jpeg = cam.jpeg(cam.render(x, y, yaw))
    assert jpeg[:2] == b"\xff\xd8" and 5_000 < len(jpeg) < 80_000
    # the lane markings are there: yellow pixels in the lower half
    img = cam.render(x, y, yaw)
    lower = img[240:]
    yellow = (lower[:, :, 2] > 150) & (lower[:, :, 1] > 130) & (lower[:, :, 0] < 110)
    assert yellow.mean() > 0.005
