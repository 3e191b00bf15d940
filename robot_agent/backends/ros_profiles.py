"""Robot profiles for the ROS 2 bridge: which topics, types and QoS a kind of robot uses, and
the per-topic overrides of the command line. Data only; ros.py does the wiring."""

from __future__ import annotations

import re
from dataclasses import dataclass, replace

# role -> what the bridge does with it
ROLES = {
    "camera": "in: JPEG frames for the camera stream",
    "drive": "out: velocity commands while a driver holds the lease",
    "estop": "out: the robot's own emergency stop, engaged and cleared with the agent's",
    "encoder_left": "in: left wheel ticks (odometry, measured speed)",
    "encoder_right": "in: right wheel ticks",
    "tof": "in: time-of-flight distance",
    "imu": "in: angular velocity and acceleration",
    "battery": "in: battery charge",
    "leds": "out: LED colours (AIDO agents, the robot.set_leds call)",
}

TWIST = "geometry_msgs/msg/Twist"
TWIST_STAMPED = "geometry_msgs/msg/TwistStamped"
TWIST2D_STAMPED = "duckietown_msgs/msg/Twist2DStamped"
WHEELS_CMD_STAMPED = "duckietown_msgs/msg/WheelsCmdStamped"
DRIVE_TYPES = (TWIST2D_STAMPED, WHEELS_CMD_STAMPED, TWIST_STAMPED, TWIST)
# the one type each other role accepts
ROLE_TYPES = {
    "camera": ("sensor_msgs/msg/CompressedImage",),
    "drive": DRIVE_TYPES,
    "estop": ("duckietown_msgs/msg/BoolStamped",),
    "encoder_left": ("duckietown_msgs/msg/WheelEncoderStamped",),
    "encoder_right": ("duckietown_msgs/msg/WheelEncoderStamped",),
    "tof": ("sensor_msgs/msg/Range",),
    "imu": ("sensor_msgs/msg/Imu",),
    "battery": ("sensor_msgs/msg/BatteryState",),
    "leds": ("duckietown_msgs/msg/LEDPattern",),
}
# The command line's short names for the drive types (--ros-cmd-type).
DRIVE_TYPE_NAMES = {"twist2d_stamped": TWIST2D_STAMPED, "wheels_cmd_stamped": WHEELS_CMD_STAMPED,
                    "twist_stamped": TWIST_STAMPED, "twist": TWIST}
_NAME = re.compile(r"^/?[A-Za-z_~][A-Za-z0-9_/~]*$")


@dataclass(frozen=True)
class Topic:
    name: str  # relative to the robot's namespace (or absolute, starting with /)
    type: str


@dataclass(frozen=True)
class Kinematics:
    """From (v, omega) to WheelsCmdStamped's normalised wheel commands, with the defaults of
    Duckietown's kinematics_node (gain 1, trim 0); also turns wheel angles into speed."""

    baseline: float = 0.1  # m between the wheels
    radius: float = 0.0318  # m
    k: float = 27.0  # motor constant
    limit: float = 1.0

    def wheels(self, v: float, omega: float) -> tuple[float, float]:
        left = (v - 0.5 * omega * self.baseline) / self.radius / self.k
        right = (v + 0.5 * omega * self.baseline) / self.radius / self.k
        return (max(-self.limit, min(self.limit, left)), max(-self.limit, min(self.limit, right)))

    def body(self, left_rad_s: float, right_rad_s: float) -> tuple[float, float]:
        return (self.radius * (left_rad_s + right_rad_s) / 2,
                self.radius * (right_rad_s - left_rad_s) / self.baseline)


@dataclass(frozen=True)
class Profile:
    name: str
    topics: dict[str, Topic | None]  # role -> topic; None: not bridged
    kinematics: Kinematics = Kinematics()

    def topic(self, role: str) -> Topic | None:
        return self.topics.get(role)


def _all(**topics: Topic | None) -> dict[str, Topic | None]:
    return {role: topics.get(role) for role in ROLES}


# A stock Duckiebot (DB21, dt-duckiebot-interface). Driving goes through joy_mapper_node/car_cmd,
# as the Duckietown Dashboard did, so that the car-command switch still chooses between the
# joystick and the autonomy stack. The battery has no stock ROS topic: give one to bridge it.
DUCKIETOWN = Profile("duckietown", _all(
    camera=Topic("camera_node/image/compressed", "sensor_msgs/msg/CompressedImage"),
    drive=Topic("joy_mapper_node/car_cmd", TWIST2D_STAMPED),
    estop=Topic("wheels_driver_node/emergency_stop", "duckietown_msgs/msg/BoolStamped"),
    encoder_left=Topic("left_wheel_encoder_node/tick", "duckietown_msgs/msg/WheelEncoderStamped"),
    encoder_right=Topic("right_wheel_encoder_node/tick", "duckietown_msgs/msg/WheelEncoderStamped"),
    tof=Topic("front_center_tof_driver_node/range", "sensor_msgs/msg/Range"),
    imu=Topic("imu_node/data", "sensor_msgs/msg/Imu"),
    leds=Topic("led_driver_node/led_pattern", "duckietown_msgs/msg/LEDPattern"),
))

# Any robot with standard messages only: the camera and a TwistStamped command topic.
GENERIC = Profile("generic", _all(
    camera=Topic("camera_node/image/compressed", "sensor_msgs/msg/CompressedImage"),
    drive=Topic("car_cmd_switch_node/cmd", TWIST_STAMPED),
))

PROFILES = {p.name: p for p in (DUCKIETOWN, GENERIC)}
# Stock Duckietown drive topics and their types: naming the topic is enough.
KNOWN_DRIVE_TOPICS = {"joy_mapper_node/car_cmd": TWIST2D_STAMPED, "car_cmd_switch_node/cmd": TWIST2D_STAMPED,
                      "wheels_driver_node/wheels_cmd": WHEELS_CMD_STAMPED}


def resolve(profile: str, overrides: list[str] = (), drive_type: str | None = None) -> Profile:
    """The profile with ``ROLE=TOPIC`` overrides (``ROLE=off`` drops a role) and, optionally,
    another drive type (a short name of DRIVE_TYPE_NAMES or a full type name)."""
    if profile not in PROFILES:
        raise ValueError(f"--ros-profile must be one of {', '.join(PROFILES)}, not {profile!r}")
    base = PROFILES[profile]
    topics = dict(base.topics)
    for item in overrides:
        role, sep, name = item.partition("=")
        role, name = role.strip(), name.strip()
        if not sep or role not in ROLES:
            raise ValueError(f"--ros-topic {item!r}: expected ROLE=TOPIC with ROLE one of {', '.join(ROLES)}")
        if name == "off":
            topics[role] = None
            continue
        if not _NAME.match(name) or "//" in name or name.endswith("/"):
            raise ValueError(f"--ros-topic {item!r}: {name!r} is not a ROS topic name")
        current = topics.get(role) or base.topics.get(role)
        kind = current.type if current else ROLE_TYPES[role][0]
        if role == "drive" and profile == "duckietown":
            kind = KNOWN_DRIVE_TOPICS.get(name, kind)
        topics[role] = Topic(name, kind)
    if drive_type is not None:
        full = DRIVE_TYPE_NAMES.get(drive_type, drive_type)
        if full not in DRIVE_TYPES:
            raise ValueError(f"--ros-cmd-type must be one of {', '.join(DRIVE_TYPE_NAMES)}, not {drive_type!r}")
        if topics["drive"] is None:
            raise ValueError("--ros-cmd-type needs a drive topic (--ros-topic drive=...)")
        topics["drive"] = replace(topics["drive"], type=full)
    return replace(base, topics=topics)


def table() -> str:
    """The profiles as a Markdown table (docs/robot-agent.md has it; a test compares them)."""
    rows = ["| role | duckietown | generic |", "|---|---|---|"]
    for role in ROLES:
        cells = []
        for profile in (DUCKIETOWN, GENERIC):
            t = profile.topic(role)
            cells.append(f"`{t.name}` {t.type}" if t else "off")
        rows.append(f"| {role} | {cells[0]} | {cells[1]} |")
    return "\n".join(rows)
