"""The control lease: one driver per robot, and the driver is one connection (a browser tab),
not a user name: another tab of the same user, or another person on the same embed link, asks
for control like anyone else. Others see who drives and may ask; the holder, or someone with
the override, grants control to a connection that asked; an override takes over; the lease
lapses after a time without commands. A plain service: it takes its clocks, so its rules are
tested with a fake one, and the Socket.IO handlers are a thin adapter over it."""

from __future__ import annotations

import threading
import time
from dataclasses import dataclass, field
from typing import Callable

from dashboard.api import Conflict, Forbidden, NotFound


class NoSuchRobot(NotFound):
    pass


class LeaseHeld(Conflict):
    code = "lease_held"


class NotAllowed(Forbidden):
    pass


@dataclass(frozen=True)
class Request:
    user: str
    connection: str


@dataclass
class Lease:
    holder: str | None = None  # the driver's name, as others see it
    connection: str | None = None  # the driver's connection: the only one that may drive
    since: float | None = None  # wall clock, for display
    last_active: float = 0.0  # the service's clock
    requests: list[Request] = field(default_factory=list)

    def public(self, connection: str | None = None) -> dict:
        """What anyone may see; with ``connection``, also whether that connection drives."""
        info = {"holder": self.holder, "since": self.since, "requests": [r.user for r in self.requests]}
        if connection is not None:
            info["yours"] = self.holder is not None and self.connection == connection
        return info


class Leases:
    """The leases of the robots for which ``exists(robot)`` is true (no lease is ever made for
    any other name). ``timeout_s()`` is read at each use, so a settings change applies at once."""

    def __init__(self, exists: Callable[[str], bool], timeout_s: Callable[[], float],
                 clock: Callable[[], float] = time.monotonic, wall_clock: Callable[[], float] = time.time):
        self.exists, self.timeout_s, self.clock, self.wall_clock = exists, timeout_s, clock, wall_clock
        self._leases: dict[str, Lease] = {}
        self._lock = threading.Lock()

    # -- reading ----------------------------------------------------------------------------------
    def view(self, robot: str, connection: str | None = None) -> dict:
        with self._lock:
            return self._lease(robot).public(connection)

    def holds(self, robot: str, connection: str) -> bool:
        with self._lock:
            lease = self._lease(robot)
            return lease.holder is not None and lease.connection == connection

    # -- rules ------------------------------------------------------------------------------------
    def acquire(self, robot: str, user: str, connection: str) -> None:
        """Take a free lease (or refresh one's own); otherwise queue a request and raise."""
        with self._lock:
            lease = self._lease(robot)
            if lease.holder is not None and lease.connection != connection:
                if Request(user, connection) not in lease.requests:
                    lease.requests.append(Request(user, connection))
                raise LeaseHeld(f"{lease.holder} is driving {robot}; your request was sent")
            self._hand(lease, user, connection)

    def grant(self, robot: str, by_connection: str, to: str, may_override: bool) -> None:
        """Hand the lease to the connection of ``to`` that asked for it first."""
        with self._lock:
            lease = self._lease(robot)
            if lease.connection != by_connection and lease.holder is not None and not may_override:
                raise NotAllowed("only the driver or an operator can hand over control")
            asked = next((r for r in lease.requests if r.user == to), None)
            if asked is None:
                raise NotAllowed(f"{to} has not asked for control of {robot}")
            self._hand(lease, asked.user, asked.connection)

    def take_over(self, robot: str, user: str, connection: str) -> str | None:
        """Take the lease whoever holds it; returns the previous holder."""
        with self._lock:
            lease = self._lease(robot)
            previous = lease.holder
            self._hand(lease, user, connection)
            return previous

    def touch(self, robot: str, connection: str) -> bool:
        """A command from ``connection``: refresh the lease if it holds it; False if not."""
        with self._lock:
            lease = self._lease(robot)
            if lease.holder is None or lease.connection != connection:
                return False
            lease.last_active = self.clock()
            return True

    def release(self, robot: str, connection: str) -> bool:
        """True if ``connection`` held the lease (it is free now)."""
        with self._lock:
            lease = self._lease(robot)
            if lease.holder is None or lease.connection != connection:
                return False
            lease.holder = lease.connection = lease.since = None
            return True

    def dropped(self, connection: str) -> list[str]:
        """``connection`` closed: its leases are free, its requests gone; the robots it drove."""
        robots = []
        with self._lock:
            for robot, lease in self._leases.items():
                lease.requests = [r for r in lease.requests if r.connection != connection]
                if lease.holder is not None and lease.connection == connection:
                    lease.holder = lease.connection = lease.since = None
                    robots.append(robot)
        return robots

    # -- inside the lock ----------------------------------------------------------------------------
    def _lease(self, robot: str) -> Lease:
        lease = self._leases.get(robot)
        if lease is None:
            if not self.exists(robot):
                raise NoSuchRobot(f"no robot {robot!r}")
            lease = self._leases[robot] = Lease()
        if lease.holder is not None and self.clock() - lease.last_active > self.timeout_s():
            lease.holder = lease.connection = lease.since = None  # lapsed
        return lease

    def _hand(self, lease: Lease, user: str, connection: str) -> None:
        if lease.connection != connection or lease.holder is None:
            lease.since = self.wall_clock()
        lease.holder, lease.connection, lease.last_active = user, connection, self.clock()
        lease.requests = [r for r in lease.requests if r.connection != connection]
