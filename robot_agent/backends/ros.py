"""The ROS 2 (Jazzy) backend: an rclpy node in the robot's namespace that bridges the robot's
topics to the link, as a robot profile (ros_profiles.py) says. It is the only place that
imports rclpy.

- In: camera (JPEG bytes unchanged, with the header stamp), wheel encoders (odometry and
  measured speed), ToF, IMU, battery (telemetry, health).
- Out: drive commands, only while someone drives (ros_drive.DriveGate), and only when they reach
  a subscriber of the right type (otherwise drive_blocked() says why and the agent holds the
  command); the robot's own e-stop; LED patterns.
- Graph introspection (``ros.graph``), the bridge's view of its topics (``ros.status``) and a
  generic, throttled topic echo (``ros.echo``).

Discovery stays on this host unless configured otherwise (ROS_AUTOMATIC_DISCOVERY_RANGE).
"""

from __future__ import annotations

import asyncio
import importlib
import logging
import math
import os
import subprocess
import sys
import threading
import time
from typing import Any

from ..streams import StreamHub
from . import leds as led_rules
from . import ros_memory
from .base import CAMERA_STREAM, TELEMETRY_STREAM, Backend, sensor_status
from .ros_drive import DriveGate, fill
from .ros_imu import read_imu
from .ros_messages import message_class, stamp_seconds, to_map
from .ros_odometry import WheelOdometry
from .ros_profiles import DUCKIETOWN, Profile

log = logging.getLogger("robot_agent.ros")
REACH_CACHE_S = 0.25  # how long a drive-reach verdict is reused (graph queries cost ~0.1 ms)
NODE_NAME = "robot_agent_bridge"
LED_ORDER = led_rules.LED_NAMES  # LEDPattern.rgb_vals order on a Duckiebot, AIDO's names
NO_ROBOT_NODES = ("no robot nodes found: the ROS 2 graph has only the bridge in it (is the robot's "
                  "stack running, on ROS 2, with the same ROS_DOMAIN_ID? ROS 1 robots need ros1_bridge)")


class RosBackend(Backend):
    kind = "ros"

    def __init__(self, robot: str, profile: Profile | None = None):
        super().__init__(robot)
        os.environ.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
        if os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] == "LOCALHOST":
            os.environ.setdefault("ROS_STATIC_PEERS", "127.0.0.1")  # works without multicast on lo
        ros_memory.skip_code_generator()  # before anything imports rosidl_generator_py
        ros_memory.defer_imports()  # numpy and PyYAML, before rclpy's modules import them
        ros_memory.use_fastdds_profile()  # before rclpy.init reads the environment
        import rclpy  # noqa: F401  (fail early, with a clear message from the CLI)

        self.profile = profile or DUCKIETOWN
        if any(t and t.type.startswith("duckietown_msgs/") for t in self.profile.topics.values()):
            _ensure_duckietown_types()
        self._classes = {role: message_class(t.type) for role, t in self.profile.topics.items() if t}
        self._gate = DriveGate()
        self._commanded = (0.0, 0.0)
        self._lock = threading.Lock()
        self._odometry = WheelOdometry(self.profile.kinematics)
        self._sensors: dict[str, tuple[float, Any]] = {}  # role -> (receipt time, value)
        self._imu_refused = False  # an IMU message was unreadable (warned once)
        self._reach: tuple[float, str | None] = (float("-inf"), None)
        self._leds: dict | None = None
        self.node = None

    def full(self, role: str) -> str | None:
        topic = self.profile.topic(role)
        if topic is None:
            return None
        return topic.name if topic.name.startswith("/") else f"/{self.robot}/{topic.name}"

    def describe(self) -> dict[str, Any]:
        roles = {role for role, t in self.profile.topics.items() if t}
        capabilities = ["estop", "ros_graph", "ros_echo"] + [c for c, needs in (
            ("drive", "drive"), ("camera", "camera"), ("leds", "leds"), ("odometry", "encoder_left")) if needs in roles]
        cameras = [{"id": "front", "stream": CAMERA_STREAM, "format": "jpeg", "topic": self.full("camera")}] \
            if "camera" in roles else []
        sensors = [s for s, needs in (("wheel_encoders", "encoder_left"), ("tof", "tof"), ("imu", "imu"),
                                      ("battery", "battery")) if needs in roles]
        return {
            "name": self.robot, "type": "duckiebot" if self.profile.name == "duckietown" else "robot",
            "backend": self.kind, "ros_profile": self.profile.name, "capabilities": capabilities,
            "cameras": cameras, "sensors": sensors,
            "streams": {CAMERA_STREAM: "jpeg", TELEMETRY_STREAM: "map"},
            "topics": sorted(self.full(r) for r in roles),
        }

    async def start(self, hub: StreamHub) -> None:
        import rclpy
        from rclpy.executors import SingleThreadedExecutor
        from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy, qos_profile_sensor_data

        self._hub, self._loop = hub, asyncio.get_running_loop()
        hub.declare(CAMERA_STREAM, "jpeg")
        hub.declare(TELEMETRY_STREAM, "map")
        self._context = rclpy.Context()
        rclpy.init(context=self._context)
        self.node = rclpy.create_node(NODE_NAME, namespace=self.robot, context=self._context)
        # commands as a Duckiebot's nodes take them: reliable, keep last 10
        self._command_qos = QoSProfile(depth=10, history=HistoryPolicy.KEEP_LAST,
                                       reliability=ReliabilityPolicy.RELIABLE)
        camera_qos = QoSProfile(depth=1, history=HistoryPolicy.KEEP_LAST, reliability=ReliabilityPolicy.BEST_EFFORT)
        self._pubs = {}
        for role in ("drive", "estop", "leds"):
            if self.profile.topic(role):
                self._pubs[role] = self.node.create_publisher(self._classes[role], self.full(role), self._command_qos)
        callbacks = {"camera": self._on_camera, "encoder_left": lambda m: self._on_ticks("left", m),
                     "encoder_right": lambda m: self._on_ticks("right", m), "tof": self._on_tof,
                     "imu": self._on_imu, "battery": self._on_battery}
        raw = {"imu"}  # read from its bytes: rclpy's Imu object would load numpy (ros_imu.py)
        for role, callback in callbacks.items():
            if self.profile.topic(role):
                qos = camera_qos if role == "camera" else qos_profile_sensor_data  # matches any publisher
                self.node.create_subscription(self._classes[role], self.full(role), callback, qos, raw=role in raw)
        self._executor = SingleThreadedExecutor(context=self._context)
        self._executor.add_node(self.node)
        ros_memory.stop_deferring()  # rclpy, the types and the node's services are in: imports are ordinary again
        self._spin = threading.Thread(target=self._spin_forever, name="ros-spin", daemon=True)
        self._spin.start()
        self._telemetry_task = asyncio.create_task(self._telemetry())

    def _spin_forever(self) -> None:
        try:
            while self._context.ok():
                self._executor.spin_once(timeout_sec=0.1)
        except Exception:  # the context shut down under us
            pass

    async def stop(self) -> None:
        with self._lock:
            finishing = not self._gate.silent
        if finishing:  # the final zero of a drive that was still going on
            self._publish_drive(0.0, 0.0)
        self._telemetry_task.cancel()
        await asyncio.gather(self._telemetry_task, return_exceptions=True)
        time.sleep(0.05)  # let the reliable zero leave before the participant goes
        self._executor.shutdown(timeout_sec=1)
        self.node.destroy_node()
        self._context.try_shutdown()
        self._spin.join(timeout=2)

    # -- in -----------------------------------------------------------------------------------
    def _on_camera(self, msg) -> None:
        stamp = stamp_seconds(msg.header) or time.time()
        data = bytes(msg.data)  # the original JPEG bytes, unchanged
        self._loop.call_soon_threadsafe(self._hub.publish, CAMERA_STREAM, data, stamp, "jpeg")

    def _on_ticks(self, side: str, msg) -> None:
        if not self._odometry.on_ticks(side, int(msg.data), int(msg.resolution), time.monotonic()):
            log.debug("ignored an encoder message with resolution %s", msg.resolution)

    def _on_tof(self, msg) -> None:
        value = msg.range if math.isfinite(msg.range) else None
        self._sensors["tof"] = (time.monotonic(), {"range": value, "min": msg.min_range, "max": msg.max_range})

    def _on_imu(self, raw: bytes) -> None:
        try:
            self._sensors["imu"] = (time.monotonic(), read_imu(raw))
        except ValueError as exc:  # a publisher of another type or encoding: not data
            level = logging.DEBUG if self._imu_refused else logging.WARNING  # said once, not at the IMU's rate
            self._imu_refused = True
            log.log(level, "ignored a message on %s: %s", self.full("imu"), exc)

    def _on_battery(self, msg) -> None:
        # sensor_msgs/BatteryState.percentage is 0..1 (NaN when unknown)
        percentage = round(msg.percentage * 100, 1) if math.isfinite(msg.percentage) else None
        voltage = msg.voltage if math.isfinite(msg.voltage) else None
        self._sensors["battery"] = (time.monotonic(), {"percentage": percentage, "voltage": voltage})

    def _sensor(self, role: str, max_age: float = 2.0) -> Any:
        at, value = self._sensors.get(role, (float("-inf"), None))
        return value if time.monotonic() - at <= max_age else None

    async def _telemetry(self) -> None:
        while True:
            now = time.monotonic()
            v, w = self._commanded
            speed = self._odometry.speed(now)
            payload = {"commanded": {"v": v, "omega": w},
                       "velocity": {"v": speed[0], "omega": speed[1]} if speed else None,
                       "encoders": self._odometry.odometry(), "tof": self._sensor("tof"),
                       "imu": self._sensor("imu"), "battery": self._sensor("battery", 60), "leds": self.leds()}
            self._hub.publish(TELEMETRY_STREAM, payload, time.time(), "map")
            await asyncio.sleep(0.1)

    # -- out ----------------------------------------------------------------------------------
    def apply_velocity(self, v: float, omega: float) -> None:
        # the control thread and the link's loop both apply: publish under the lock, so that
        # the wire's order is the gate's order (a stale value never lands after a stop)
        with self._lock:
            self._commanded = (v, omega)
            if self._gate.should_send(v, omega, time.monotonic()):
                self._publish_drive(v, omega)

    def _publish_drive(self, v: float, omega: float) -> None:
        pub = self._pubs.get("drive")
        if pub is None or self.node is None:
            return
        msg = self._classes["drive"]()
        fill(msg, self.profile.topic("drive").type, v, omega, self.node.get_clock().now().to_msg(),
             self.profile.kinematics)
        try:
            pub.publish(msg)
        except Exception:  # shutting down
            pass

    def drive_blocked(self) -> str | None:
        now = time.monotonic()
        at, reason = self._reach
        if now - at < REACH_CACHE_S:
            return reason
        reason = self._why_unreached("drive")
        self._reach = (now, reason)
        return reason

    def _why_unreached(self, role: str) -> str | None:
        """None if the role's publisher has a matched subscriber of its type, else why not."""
        return self._unreached_reason(role)

    def _unreached(self, role: str) -> tuple[str, str] | None:
        """None if the role's publisher has a matched subscriber of its type, else (why not,
        what a person can do about it)."""
        reason = self._unreached_reason(role)
        return None if reason is None else (reason, _hint(role, reason))

    def _unreached_reason(self, role: str) -> str | None:
        from rclpy.qos import QoSCompatibility, qos_check_compatible

        if self.node is None:
            return "the ROS bridge is starting"
        pub, topic, wanted = self._pubs.get(role), self.full(role), self.profile.topic(role).type
        if pub is None:
            return f"no {role} topic in the ROS profile"
        ours = [i for i in self.node.get_publishers_info_by_topic(topic) if i.node_name == NODE_NAME]
        our_hash = str(ours[0].topic_type_hash) if ours else None
        # the graph's view of our QoS: the profile we asked for has "default" durations that
        # the compatibility check reads as different from the subscriber's "infinite"
        our_qos = ours[0].qos_profile if ours else pub.qos_profile
        subscribers = self.node.get_subscriptions_info_by_topic(topic)
        if not subscribers:
            if not self._robot_nodes():
                return NO_ROBOT_NODES
            return f"nobody subscribes to {topic} ({wanted}): commands would reach no one"
        same = [s for s in subscribers if s.topic_type == wanted]
        if not same:
            types = ", ".join(sorted({s.topic_type for s in subscribers}))
            return f"{topic} is subscribed as {types}, not {wanted}: commands would reach no one"
        hashed = [s for s in same if str(s.topic_type_hash).startswith("RIHS01_")]  # pre-Iron: none
        if our_hash and hashed and not any(str(s.topic_type_hash) == our_hash for s in hashed):
            return (f"the subscriber of {topic} has another definition of {wanted} "
                    f"(type hash {hashed[0].topic_type_hash}, ours {our_hash})")
        if not any(qos_check_compatible(our_qos, s.qos_profile)[0] != QoSCompatibility.ERROR
                   for s in same):
            return f"the subscriber of {topic} has QoS incompatible with reliable, volatile commands"
        if pub.get_subscription_count() == 0:
            return f"the subscriber of {topic} is not connected yet"
        return None

    def _robot_nodes(self) -> list[str]:
        return [f"{ns.rstrip('/')}/{n}" for n, ns in self.node.get_node_names_and_namespaces()
                if not (n == NODE_NAME and ns.rstrip("/") == f"/{self.robot}")]

    def on_estop(self, engaged: bool, reason: str = "") -> None:
        """The agent's e-stop changed: engage or clear the robot's own, which stops every
        publisher of wheel commands, not only this bridge."""
        pub = self._pubs.get("estop") if self.node is not None else None
        if pub is None:
            return
        msg = self._classes["estop"]()
        msg.header.stamp = self.node.get_clock().now().to_msg()
        msg.data = bool(engaged)
        try:
            pub.publish(msg)
        except Exception:  # shutting down
            pass

    def set_leds(self, leds: dict[str, Any]) -> None:
        """LED colours by name (AIDO's: center, front_left, ...; each {r, g, b} in 0..1)."""
        with self._lock:
            merged = {**(self._leds or {}), **led_rules.clean(leds)}
            if merged == self._leds:
                return  # LEDs keep their colour: nothing to say again
            self._leds = merged
        self.emit("leds", {"robot": self.robot, "leds": self.leds()})
        pub = self._pubs.get("leds") if self.node is not None else None
        if pub is None:
            return
        from std_msgs.msg import ColorRGBA

        msg = self._classes["leds"]()
        msg.header.stamp = self.node.get_clock().now().to_msg()
        off = {"r": 0.0, "g": 0.0, "b": 0.0}
        msg.rgb_vals = [ColorRGBA(**merged.get(name, off), a=1.0) for name in LED_ORDER]
        msg.color_list = ["" for _ in LED_ORDER]
        msg.color_mask = [1] * len(LED_ORDER)
        msg.frequency = 0.0
        msg.frequency_mask = [0] * len(LED_ORDER)
        try:
            pub.publish(msg)
        except Exception:
            pass

    def measured(self) -> dict[str, Any]:
        v, w = self._commanded
        speed = self._odometry.speed(time.monotonic())
        return {"v": speed[0] if speed else None, "omega": speed[1] if speed else None,
                "commanded": {"v": v, "omega": w}, "pose": None, "leds": self.leds()}

    def odometry(self) -> dict[str, Any] | None:
        return self._odometry.odometry()

    def leds(self) -> dict[str, Any] | None:
        """As last set through the agent; None before that (the robot's own LEDs are not read back)."""
        current = self._leds
        return led_rules.full(current) if current is not None else None

    def sensor_health(self) -> dict[str, dict[str, Any]]:
        out = {}
        now = time.monotonic()
        for role, label in (("tof", "ToF"), ("imu", "IMU")):
            if self.profile.topic(role) is None:
                continue  # not bridged by this profile: nothing to expect
            at = self._sensors.get(role, (None, None))[0]
            out[role] = {**sensor_status(label, None if at is None else now - at, self.full(role)),
                         "topic": self.full(role)}
        return out

    def battery(self) -> dict[str, Any] | None:
        value = self._sensor("battery", 60)
        return {"percentage": value["percentage"]} if value and value["percentage"] is not None else None

    # -- introspection ------------------------------------------------------------------------
    def calls(self):
        # ros.status asks the graph about every bridged topic (the diagnostics call it every few
        # seconds): off the loop that carries drive commands
        return {"ros.graph": self._graph, "ros.echo": self._echo,
                "ros.status": lambda p: asyncio.to_thread(self._status, p), "robot.set_leds": self._set_leds_call}

    def _set_leds_call(self, params: dict) -> dict:
        leds = led_rules.parse_call(params)  # raises before anything changes
        if self.profile.topic("leds") is None:
            raise ValueError("this robot's ROS profile bridges no LEDs (--ros-topic leds=TOPIC)")
        self.set_leds(leds)
        return {"leds": self.leds(), "topic": self.full("leds")}

    def _graph(self, params: dict) -> dict:
        node = self.node
        topics = []
        for name, types in node.get_topic_names_and_types():
            topics.append({"name": name, "types": types, "publishers": node.count_publishers(name),
                           "subscribers": node.count_subscribers(name)})
        nodes = [f"{ns.rstrip('/')}/{n}" for n, ns in node.get_node_names_and_namespaces()]
        result = {"nodes": sorted(nodes), "topics": sorted(topics, key=lambda t: t["name"])}
        if not self._robot_nodes():
            result["warning"] = NO_ROBOT_NODES
        return result

    def _status(self, params: dict) -> dict:
        """Each bridged topic as the bridge sees it: for outputs whether they reach a subscriber,
        for inputs whether anyone publishes them and how fresh the last message is."""
        topics = []
        for role, topic in self.profile.topics.items():
            if topic is None:
                continue
            full = self.full(role)
            entry = {"role": role, "topic": full, "type": topic.type}
            if role in self._pubs:
                entry["direction"] = "out"
                entry["subscribers"] = self.node.count_subscribers(full)
                unreached = self._unreached(role)
                entry["problem"], entry["hint"] = unreached if unreached else (None, None)
            else:
                entry["direction"] = "in"
                entry["publishers"] = [i.topic_type for i in self.node.get_publishers_info_by_topic(full)]
                entry["hint"] = None
                if not entry["publishers"]:
                    entry["problem"] = f"nobody publishes {full}"
                    entry["hint"] = (f"start the robot's node that publishes it, or bridge another topic "
                                     f"(--ros-topic {role}=TOPIC, or {role}=off)")
                elif topic.type not in entry["publishers"]:
                    entry["problem"] = f"{full} is published as {', '.join(sorted(set(entry['publishers'])))}, not {topic.type}"
                    entry["hint"] = f"bridge a topic of type {topic.type} (--ros-topic {role}=TOPIC, or {role}=off)"
                else:
                    entry["problem"] = None
            topics.append(entry)
        robot_nodes = self._robot_nodes()
        return {"profile": self.profile.name, "robot_nodes": sorted(robot_nodes), "topics": topics,
                "problem": None if robot_nodes else NO_ROBOT_NODES}

    async def _echo(self, params: dict) -> dict:
        """Subscribe to any topic for a while: messages as maps (throttled), rate and bandwidth."""
        from rclpy.qos import qos_profile_sensor_data

        topic, type_name = params.get("topic"), params.get("type")
        seconds = params.get("seconds", 1.0)
        max_samples = params.get("max_samples", 10)
        if not isinstance(topic, str) or not topic.startswith("/"):
            raise ValueError("topic must be an absolute name like /duckiebot/tof")
        if not isinstance(seconds, (int, float)) or not 0.1 <= seconds <= 10:
            raise ValueError("seconds must be between 0.1 and 10")
        if not isinstance(max_samples, int) or not 0 <= max_samples <= 100:
            raise ValueError("max_samples must be between 0 and 100")
        if type_name is None:
            known = dict(self.node.get_topic_names_and_types())
            if topic not in known:
                raise ValueError(f"no topic {topic!r} in the graph (give its type to wait for it)")
            type_name = known[topic][0]
        cls = message_class(type_name)
        stamps, sizes, samples = [], [], []
        interval = seconds / max(1, max_samples)

        def on_message(raw: bytes):
            now = time.monotonic()
            stamps.append(now)
            sizes.append(len(raw))
            if len(samples) < max_samples and (not samples or now - samples[-1][0] >= interval):
                samples.append((now, raw, time.time()))

        sub = self.node.create_subscription(cls, topic, on_message, qos_profile_sensor_data, raw=True)
        try:
            await asyncio.sleep(seconds)
        finally:
            self.node.destroy_subscription(sub)
        import statistics  # here: only ros.echo needs it (and its fractions)

        from rclpy.serialization import deserialize_message

        rate = (len(stamps) - 1) / (stamps[-1] - stamps[0]) if len(stamps) > 1 else 0.0
        span = (stamps[-1] - stamps[0]) if len(stamps) > 1 else seconds
        maps = [to_map(deserialize_message(raw, cls)) for _, raw, _ in samples]
        # messages with a header: latency from their stamp to receipt (same clock on one robot)
        latencies = [(wall - _stamp_seconds(m)) * 1000 for m, (_, _, wall) in zip(maps, samples)
                     if _stamp_seconds(m) is not None]
        return {"topic": topic, "type": type_name, "count": len(stamps), "rate_hz": rate,
                "bandwidth_bps": sum(sizes) / span if span else 0.0,
                "latency_ms": statistics.median(latencies) if latencies else None,
                "samples": maps}


def _hint(role: str, reason: str) -> str:
    """What a person can do about an output that reaches nobody (``reason`` from _unreached)."""
    option = "--ros-cmd-type or --ros-topic drive=TOPIC" if role == "drive" else f"--ros-topic {role}=TOPIC"
    if reason == NO_ROBOT_NODES:
        return "start the robot's ROS 2 stack (same ROS_DOMAIN_ID, discovery reaching it), or ros1_bridge on a ROS 1 robot"
    if reason.startswith("nobody subscribes"):
        return f"start the robot's node that listens there, or point the bridge at the topic it listens on ({option})"
    if " is subscribed as " in reason:
        return f"give the bridge the subscriber's type or another topic ({option})"
    if "another definition" in reason:
        return "build both sides from the same duckietown_msgs definitions (python -m robot_agent.ros_types.build)"
    if "QoS" in reason:
        return "make the subscriber accept reliable, volatile messages (as a Duckiebot's nodes do)"
    if "not connected yet" in reason or "starting" in reason:
        return "wait a moment: discovery is still matching them"
    return ""


def _ensure_duckietown_types() -> None:
    """duckietown_msgs has no wheel: its typesupport is built from the definitions in
    robot_agent/ros_types (make install-test and the Docker image do it ahead of time). A build
    runs as a subprocess: the agent's own process does without the code generators."""
    from ..ros_types import build

    try:
        if not all(build.is_current(package, build.RosInstall.find()) for package in build.PACKAGES):
            log.warning("duckietown_msgs: building its typesupport (once; takes a minute)")
            done = subprocess.run([sys.executable, "-m", "robot_agent.ros_types.build"], capture_output=True,
                                  text=True)
            if done.returncode != 0:
                raise build.BuildError((done.stderr or done.stdout).strip()[-500:])
            log.warning("%s", done.stdout.strip().splitlines()[-1] if done.stdout.strip() else "built")
        importlib.invalidate_caches()
        importlib.import_module("duckietown_msgs.msg")
    except (build.BuildError, OSError, ImportError) as exc:
        raise ImportError(f"the duckietown_msgs types are not installed and could not be built ({exc}); "
                          "run `python -m robot_agent.ros_types.build`, or use --ros-profile generic") from None


def _stamp_seconds(message: dict) -> float | None:
    stamp = (message.get("header") or {}).get("stamp") if isinstance(message, dict) else None
    if not isinstance(stamp, dict) or not stamp.get("sec"):
        return None
    return stamp["sec"] + stamp.get("nanosec", 0) / 1e9
