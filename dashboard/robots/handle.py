"""``Robot``: what a package may use of a linked robot (``package.robots.get(name)``).

Threading rule: stream callbacks (``subscribe(stream, callback)``) run on the link's stream
thread, never on the reader thread that delivers drive acknowledgements, replies and events;
so a slow callback delays the next value of that robot's streams, never a drive. A callback
that is still busy when newer values arrive gets only the newest one next (no backlog). Every
other method may be called from any thread (request handlers, Socket.IO events, your threads);
``call``, ``wait_newer``, ``wait_ack`` and ``wanted`` block, the others do not.
"""

from __future__ import annotations

from typing import Any, Callable, Protocol, runtime_checkable

from robot_link.protocol import Data, DriveAck, Event


@runtime_checkable
class Robot(Protocol):
    name: str  # the robot's name (from its description; the address until it has answered)
    address: str  # unix:PATH or tcp:HOST:PORT
    attached: bool  # linked while running by a package that started its agent (dashboard.api.attach_robot)
    online: bool
    description: dict[str, Any]  # name, type, backend, capabilities, cameras, streams, ...
    latest: dict[str, Data]  # stream -> its newest value (read only)

    def subscribe(self, stream: str, callback: Callable[[Data], None] | None = None, every: bool = False) -> None:
        """Keep ``stream`` coming; with ``callback``, call it (on the stream thread) with its
        newest value, or with ``every`` value in order (poses that make a trajectory)."""

    def unsubscribe(self, stream: str, callback: Callable[[Data], None] | None = None) -> None:
        """End one ``subscribe``: the one with ``callback``, or without it the plain one. The
        stream keeps coming while a callback, a plain subscriber or a ``wanted`` reader needs it."""

    def wanted(self, stream: str, wait_s: float = 0.5) -> Data | None:
        """The newest value of a stream that flows only while someone reads it (telemetry)."""

    def wait_newer(self, stream: str, after_seq: int, timeout: float) -> Data | None: ...

    def call(self, method: str, params: dict | None = None, timeout: float = 5.0) -> Any:
        """An RPC on the agent; raises ``LinkError`` on failure or timeout."""

    def drive(self, v: float, omega: float) -> int:
        """Send a velocity command; returns its sequence number (see ``wait_ack``)."""

    def wait_ack(self, seq: int, timeout: float) -> DriveAck | None: ...

    def estop(self, reason: str = "") -> None: ...

    def clear_estop(self) -> None: ...

    def on_event(self, callback: Callable[[Event], None]) -> None:
        """``callback(event)`` on the reader thread: keep it short and never block."""

    def latency_ms(self, window: int = 5) -> float | None: ...

    def clock_offset(self) -> float:
        """Agent clock minus dashboard clock, seconds."""

    def rate(self, stream: str, window: float = 2.0) -> tuple[float, float] | None: ...

    def age(self, stream: str) -> float | None: ...

    def status(self, with_pose: bool = True) -> dict[str, Any]: ...
