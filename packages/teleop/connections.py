"""What the dashboard keeps per /teleop connection, so that a connection's drive commands reach
the robot in order and in bounds, and its stops are never overtaken.

Socket.IO runs each event on a thread of its own (threading mode), so events of one connection
may be handled out of order, and a client that does not wait for acknowledgements builds a
backlog of them. Hence:

- only a drive command newer (by its ``seq``) than every one already sent, and than the last
  stop, is sent: an older one, handled late, is dropped unsent ("superseded");
- a stop (stop, release, takeover, grant, disconnect) raises that barrier and is sent under the
  robot's lock, the one drive commands are sent under after checking the lease again, so no
  command handled after a stop, but sent before it or by a former driver, follows it;
- a connection sends at most ``commands`` drive commands per second to the robot (the rest
  are refused, ``rate_limited``), and at most ``inputs`` events of any kind: beyond that it
  floods, and it is cut off (its robot stopped, its lease dropped, it is disconnected), so its
  backlog is dropped by Socket.IO instead of being handled event by event.
"""

from __future__ import annotations

import threading
from typing import Callable

from dashboard.api import TokenBucket


class Connection:
    def __init__(self, sid: str, command_rate: float, input_rate: float, clock: Callable[[], float]):
        self.sid = sid
        self.commands = TokenBucket(command_rate, command_rate, clock)  # one second's worth at once
        self.inputs = TokenBucket(input_rate, 2 * input_rate, clock)
        self.newest: int | None = None  # the highest seq sent, or the barrier a stop set
        self.closed = False


class Connections:
    """The open /teleop connections, and the order of what is sent to each robot."""

    def __init__(self, command_rate: Callable[[], float], input_rate: Callable[[], float],
                 clock: Callable[[], float]):
        self.command_rate, self.input_rate, self.clock = command_rate, input_rate, clock
        self._by_sid: dict[str, Connection] = {}
        self._robot_locks: dict[str, threading.Lock] = {}
        self._lock = threading.Lock()

    def open(self, sid: str) -> Connection:
        with self._lock:
            conn = self._by_sid.get(sid)
            if conn is None:
                conn = self._by_sid[sid] = Connection(sid, self.command_rate(), self.input_rate(), self.clock)
            return conn

    def get(self, sid: str) -> Connection | None:
        return self._by_sid.get(sid)

    def close(self, sid: str) -> Connection | None:
        """Forget ``sid``; the connection, the first time only."""
        with self._lock:
            return self._by_sid.pop(sid, None)

    def _robot_lock(self, robot: str) -> threading.Lock:
        with self._lock:
            return self._robot_locks.setdefault(robot, threading.Lock())

    def drive(self, robot: str, conn: Connection, seq: int, still_driver: Callable[[], bool],
              send: Callable[[], int]) -> int | None:
        """``send()`` a drive command unless it is superseded, the connection closed, or it no
        longer drives (checked here, after any stop that overtook it); its link sequence number,
        or None if not sent."""
        with self._robot_lock(robot):
            if conn.closed or (conn.newest is not None and seq <= conn.newest) or not still_driver():
                return None
            conn.newest = seq
            return send()

    def stop(self, robot: str, send: Callable[[], None], conn: Connection | None = None,
             seq: int | None = None, close: bool = False) -> None:
        """``send()`` a stop; after it no drive command of ``conn`` up to ``seq`` (or up to the
        newest it sent) is sent, and with ``close`` none at all."""
        with self._robot_lock(robot):
            if conn is not None:
                known = [n for n in (conn.newest, seq) if n is not None]
                conn.newest = max(known) if known else None
                conn.closed = conn.closed or close
            send()
