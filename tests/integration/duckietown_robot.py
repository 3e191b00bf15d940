"""A Duckietown-like robot for the ROS tests, written from the duckietown_msgs definitions
(robot_agent/ros_types/duckietown_msgs/msg/*.msg), not from the bridge's code: every Duckietown
message it reads or writes is (de)serialised by rosbags from those definitions, and its type
hashes are rosbags' own (REP-2011). rclpy carries the bytes (raw publishers/subscriptions).

It listens where a Duckiebot's drivers listen (joy_mapper_node/car_cmd, wheels_driver_node/
wheels_cmd, wheels_driver_node/emergency_stop, led_driver_node/led_pattern), turns the commands
into wheel motion and publishes what a Duckiebot publishes: encoder ticks, camera frames, ToF,
IMU and a battery state."""

from __future__ import annotations

import math
import threading
import time
from pathlib import Path

import cv2
import numpy as np
from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy
from rosbags.typesys import Stores, get_types_from_msg, get_typestore

DEFINITIONS = Path(__file__).resolve().parents[2] / "robot_agent" / "ros_types" / "duckietown_msgs" / "msg"
TICKS_PER_REV = 135  # a DB21's encoders
RADIUS, BASELINE, MOTOR_K = 0.0318, 0.1, 27.0
COMMAND_QOS = QoSProfile(depth=10, history=HistoryPolicy.KEEP_LAST, reliability=ReliabilityPolicy.RELIABLE)


def typestore():
    store = get_typestore(Stores.ROS2_JAZZY)
    types = {}
    for path in sorted(DEFINITIONS.glob("*.msg")):
        types.update(get_types_from_msg(path.read_text(), f"duckietown_msgs/msg/{path.stem}"))
    store.register(types)
    return store


STORE = typestore()


def encode(type_name: str, **fields) -> bytes:
    cls = STORE.types[type_name]
    header = STORE.types["std_msgs/msg/Header"]
    stamp = STORE.types["builtin_interfaces/msg/Time"]
    now = time.time()
    values = {"header": header(stamp=stamp(sec=int(now), nanosec=int(now % 1 * 1e9)), frame_id=""), **fields}
    return bytes(STORE.serialize_cdr(cls(**values), type_name))


def decode(raw: bytes, type_name: str):
    return STORE.deserialize_cdr(bytes(raw), type_name)


class DuckiebotDrivers:
    """One robot's driver nodes (in one rclpy node), in namespace ``/<robot>``.

    ``drive_type``: what it subscribes to on joy_mapper_node/car_cmd; a robot of another kind
    (geometry_msgs/msg/TwistStamped) makes the bridge's commands reach nobody."""

    def __init__(self, node, robot: str, drive_type: str = "duckietown_msgs/msg/Twist2DStamped"):
        from duckietown_msgs.msg import BoolStamped, LEDPattern, Twist2DStamped, WheelEncoderStamped, WheelsCmdStamped
        from geometry_msgs.msg import TwistStamped
        from sensor_msgs.msg import BatteryState, CompressedImage, Imu, Range

        self.node, self.robot = node, robot
        self.lock = threading.Lock()
        self.car_cmds: list[tuple[float, float, float]] = []  # (receipt time, v, omega)
        self.wheels_cmds: list[tuple[float, float, float]] = []  # (receipt time, left, right)
        self.estops: list[tuple[float, bool]] = []
        self.led_patterns: list = []
        self.estop = False
        self.wheel_rates = (0.0, 0.0)  # rad/s
        self.angles = [0.0, 0.0]
        self.ticks_at_start = 4_294_967_200  # near the uint32 wrap: the bridge must take signed steps
        ns = f"/{robot}"
        if drive_type == "geometry_msgs/msg/TwistStamped":
            node.create_subscription(TwistStamped, f"{ns}/joy_mapper_node/car_cmd", lambda m: None, COMMAND_QOS)
        else:
            node.create_subscription(Twist2DStamped, f"{ns}/joy_mapper_node/car_cmd", self._on_car_cmd,
                                     COMMAND_QOS, raw=True)
        node.create_subscription(WheelsCmdStamped, f"{ns}/wheels_driver_node/wheels_cmd", self._on_wheels_cmd,
                                 COMMAND_QOS, raw=True)
        node.create_subscription(BoolStamped, f"{ns}/wheels_driver_node/emergency_stop", self._on_estop,
                                 COMMAND_QOS, raw=True)
        node.create_subscription(LEDPattern, f"{ns}/led_driver_node/led_pattern", self._on_leds, COMMAND_QOS, raw=True)
        self.encoder_pubs = [node.create_publisher(WheelEncoderStamped, f"{ns}/{side}_wheel_encoder_node/tick",
                                                   COMMAND_QOS) for side in ("left", "right")]
        best_effort = QoSProfile(depth=1, reliability=ReliabilityPolicy.BEST_EFFORT)
        self.camera_pub = node.create_publisher(CompressedImage, f"{ns}/camera_node/image/compressed", best_effort)
        self.tof_pub = node.create_publisher(Range, f"{ns}/front_center_tof_driver_node/range", best_effort)
        self.imu_pub = node.create_publisher(Imu, f"{ns}/imu_node/data", best_effort)
        self.battery_pub = node.create_publisher(BatteryState, f"{ns}/battery/state", COMMAND_QOS)
        self._classes = (CompressedImage, Range, Imu, BatteryState)
        self.jpeg = cv2.imencode(".jpg", np.tile(np.arange(160, dtype=np.uint8), (120, 1)))[1].tobytes()
        self._last_step = time.monotonic()
        self.tof_paused = False  # a ToF driver that stopped (the bridge's health must say so)
        node.create_timer(1 / 30, self._step)
        node.create_timer(1 / 15, self._camera)
        node.create_timer(1 / 10, self._sensors)

    # -- what the bridge sends ----------------------------------------------------------------
    def _on_car_cmd(self, raw: bytes) -> None:
        msg = decode(raw, "duckietown_msgs/msg/Twist2DStamped")
        with self.lock:
            self.car_cmds.append((time.time(), msg.v, msg.omega))
            # the kinematics node: body velocity -> wheel rates
            self.wheel_rates = ((msg.v - 0.5 * msg.omega * BASELINE) / RADIUS,
                                (msg.v + 0.5 * msg.omega * BASELINE) / RADIUS)

    def _on_wheels_cmd(self, raw: bytes) -> None:
        msg = decode(raw, "duckietown_msgs/msg/WheelsCmdStamped")
        with self.lock:
            self.wheels_cmds.append((time.time(), msg.vel_left, msg.vel_right))
            self.wheel_rates = (msg.vel_left * MOTOR_K, msg.vel_right * MOTOR_K)

    def _on_estop(self, raw: bytes) -> None:
        msg = decode(raw, "duckietown_msgs/msg/BoolStamped")
        with self.lock:
            self.estops.append((time.time(), bool(msg.data)))
            self.estop = bool(msg.data)

    def _on_leds(self, raw: bytes) -> None:
        msg = decode(raw, "duckietown_msgs/msg/LEDPattern")
        with self.lock:
            self.led_patterns.append([(c.r, c.g, c.b) for c in msg.rgb_vals])

    # -- what the robot publishes -------------------------------------------------------------
    def _step(self) -> None:
        now = time.monotonic()
        dt, self._last_step = now - self._last_step, now
        with self.lock:
            rates = (0.0, 0.0) if self.estop else self.wheel_rates
            for i in (0, 1):
                self.angles[i] += rates[i] * dt
            angles = list(self.angles)
        for pub, angle in zip(self.encoder_pubs, angles):
            ticks = (self.ticks_at_start + int(angle / (2 * math.pi) * TICKS_PER_REV)) % 2**32
            pub.publish(encode("duckietown_msgs/msg/WheelEncoderStamped", data=ticks,
                               resolution=TICKS_PER_REV, type=1))

    def _camera(self) -> None:
        msg = self._classes[0]()
        msg.format = "jpeg"
        msg.header.stamp = self.node.get_clock().now().to_msg()
        msg.data = self.jpeg
        self.camera_pub.publish(msg)

    def _sensors(self) -> None:
        _, Range, Imu, BatteryState = self._classes
        stamp = self.node.get_clock().now().to_msg()
        tof = Range()
        tof.header.stamp, tof.range, tof.min_range, tof.max_range = stamp, 0.42, 0.05, 1.2
        if not self.tof_paused:
            self.tof_pub.publish(tof)
        imu = Imu()
        imu.header.stamp = stamp
        imu.angular_velocity.z, imu.linear_acceleration.z = 0.25, 9.81
        self.imu_pub.publish(imu)
        battery = BatteryState()
        battery.header.stamp, battery.percentage, battery.voltage = stamp, 0.87, 11.9
        self.battery_pub.publish(battery)

    def distance(self) -> float:
        with self.lock:
            return RADIUS * (self.angles[0] + self.angles[1]) / 2
