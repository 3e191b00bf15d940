"""The control lease: one driver per robot. Others see who drives and may ask for control; the
holder or an operator grants it, an operator can take over, and the lease lapses after
inactivity."""

from __future__ import annotations

import threading
import time
from dataclasses import dataclass, field
from typing import Callable


@dataclass
class Lease:
    holder: str | None = None  # user name
    sid: str | None = None  # the holder's Socket.IO connection
    since: float = 0.0
    last_active: float = 0.0
    requests: list[str] = field(default_factory=list)

    def public(self) -> dict:
        return {"holder": self.holder, "since": self.since or None, "requests": list(self.requests)}


class LeaseError(Exception):
    pass


class Leases:
    def __init__(self, timeout_s: Callable[[], float]):
        self.timeout_s = timeout_s  # read at every use, so a settings change applies at once
        self._leases: dict[str, Lease] = {}
        self._lock = threading.Lock()

    def get(self, robot: str) -> Lease:
        with self._lock:
            lease = self._leases.setdefault(robot, Lease())
            self._expire(lease, time.monotonic())
            return lease

    def _expire(self, lease: Lease, now: float) -> None:
        if lease.holder and now - lease.last_active > self.timeout_s():
            lease.holder = lease.sid = None

    def acquire(self, robot: str, user: str, sid: str) -> Lease:
        """Take a free lease (or refresh one's own); otherwise queue a request and raise."""
        now = time.monotonic()
        with self._lock:
            lease = self._leases.setdefault(robot, Lease())
            self._expire(lease, now)
            if lease.holder in (None, user):
                if lease.holder is None:
                    lease.since = time.time()
                lease.holder, lease.sid, lease.last_active = user, sid, now
                if user in lease.requests:
                    lease.requests.remove(user)
                return lease
            if user not in lease.requests:
                lease.requests.append(user)
            raise LeaseError(f"{lease.holder} is driving {robot}; your request was sent")

    def grant(self, robot: str, by: str, to: str, is_operator: bool) -> Lease:
        with self._lock:
            lease = self._leases.setdefault(robot, Lease())
            self._expire(lease, time.monotonic())
            if lease.holder not in (None, by) and not is_operator:
                raise LeaseError("only the driver or an operator can hand over control")
            if to not in lease.requests and not is_operator:
                raise LeaseError(f"{to} has not asked for control")
            lease.holder, lease.sid, lease.since, lease.last_active = to, None, time.time(), time.monotonic()
            lease.requests = [u for u in lease.requests if u != to]
            return lease

    def take_over(self, robot: str, user: str, sid: str) -> tuple[Lease, str | None]:
        with self._lock:
            lease = self._leases.setdefault(robot, Lease())
            previous = lease.holder
            lease.holder, lease.sid, lease.since, lease.last_active = user, sid, time.time(), time.monotonic()
            lease.requests = [u for u in lease.requests if u != user]
            return lease, previous

    def touch(self, robot: str, user: str, sid: str) -> bool:
        """A command from ``user``: refresh the lease if they hold it. False if they do not."""
        now = time.monotonic()
        with self._lock:
            lease = self._leases.setdefault(robot, Lease())
            self._expire(lease, now)
            if lease.holder != user:
                return False
            lease.sid, lease.last_active = sid, now
            return True

    def release(self, robot: str, user: str) -> bool:
        with self._lock:
            lease = self._leases.setdefault(robot, Lease())
            if lease.holder != user:
                return False
            lease.holder = lease.sid = None
            return True

    def dropped(self, sid: str) -> list[str]:
        """The connection ``sid`` closed: release what it held; the robots it was driving."""
        robots = []
        with self._lock:
            for robot, lease in self._leases.items():
                if lease.sid == sid:
                    lease.holder = lease.sid = None
                    robots.append(robot)
        return robots
