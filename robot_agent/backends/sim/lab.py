"""A simulated lab: one Duckietown map holding several robots, one clock stepping them all, the
room's lights, an overhead localization system (ground truth plus noise) and the contacts
between robots. Each robot's SimBackend is a view onto one robot of the lab."""

from __future__ import annotations

import asyncio
import logging
import math
import time
from dataclasses import dataclass
from typing import Callable

import numpy as np

from .robot import BODY_BACK, BODY_LENGTH, BODY_WIDTH, ROBOT_RADIUS, SimRobot, bodies_overlap
from .world import DuckietownMap

log = logging.getLogger("robot_agent.sim")
PHYSICS_DT = 0.01
MAX_CATCH_UP_S = 0.1
MAX_LIGHTS = 4.0
CONTACT_HOLD_S = 0.2  # a contact ends after this long without touching (no flicker of events)
# Two bodies can touch only when their origins are closer than this (twice the farthest corner).
_REACH = 2 * math.hypot(max(BODY_BACK, BODY_LENGTH - BODY_BACK), BODY_WIDTH / 2)

EventSink = Callable[[str, dict], None]


@dataclass
class Lights:
    level: float = 1.0  # relative illumination: 0 dark, 1 normal room light, up to MAX_LIGHTS
    changed_at: float = 0.0  # UNIX time of the last change (0: never changed)


class SimLab:
    def __init__(self, world: DuckietownMap, names: list[str], seed: int = 0,
                 pose_noise_xy: float = 0.0, pose_noise_yaw: float = 0.0):
        if not names or len(set(names)) != len(names):
            raise ValueError("a lab needs one or more robots with distinct names")
        if not (math.isfinite(pose_noise_xy) and math.isfinite(pose_noise_yaw)
                and 0 <= pose_noise_xy <= 1 and 0 <= pose_noise_yaw <= 1):
            raise ValueError("the localization noise must be between 0 and 1 (metres, radians)")
        self.world = world
        self.names = list(names)
        self.starts = dict(zip(self.names, world.start_poses(len(self.names))))
        self.robots = {name: SimRobot(world, seed=seed + k, pose=self.starts[name]) for k, name in enumerate(self.names)}
        self.lights = Lights()
        self.pose_noise = (float(pose_noise_xy), float(pose_noise_yaw))
        # the localization's noise has its own generators: watching does not change a run
        self._pose_rng = {name: np.random.default_rng([seed, k, 1]) for k, name in enumerate(self.names)}
        self.t = 0.0  # simulated seconds
        self.stepped_at = time.time()  # UNIX time of the last step: when the poses were true
        self.contacts: dict[frozenset, float] = {}  # pair of names -> sim time last touching
        self._sinks: dict[str, list[EventSink]] = {name: [] for name in self.names}
        self._users = 0
        self._task: asyncio.Task | None = None

    # -- life cycle: the clock runs while any robot's backend is started -------------------------
    def add_sink(self, robot: str, sink: EventSink) -> None:
        """Where ``robot``'s events go (its collisions, the lights)."""
        self._sinks[robot].append(sink)

    def attach(self, robot: str, sink: EventSink | None = None) -> None:
        if sink is not None:
            self.add_sink(robot, sink)
        self._users += 1
        if self._task is None:
            self._task = asyncio.get_running_loop().create_task(self._run())

    async def detach(self, robot: str, sink: EventSink | None = None) -> None:
        if sink in self._sinks[robot]:
            self._sinks[robot].remove(sink)
        self._users -= 1
        self.robots[robot].stop_now()
        if self._users <= 0 and self._task is not None:
            self._task.cancel()
            await asyncio.gather(self._task, return_exceptions=True)
            self._task = None

    async def _run(self) -> None:
        next_t = time.monotonic()
        while True:
            self.step(PHYSICS_DT)
            # real time, catching up at most MAX_CATCH_UP_S after a stall (then the clock slips)
            next_t = max(next_t + PHYSICS_DT, time.monotonic() - MAX_CATCH_UP_S)
            await asyncio.sleep(max(0.0, next_t - time.monotonic()))

    # -- physics --------------------------------------------------------------------------------
    def step(self, dt: float) -> None:
        """Advance every robot by ``dt``. A robot's move that would make it overlap another robot
        is undone (it pushes against it, wheels slipping) and the two are in contact."""
        touching: set[frozenset] = set()
        for name, robot in self.robots.items():
            s = robot.state
            before = (s.x, s.y, s.yaw)
            near = [o for o, other in self.robots.items() if o != name
                    and math.hypot(other.state.x - s.x, other.state.y - s.y) < _REACH + 0.05]
            overlapping = {o for o in near if bodies_overlap(robot.footprint(), self.robots[o].footprint())}
            robot.step(dt)
            hits = {o for o in near if bodies_overlap(robot.footprint(), self.robots[o].footprint())}
            if hits - overlapping:  # a new overlap: this move is blocked
                s.x, s.y, s.yaw = before
            touching |= {frozenset((name, o)) for o in hits}
        self.t += dt
        self.stepped_at = time.time()
        for pair in touching:
            if pair not in self.contacts:
                self._contact(pair, True)
            self.contacts[pair] = self.t
        for pair, last in list(self.contacts.items()):
            if self.t - last > CONTACT_HOLD_S:
                del self.contacts[pair]
                self._contact(pair, False)

    def _contact(self, pair: frozenset, contact: bool) -> None:
        a, b = sorted(pair)
        for robot, other in ((a, b), (b, a)):
            self._emit(robot, "collision", {"robot": robot, "other": other, "contact": contact,
                                            "pose": self.pose(robot), "other_pose": self.pose(other),
                                            "sim_time": self.t})

    def collisions(self, robot: str) -> list[str]:
        """The robots ``robot`` is in contact with now."""
        return sorted(next(iter(pair - {robot})) for pair in self.contacts if robot in pair)

    # -- poses ----------------------------------------------------------------------------------
    def pose(self, robot: str) -> dict:
        s = self.robots[robot].state
        return {"x": s.x, "y": s.y, "yaw": s.yaw}

    def others(self, robot: str) -> list[tuple[float, float, float]]:
        return [(r.state.x, r.state.y, r.state.yaw) for n, r in self.robots.items() if n != robot]

    def localize(self, robot: str) -> dict:
        """What an overhead localization system reports: the true pose plus Gaussian noise, in
        the map frame, with the time at which the robot was there."""
        s = self.robots[robot].state
        sxy, syaw = self.pose_noise
        nx, ny, nyaw = self._pose_rng[robot].standard_normal(3) if (sxy or syaw) else (0.0, 0.0, 0.0)
        yaw = s.yaw + syaw * nyaw
        return {"frame": "map", "x": s.x + sxy * nx, "y": s.y + sxy * ny, "yaw": math.atan2(math.sin(yaw), math.cos(yaw)),
                "t": self.stepped_at, "noise": {"xy": sxy, "yaw": syaw}, "source": "sim"}

    def place(self, poses: dict) -> dict:
        """Put robots down at poses ({name: {x, y, yaw}}), standing still, all at once: the poses
        are checked together (inside the map, no two bodies overlapping), and on any error none
        moves."""
        if not isinstance(poses, dict) or not poses:
            raise ValueError("poses must be a map of robot name to {x, y, yaw}")
        target = {}
        for name, pose in poses.items():
            if name not in self.robots:
                raise ValueError(f"poses: no robot {name!r} in this lab (robots: {', '.join(self.names)})")
            target[name] = _pose_from(pose, f"poses.{name}")
        width, height = self.world.size_m
        for name, (x, y, _) in target.items():
            if not (ROBOT_RADIUS <= x <= width - ROBOT_RADIUS and ROBOT_RADIUS <= y <= height - ROBOT_RADIUS):
                raise ValueError(f"poses.{name}: ({x:.3f}, {y:.3f}) is outside the map "
                                 f"(0..{width:.3f} x 0..{height:.3f} m, {ROBOT_RADIUS} m from the edge)")
        final = {n: target.get(n, (r.state.x, r.state.y, r.state.yaw)) for n, r in self.robots.items()}
        bodies = {n: self.robots[n].footprint(*p) for n, p in final.items()}
        for k, a in enumerate(self.names):
            for b in self.names[k + 1:]:
                if (a in target or b in target) and bodies_overlap(bodies[a], bodies[b]):
                    raise ValueError(f"poses: {a} and {b} would overlap")
        for name, pose in target.items():
            self.robots[name].place(*pose)
        return {name: self.pose(name) for name in target}

    def reset(self, robots: list[str] | None = None) -> dict:
        """Robots (default all) back to their start poses, standing still."""
        names = self.names if robots is None else robots
        return self.place({n: dict(zip(("x", "y", "yaw"), self.starts.get(n, (math.nan,) * 3))) for n in names})

    def describe(self) -> dict:
        return {"map": self.world.name, "t": self.t, "at": self.stepped_at, "lights": self.lights_state(),
                "robots": {n: {"pose": self.pose(n), "start": dict(zip(("x", "y", "yaw"), self.starts[n])),
                               "collisions": self.collisions(n)} for n in self.names}}

    # -- lights ---------------------------------------------------------------------------------
    def set_lights(self, level) -> dict:
        if not isinstance(level, (int, float)) or isinstance(level, bool) or not 0 <= level <= MAX_LIGHTS:
            raise ValueError(f"level must be a number between 0 (dark) and {MAX_LIGHTS:g} (very bright); 1 is normal")
        previous = self.lights.level
        if float(level) != previous:
            self.lights = Lights(float(level), time.time())
            for robot in self.names:
                self._emit(robot, "lights", {"level": self.lights.level, "previous": previous,
                                             "changed_at": self.lights.changed_at})
        return self.lights_state()

    def lights_state(self) -> dict:
        return {"level": self.lights.level, "changed_at": self.lights.changed_at}

    def _emit(self, robot: str, name: str, data: dict) -> None:
        for sink in self._sinks[robot]:
            try:
                sink(name, data)
            except Exception:  # a failing listener must not stop the lab's clock
                log.exception("%s: delivering the %s event failed", robot, name)


def _pose_from(pose, where: str) -> tuple[float, float, float]:
    try:
        x, y, yaw = (pose[k] for k in ("x", "y", "yaw"))
    except (KeyError, TypeError):
        raise ValueError(f"{where}: give x, y (metres) and yaw (radians)") from None
    if not all(isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v) for v in (x, y, yaw)):
        raise ValueError(f"{where}: x, y and yaw must be finite numbers")
    return float(x), float(y), float(yaw)
