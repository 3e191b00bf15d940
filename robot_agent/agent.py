"""The agent: one robot's backend, its safety, its link server and (optionally) its AIDO endpoint."""

from __future__ import annotations

import asyncio
import logging
import signal
import ssl
import time
from pathlib import Path
from typing import Any

from .backends.base import Backend
from .link import server as link_server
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
        self.safety = safety or Safety()
        self.safety._on_event = self._safety_event
        self.hub = StreamHub()
        self.sessions: set = set()
        self.servers: list[asyncio.AbstractServer] = []
        self.started_at = time.time()
        self._stop = asyncio.Event()
        self._tasks: list[asyncio.Task] = []
        self._listen: list[str] = []

    # -- link callbacks -------------------------------------------------------------------------
    def describe(self) -> dict[str, Any]:
        return {**self.backend.describe(), "agent_version": _version(), "started_at": self.started_at}

    def drive(self, client: str, v: float, omega: float) -> Decision:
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

        return {"host": host_health(), "battery": self.backend.battery()}

    def state(self) -> dict[str, Any]:
        return {"safety": self.safety.snapshot(), "measured": self.backend.measured(),
                "clients": len(self.sessions)}

    def broadcast(self, event: Event) -> None:
        for session in list(self.sessions):
            session.send(event)

    def _safety_event(self, name: str, data: dict) -> None:
        log.info("safety: %s %s", name, data)
        self.broadcast(Event(name=name, at=time.time(), data=data))

    # -- life cycle -----------------------------------------------------------------------------
    async def _control(self) -> None:
        period = 1.0 / CONTROL_HZ
        while True:
            self.backend.apply_velocity(*self.safety.tick(time.monotonic()))
            await asyncio.sleep(period)

    async def start(self, listen: list[str], tls: ssl.SSLContext | None = None) -> None:
        self._listen = list(listen)
        await self.backend.start(self.hub)
        self._tasks.append(asyncio.create_task(self._control()))
        for address in listen:
            kind, _ = link_server.parse_listen(address)
            self.servers.append(await link_server.serve(self, address, tls if kind == "tcp" else None))
            log.info("robot link listening on %s", address)

    async def stop(self) -> None:
        """Stop the robot first, then everything else."""
        self.safety.stop_all()
        self.backend.apply_velocity(0.0, 0.0)
        for task in self._tasks:
            task.cancel()
        await asyncio.gather(*self._tasks, return_exceptions=True)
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
        extra_tasks = [asyncio.create_task(coro) for coro in extra]
        print(f"robot-agent {self.backend.robot} ({self.backend.kind}) ready on {', '.join(listen)}", flush=True)
        try:
            await self._stop.wait()
        finally:
            for task in extra_tasks:
                task.cancel()
            await asyncio.gather(*extra_tasks, return_exceptions=True)
            await self.stop()


def _version() -> str:
    from importlib.metadata import PackageNotFoundError, version

    try:
        return version("robot-dashboard")
    except PackageNotFoundError:
        return "unknown"
