"""The sim backend: a SimRobot on a Duckietown map, stepped in real time, with its camera
(30 fps JPEG), telemetry (20 Hz) and controls (room illumination, camera pause, pose reset)."""

from __future__ import annotations

import asyncio
import math
import time
from typing import Any

from ...streams import StreamHub
from ..base import CAMERA_STREAM, TELEMETRY_STREAM, Backend
from .camera import Camera
from .robot import MAX_WHEEL_SPEED, SimRobot
from .world import DuckietownMap, load_map

PHYSICS_DT = 0.01
TELEMETRY_HZ = 20


class SimBackend(Backend):
    kind = "sim"

    def __init__(self, robot: str, world: DuckietownMap | None = None, seed: int = 0, fps: float = 30):
        super().__init__(robot)
        self.world = world or load_map("loop")
        self.sim = SimRobot(self.world, seed=seed)
        self.camera = Camera(self.world, seed=seed)
        self.fps = fps
        self.illumination = 1.0
        self.camera_paused = False
        self._tasks: list[asyncio.Task] = []
        self._hub: StreamHub | None = None

    def describe(self) -> dict[str, Any]:
        return {
            "name": self.robot, "type": "duckiebot", "backend": self.kind,
            "capabilities": ["drive", "estop", "camera", "pose", "illumination", "leds"],
            "cameras": [{"id": "front", "stream": CAMERA_STREAM, "width": self.camera.width,
                         "height": self.camera.height, "fps": self.fps, "format": "jpeg"}],
            "sensors": ["tof", "imu", "wheel_encoders", "battery"],
            "streams": {CAMERA_STREAM: "jpeg", TELEMETRY_STREAM: "map"},
            "topics": [],
            "limits": {"max_wheel_speed": MAX_WHEEL_SPEED},
            "map": self.world.describe(),
        }

    async def start(self, hub: StreamHub) -> None:
        self._hub = hub
        hub.declare(CAMERA_STREAM, "jpeg")
        hub.declare(TELEMETRY_STREAM, "map")
        self._tasks = [asyncio.create_task(self._physics()), asyncio.create_task(self._camera()),
                       asyncio.create_task(self._telemetry())]

    async def stop(self) -> None:
        self.sim.stop_now()
        for task in self._tasks:
            task.cancel()
        await asyncio.gather(*self._tasks, return_exceptions=True)

    def apply_velocity(self, v: float, omega: float) -> None:
        self.sim.set_velocity(v, omega)

    def measured(self) -> dict[str, Any]:
        s = self.sim.state
        return {"v": s.v, "omega": s.omega, "pose": {"x": s.x, "y": s.y, "yaw": s.yaw}}

    def set_leds(self, leds: dict[str, Any]) -> None:
        self.sim.state.leds = leds

    def battery(self) -> dict[str, Any]:
        return {"percentage": round(self.sim.state.battery, 2)}

    def odometry(self) -> dict[str, Any]:
        return self.sim.encoders()

    def calls(self):
        return {"sim.set_illumination": self._set_illumination, "sim.pause_camera": self._pause_camera,
                "sim.set_pose": self._set_pose}

    # -- controls -------------------------------------------------------------------------------
    def _set_illumination(self, params: dict) -> dict:
        value = params.get("value")
        if not isinstance(value, (int, float)) or isinstance(value, bool) or not 0 <= value <= 4:
            raise ValueError("value must be a number between 0 (dark) and 4 (very bright); 1 is normal")
        self.illumination = float(value)
        return {"illumination": self.illumination}

    def _pause_camera(self, params: dict) -> dict:
        paused = params.get("paused", True)
        if not isinstance(paused, bool):
            raise ValueError("paused must be true or false")
        self.camera_paused = paused
        return {"paused": paused}

    def _set_pose(self, params: dict) -> dict:
        try:
            x, y, yaw = (float(params[k]) for k in ("x", "y", "yaw"))
        except (KeyError, TypeError, ValueError):
            raise ValueError("give x, y (metres) and yaw (radians)") from None
        width, height = self.world.size_m
        if not (0 <= x <= width and 0 <= y <= height and math.isfinite(yaw)):
            raise ValueError("the pose must be inside the map")
        s = self.sim.state
        s.x, s.y, s.yaw = x, y, yaw
        s.wheel_left = s.wheel_right = s.target_left = s.target_right = 0.0
        return self.measured()["pose"]

    # -- loops ----------------------------------------------------------------------------------
    async def _physics(self) -> None:
        next_t = time.monotonic()
        while True:
            self.sim.step(PHYSICS_DT)
            next_t += PHYSICS_DT
            await asyncio.sleep(max(0.0, next_t - time.monotonic()))

    async def _camera(self) -> None:
        period = 1.0 / self.fps
        next_t = time.monotonic()
        while True:
            next_t += period
            if not self.camera_paused:
                s = self.sim.state
                stamp = time.time()
                jpeg = await asyncio.to_thread(self._render, s.x, s.y, s.yaw, self.illumination)
                self._hub.publish(CAMERA_STREAM, jpeg, stamp, "jpeg")
            await asyncio.sleep(max(0.001, next_t - time.monotonic()))

    def _render(self, x: float, y: float, yaw: float, illumination: float) -> bytes:
        return self.camera.jpeg(self.camera.render(x, y, yaw, illumination))

    async def _telemetry(self) -> None:
        while True:
            s = self.sim.state
            self._hub.publish(TELEMETRY_STREAM, {
                "pose": {"x": s.x, "y": s.y, "yaw": s.yaw},
                "velocity": {"v": s.v, "omega": s.omega},
                "wheels": {"left": s.wheel_left, "right": s.wheel_right},
                "encoders": self.sim.encoders(), "tof": self.sim.tof_range(), "imu": self.sim.imu(),
                "battery": {"percentage": round(s.battery, 2)}, "illumination": self.illumination,
                "camera_paused": self.camera_paused, "sim_time": s.t,
            }, time.time(), "map")
            await asyncio.sleep(1 / TELEMETRY_HZ)
