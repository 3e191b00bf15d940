"""The ROS 2 (Jazzy) backend: an rclpy node in the robot's namespace that bridges the robot's
topics to the link. It is the only place that imports rclpy.

- Camera in: ``~/camera_node/image/compressed`` (sensor_msgs/CompressedImage), best effort,
  keep last 1; the JPEG bytes go to the link unchanged with the header stamp.
- Velocity out: ``~/car_cmd_switch_node/cmd`` as geometry_msgs/TwistStamped (or Twist), reliable;
  published on every change and at 10 Hz otherwise, zero when the agent's safety says stop.
- Graph introspection (``ros.graph``) and a generic, throttled topic echo (``ros.echo``).

Discovery stays on this host unless configured otherwise (ROS_AUTOMATIC_DISCOVERY_RANGE).
"""

from __future__ import annotations

import asyncio
import os
import statistics
import threading
import time
from dataclasses import dataclass
from typing import Any

from ..streams import StreamHub
from .base import CAMERA_STREAM, TELEMETRY_STREAM, Backend
from .ros_messages import message_class, stamp_seconds, to_map

KEEPALIVE_S = 0.1


@dataclass
class RosTopics:
    camera: str = "camera_node/image/compressed"
    cmd: str = "car_cmd_switch_node/cmd"
    cmd_type: str = "twist_stamped"  # or "twist"


class RosBackend(Backend):
    kind = "ros"

    def __init__(self, robot: str, topics: RosTopics | None = None):
        super().__init__(robot)
        os.environ.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
        if os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] == "LOCALHOST":
            os.environ.setdefault("ROS_STATIC_PEERS", "127.0.0.1")  # works without multicast on lo
        import rclpy  # noqa: F401  (fail early, with a clear message from the CLI)

        self.topics = topics or RosTopics()
        if self.topics.cmd_type not in ("twist_stamped", "twist"):
            raise ValueError("cmd_type must be twist_stamped or twist")
        self._last_cmd = (None, 0.0)
        self._commanded = (0.0, 0.0)
        self._lock = threading.Lock()

    def describe(self) -> dict[str, Any]:
        ns = f"/{self.robot}"
        return {
            "name": self.robot, "type": "duckiebot", "backend": self.kind,
            "capabilities": ["drive", "estop", "camera", "ros_graph", "ros_echo"],
            "cameras": [{"id": "front", "stream": CAMERA_STREAM, "format": "jpeg",
                         "topic": f"{ns}/{self.topics.camera}"}],
            "sensors": [], "streams": {CAMERA_STREAM: "jpeg", TELEMETRY_STREAM: "map"},
            "topics": [f"{ns}/{self.topics.camera}", f"{ns}/{self.topics.cmd}"],
        }

    async def start(self, hub: StreamHub) -> None:
        import rclpy
        from rclpy.executors import SingleThreadedExecutor
        from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy
        from geometry_msgs.msg import Twist, TwistStamped
        from sensor_msgs.msg import CompressedImage

        self._hub, self._loop = hub, asyncio.get_running_loop()
        hub.declare(CAMERA_STREAM, "jpeg")
        hub.declare(TELEMETRY_STREAM, "map")
        self._context = rclpy.Context()
        rclpy.init(context=self._context)
        self.node = rclpy.create_node("robot_agent_bridge", namespace=self.robot, context=self._context)
        camera_qos = QoSProfile(depth=1, history=HistoryPolicy.KEEP_LAST, reliability=ReliabilityPolicy.BEST_EFFORT)
        cmd_qos = QoSProfile(depth=10, history=HistoryPolicy.KEEP_LAST, reliability=ReliabilityPolicy.RELIABLE)
        self._cmd_type = TwistStamped if self.topics.cmd_type == "twist_stamped" else Twist
        self._cmd_pub = self.node.create_publisher(self._cmd_type, self.topics.cmd, cmd_qos)
        self.node.create_subscription(CompressedImage, self.topics.camera, self._on_camera, camera_qos)
        self._executor = SingleThreadedExecutor(context=self._context)
        self._executor.add_node(self.node)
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
        self.apply_velocity(0.0, 0.0, force=True)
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

    async def _telemetry(self) -> None:
        while True:
            v, w = self._commanded
            self._hub.publish(TELEMETRY_STREAM, {"commanded": {"v": v, "omega": w}}, time.time(), "map")
            await asyncio.sleep(0.1)

    # -- out ----------------------------------------------------------------------------------
    def apply_velocity(self, v: float, omega: float, force: bool = False) -> None:
        now = time.monotonic()
        with self._lock:
            last, at = self._last_cmd
            if not force and last == (v, omega) and now - at < KEEPALIVE_S:
                return
            self._last_cmd = ((v, omega), now)
            self._commanded = (v, omega)
        msg = self._cmd_type()
        twist = msg.twist if self.topics.cmd_type == "twist_stamped" else msg
        if self.topics.cmd_type == "twist_stamped":
            msg.header.stamp = self.node.get_clock().now().to_msg()
        twist.linear.x, twist.angular.z = float(v), float(omega)
        try:
            self._cmd_pub.publish(msg)
        except Exception:  # shutting down
            pass

    def measured(self) -> dict[str, Any]:
        v, w = self._commanded
        return {"v": None, "omega": None, "commanded": {"v": v, "omega": w}, "pose": None}

    # -- introspection ------------------------------------------------------------------------
    def calls(self):
        return {"ros.graph": self._graph, "ros.echo": self._echo}

    def _graph(self, params: dict) -> dict:
        node = self.node
        topics = []
        for name, types in node.get_topic_names_and_types():
            topics.append({"name": name, "types": types, "publishers": node.count_publishers(name),
                           "subscribers": node.count_subscribers(name)})
        nodes = [f"{ns.rstrip('/')}/{n}" for n, ns in node.get_node_names_and_namespaces()]
        return {"nodes": sorted(nodes), "topics": sorted(topics, key=lambda t: t["name"])}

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


def _stamp_seconds(message: dict) -> float | None:
    stamp = (message.get("header") or {}).get("stamp") if isinstance(message, dict) else None
    if not isinstance(stamp, dict) or not stamp.get("sec"):
        return None
    return stamp["sec"] + stamp.get("nanosec", 0) / 1e9
