"""The sim backend: one robot of a SimLab (a lab of its own unless given one), stepped in real
time by the lab's clock, with its camera (30 fps JPEG), telemetry (20 Hz), localization (the
lab's overhead poses, 20 Hz) and controls (lights, camera pause, placement). Streams are
produced only while someone wants them."""

from __future__ import annotations

import asyncio
import time
from typing import Any

from ...streams import StreamHub
from .. import leds as led_rules
from ..base import CAMERA_STREAM, LOCALIZATION_STREAM, TELEMETRY_STREAM, Backend, sensor_status
from ..db21 import MAX_WHEEL_SPEED
from .camera import Camera
from .lab import SimLab
from .world import DuckietownMap, load_map

TELEMETRY_HZ = 20
IDLE_POLL_S = 0.05  # how soon a stream nobody wanted starts once someone does


class SimBackend(Backend):
    kind = "sim"

    def __init__(self, robot: str, world: DuckietownMap | None = None, seed: int = 0, fps: float = 30,
                 lab: SimLab | None = None, pose_hz: float = 20):
        super().__init__(robot)
        if not 10 <= pose_hz <= 100:
            raise ValueError("the pose rate must be between 10 and 100 Hz")
        self.lab = lab or SimLab(world or load_map("loop"), [robot], seed=seed)
        if robot not in self.lab.robots:
            raise ValueError(f"no robot {robot!r} in the lab")
        self.world = self.lab.world
        self.sim = self.lab.robots[robot]
        self.camera = Camera(self.world, seed=seed + self.lab.names.index(robot))
        self.fps = fps
        self.pose_hz = pose_hz
        self.camera_paused = False
        self._tasks: list[asyncio.Task] = []
        self._hub: StreamHub | None = None

    @property
    def illumination(self) -> float:
        return self.lab.lights.level

    def describe(self) -> dict[str, Any]:
        return {
            "name": self.robot, "type": "duckiebot", "backend": self.kind,
            "capabilities": ["drive", "estop", "camera", "pose", "illumination", "leds", "localization",
                             "lights", "collisions", "placement"],
            "cameras": [{"id": "front", "stream": CAMERA_STREAM, "width": self.camera.width,
                         "height": self.camera.height, "fps": self.fps, "format": "jpeg"}],
            "sensors": ["tof", "imu", "wheel_encoders", "battery"],
            "streams": {CAMERA_STREAM: "jpeg", TELEMETRY_STREAM: "map", LOCALIZATION_STREAM: "map"},
            "topics": [],
            "limits": {"max_wheel_speed": MAX_WHEEL_SPEED},
            "map": self.world.describe(),
            "lab": {"robots": self.lab.names, "index": self.lab.names.index(self.robot),
                    "localization": {"hz": self.pose_hz, "frame": "map",
                                     "noise": dict(zip(("xy", "yaw"), self.lab.pose_noise))}},
        }

    async def start(self, hub: StreamHub) -> None:
        self._hub = hub
        hub.declare(CAMERA_STREAM, "jpeg")
        hub.declare(TELEMETRY_STREAM, "map")
        hub.declare(LOCALIZATION_STREAM, "map")
        self.lab.attach(self.robot, self.emit)
        self._tasks = [asyncio.create_task(self._camera()), asyncio.create_task(self._telemetry()),
                       asyncio.create_task(self._localization())]

    async def stop(self) -> None:
        self.sim.stop_now()
        for task in self._tasks:
            task.cancel()
        await asyncio.gather(*self._tasks, return_exceptions=True)
        await self.lab.detach(self.robot, self.emit)

    def apply_velocity(self, v: float, omega: float) -> None:
        self.sim.set_velocity(v, omega)

    def measured(self) -> dict[str, Any]:
        s = self.sim.state
        return {"v": s.v, "omega": s.omega, "pose": {"x": s.x, "y": s.y, "yaw": s.yaw},
                "collisions": self.lab.collisions(self.robot), "leds": self.leds()}

    def set_leds(self, leds: dict[str, Any]) -> None:
        merged = {**self.sim.state.leds, **led_rules.clean(leds)}
        if merged != self.sim.state.leds:  # AIDO agents repeat their colours every step
            self.sim.state.leds = merged
            self.emit("leds", {"robot": self.robot, "leds": self.leds()})

    def leds(self) -> dict[str, Any]:
        return led_rules.full(self.sim.state.leds)

    def _set_leds_call(self, params: dict) -> dict:
        self.set_leds(led_rules.parse_call(params))  # raises before anything changes
        return {"leds": self.leds()}

    def sensor_health(self) -> dict[str, dict[str, Any]]:
        # the simulated sensors read the physics: their data is as old as the lab's last step
        age = time.time() - self.lab.stepped_at
        return {"tof": sensor_status("ToF", age, "the simulator"), "imu": sensor_status("IMU", age, "the simulator")}

    def battery(self) -> dict[str, Any]:
        return {"percentage": round(self.sim.state.battery, 2)}

    def odometry(self) -> dict[str, Any]:
        return self.sim.encoders()

    def calls(self):
        lab = self.lab
        return {"sim.set_illumination": lambda p: {"illumination": lab.set_lights(p.get("value"))["level"]},
                "lights.set": lambda p: lab.set_lights(p.get("level")), "lights.get": lambda p: lab.lights_state(),
                "sim.pause_camera": self._pause_camera, "sim.set_pose": lambda p: lab.place({self.robot: p})[self.robot],
                "sim.reset": lambda p: lab.reset([self.robot])[self.robot],
                "lab.robots": lambda p: lab.describe(), "lab.place": lambda p: lab.place(p.get("poses")),
                "lab.reset": lambda p: lab.reset(), "robot.set_leds": self._set_leds_call}

    # -- controls -------------------------------------------------------------------------------
    def _pause_camera(self, params: dict) -> dict:
        paused = params.get("paused", True)
        if not isinstance(paused, bool):
            raise ValueError("paused must be true or false")
        self.camera_paused = paused
        return {"paused": paused}

    # -- loops: each produces only while its stream is wanted ------------------------------------
    async def _camera(self) -> None:
        period = 1.0 / self.fps
        next_t = time.monotonic()
        while True:
            if self.camera_paused or not self._hub.wanted(CAMERA_STREAM):
                await asyncio.sleep(IDLE_POLL_S)
                next_t = time.monotonic()
                continue
            next_t = max(next_t + period, time.monotonic())  # late: the next frame now, no burst
            s = self.sim.state
            stamp = time.time()
            jpeg = await asyncio.to_thread(self._render, s.x, s.y, s.yaw, self.illumination,
                                           self.lab.others(self.robot))
            self._hub.publish(CAMERA_STREAM, jpeg, stamp, "jpeg")
            await asyncio.sleep(max(0.001, next_t - time.monotonic()))

    def _render(self, x: float, y: float, yaw: float, illumination: float, others) -> bytes:
        return self.camera.jpeg(self.camera.render(x, y, yaw, illumination, others))

    async def _telemetry(self) -> None:
        while True:
            if self._hub.wanted(TELEMETRY_STREAM):
                s = self.sim.state
                self._hub.publish(TELEMETRY_STREAM, {
                    "pose": {"x": s.x, "y": s.y, "yaw": s.yaw},
                    "velocity": {"v": s.v, "omega": s.omega},
                    "wheels": {"left": s.wheel_left, "right": s.wheel_right},
                    "encoders": self.sim.encoders(), "tof": self.sim.tof_range(), "imu": self.sim.imu(),
                    "battery": {"percentage": round(s.battery, 2)}, "illumination": self.illumination,
                    "lights": self.illumination, "collisions": self.lab.collisions(self.robot),
                    "camera_paused": self.camera_paused, "sim_time": s.t, "leds": self.leds(),
                }, time.time(), "map")
            await asyncio.sleep(1 / TELEMETRY_HZ)

    async def _localization(self) -> None:
        period = 1.0 / self.pose_hz
        next_t = time.monotonic()
        while True:
            if not self._hub.wanted(LOCALIZATION_STREAM):
                await asyncio.sleep(IDLE_POLL_S)
                next_t = time.monotonic()
                continue
            pose = self.lab.localize(self.robot)
            self._hub.publish(LOCALIZATION_STREAM, pose, pose["t"], "map")
            next_t = max(next_t + period, time.monotonic())
            await asyncio.sleep(max(0.001, next_t - time.monotonic()))
