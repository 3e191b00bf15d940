"""The agent: one robot's backend, its safety, its link server and (optionally) its AIDO endpoint."""

from __future__ import annotations

import asyncio
import gc
import logging
import signal
import ssl
import threading
import time
from pathlib import Path
from typing import Any

from .backends.base import Backend
from .link import server as link_server
from robot_link import __version__
from robot_link.protocol import Call, Event, Reply
from .safety import Decision, Safety
from .streams import StreamHub

log = logging.getLogger("robot_agent")
CONTROL_HZ = 50


class Agent:
    def __init__(self, backend: Backend, token: str, safety: Safety | None = None):
        if len(token) < 16:
            raise ValueError("the link token must have at least 16 characters")
        self.backend = backend
        self.token = token
        self.gc_frozen = 0  # start-up objects frozen for the cyclic GC once ready (run_forever)
        self.safety = safety or Safety()
        self.safety._on_event = self._safety_event
        self.hub = StreamHub()
        self.sessions: set = set()
        self.servers: list[asyncio.AbstractServer] = []
        self.started_at = time.time()
        self._stop = asyncio.Event()
        self._listen: list[str] = []
        self._loop: asyncio.AbstractEventLoop | None = None
        self._control: ControlLoop | None = None

    # -- link callbacks -------------------------------------------------------------------------
    def describe(self) -> dict[str, Any]:
        return {**self.backend.describe(), "agent_version": __version__, "started_at": self.started_at}

    def drive(self, client: str, v: float, omega: float, sent: float | None = None) -> Decision:
        """``sent``: when the client sent the command (this agent's clock, UNIX s), if it says.
        A command that waited longer than the deadman (in a queue somewhere) is not applied,
        unless it is a stop."""
        age = None if sent is None else time.time() - sent
        if age is not None and age > self.safety.limits.deadman_s and (v, omega) != (0, 0):
            return Decision(0.0, 0.0, f"stale command ({age * 1000:.0f} ms old)")
        blocked = self.backend.drive_blocked() if (v, omega) != (0, 0) else None
        if blocked:  # e.g. nobody subscribes to the drive topic with its type: never "applied"
            return Decision(0.0, 0.0, blocked)
        decision = self.safety.command(client, v, omega, time.monotonic())
        if decision.held is None:
            self.backend.apply_velocity(*self.safety.tick(time.monotonic()))
        return decision

    def session_closed(self, session) -> None:
        self.hub.drop(session)
        self.sessions.discard(session)
        if self.safety.client_lost(session.id):
            self.backend.apply_velocity(0.0, 0.0)  # at once, not at the next control tick

    async def call(self, msg: Call) -> Reply:
        methods = {"describe": lambda p: self.describe(), "state": lambda p: self.state(),
                   # psutil and /sys reads take milliseconds: off the loop that carries drive commands
                   "health": lambda p: asyncio.to_thread(self.health), **self.backend.calls()}
        handler = methods.get(msg.method)
        if handler is None:
            return Reply(id=msg.id, error={"code": "unknown_method", "message": f"no method {msg.method!r}",
                                           "methods": sorted(methods)})
        try:
            result = handler(msg.params)
            if asyncio.iscoroutine(result):
                result = await result
            return Reply(id=msg.id, result=result)
        except ValueError as exc:
            return Reply(id=msg.id, error={"code": "invalid_params", "message": str(exc)})
        except Exception as exc:  # a failing method must not take the agent down
            log.exception("call %s failed", msg.method)
            return Reply(id=msg.id, error={"code": "failed", "message": f"{type(exc).__name__}: {exc}"})

    def health(self) -> dict[str, Any]:
        from robot_link.host import host_health

        return {"host": host_health(), "battery": self.backend.battery(), "sensors": self.backend.sensor_health(),
                "process": {"gc_frozen": self.gc_frozen}}

    def state(self) -> dict[str, Any]:
        return {"safety": self.safety.snapshot(), "measured": self.backend.measured(),
                "clients": sum(1 for s in self.sessions if s.authenticated)}

    def broadcast(self, event: Event) -> None:
        for session in list(self.sessions):
            if session.authenticated:  # nothing for a connection before its welcome
                session.send(event)

    def _safety_event(self, name: str, data: dict) -> None:
        log.info("safety: %s %s", name, data)
        if name == "estop":  # the robot's own e-stop follows (it stops every publisher)
            self.backend.on_estop(bool(data.get("engaged")), str(data.get("reason", "")))
        self.publish_event(name, data)

    def publish_event(self, name: str, data: dict) -> None:
        """An event to every client, from any thread: the deadman fires on the control thread,
        AIDO LED commands arrive on the endpoint's."""
        event = Event(name=name, at=time.time(), data=data)
        try:
            in_loop = asyncio.get_running_loop() is self._loop
        except RuntimeError:
            in_loop = False
        if in_loop or self._loop is None:
            self.broadcast(event)
        elif not self._loop.is_closed():
            self._loop.call_soon_threadsafe(self.broadcast, event)

    # -- life cycle -----------------------------------------------------------------------------
    async def start(self, listen: list[str], tls: ssl.SSLContext | None = None) -> None:
        self._listen = list(listen)
        self._loop = asyncio.get_running_loop()
        await self.backend.start(self.hub)
        self._control = ControlLoop(self.safety, self.backend)
        self._control.start()
        for address in listen:
            kind, _ = link_server.parse_listen(address)
            self.servers.append(await link_server.serve(self, address, tls if kind == "tcp" else None))
            log.info("robot link listening on %s", address)

    async def stop(self) -> None:
        """Stop the robot first, then everything else."""
        self.safety.stop_all()
        if self._control is not None:
            self._control.stop()
        self.backend.apply_velocity(0.0, 0.0)
        for server in self.servers:
            server.close()
        for address in self._listen:
            kind, where = link_server.parse_listen(address)
            if kind == "unix":
                Path(where).unlink(missing_ok=True)
        sessions = list(self.sessions)
        for session in sessions:
            session.close()
        # Let each session finish its own clean-up; cancelled mid-close, asyncio logs an error.
        handlers = [s.task for s in sessions if s.task is not None]
        if handlers:
            await asyncio.wait(handlers, timeout=2)
        await self.backend.stop()
        log.info("agent stopped; robot stopped")

    async def run_forever(self, listen: list[str], tls: ssl.SSLContext | None = None, extra=()) -> None:
        loop = asyncio.get_running_loop()
        for sig in (signal.SIGINT, signal.SIGTERM):
            loop.add_signal_handler(sig, self._stop.set)
        await self.start(listen, tls)
        self.gc_frozen = freeze_start_up_objects()  # kept: counting them again walks them all
        log.debug("%d start-up objects frozen for the cyclic GC", self.gc_frozen)
        extra_tasks = [asyncio.create_task(coro) for coro in extra]
        print(f"robot-agent {self.backend.robot} ({self.backend.kind}) ready on {', '.join(listen)}", flush=True)
        try:
            await self._stop.wait()
        finally:
            for task in extra_tasks:
                task.cancel()
            await asyncio.gather(*extra_tasks, return_exceptions=True)
            await self.stop()


def freeze_start_up_objects() -> int:
    """Once the agent is ready: its start-up objects (modules, rclpy's message types, the map)
    are moved out of the cyclic garbage collector's sight, after collecting start-up garbage.
    A full collection then walks only what was made since: one over the ROS agent's ~96k start-up
    objects took 15 ms, a wait for the drive command in flight (bench/teleop_latency.py). The
    dashboard's worker does the same (dashboard/server.py). How many objects are frozen."""
    gc.collect()
    gc.freeze()
    return gc.get_freeze_count()


class ControlLoop:
    """The safety's output to the backend, CONTROL_HZ times a second, on a thread of its own:
    the deadman and the e-stop act on time whatever the link's event loop is busy with."""

    def __init__(self, safety: Safety, backend: Backend):
        self.safety, self.backend = safety, backend
        self._stopped = threading.Event()
        self._thread = threading.Thread(target=self._run, name="control", daemon=True)

    def start(self) -> None:
        self._thread.start()

    def stop(self) -> None:
        self._stopped.set()
        self._thread.join(timeout=2)

    def _run(self) -> None:
        period = 1.0 / CONTROL_HZ
        next_at = time.monotonic()
        while not self._stopped.is_set():
            try:
                self.backend.apply_velocity(*self.safety.tick(time.monotonic()))
            except Exception:  # a failing backend call must not end the deadman
                log.exception("applying the velocity failed")
            next_at = max(next_at + period, time.monotonic())
            self._stopped.wait(next_at - time.monotonic())
