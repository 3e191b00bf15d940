"""The control lease: one driver per robot, and the driver is one connection (a browser tab),
not a user name: another tab of the same user, or another person on the same embed link, asks
for control like anyone else. Others see who drives and may ask; the holder, or someone with
the override, grants control to a connection that asked; an override takes over; the lease
lapses after a time without commands. A plain service: it takes its clocks, so its rules are
tested with a fake one, and the Socket.IO handlers are a thin adapter over it.

Where the leases live is the store's business: in this process's memory (one dashboard on
SQLite), or in the shared database (PostgreSQL: several dashboard processes behind one proxy),
where each change is one write transaction (the database's write lock makes a take atomic
across processes) and the lease's clock is the wall clock every process shares. A lease held
through a process that died lapses after the timeout like any other (its robot stopped at once:
the agent zeroes the motors when that process's link closes). A request names the process its
connection is on; a process with requests waiting says it is alive every HEARTBEAT_S, and the
requests of one silent for longer than the lease timeout are gone (it died: SIGKILL, a crash;
one that stops the ordinary way drops its connections' requests on the way out)."""

from __future__ import annotations

import json
import logging
import threading
import time
import uuid
from contextlib import ExitStack, contextmanager
from dataclasses import dataclass, field
from typing import Callable, Iterator

from sqlalchemy import Column, Float, MetaData, String, Table, Text, select

from dashboard.api import Conflict, Forbidden, Migration, NotFound

log = logging.getLogger(__name__)
HEARTBEAT_S = 1.0  # a process with requests waiting writes its heartbeat this often (timeout >= 5 s)
FORGET_PROCESSES_S = 24 * 3600  # a process silent this long is forgotten (its requests went long ago)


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
    process: str | None = None  # the dashboard process the connection is on (shared leases)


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
    any other name). ``timeout_s()`` is read at each use, so a settings change applies at once.
    ``store``: where they live (default: this process's memory; see ``store_for``)."""

    def __init__(self, exists: Callable[[str], bool], timeout_s: Callable[[], float],
                 clock: Callable[[], float] = time.monotonic, wall_clock: Callable[[], float] = time.time,
                 store: "MemoryStore | DatabaseStore | None" = None, hand_on: Callable[[], bool] = lambda: False):
        """``hand_on()``: when the driver releases or leaves, the lease goes to the first who
        asked for it (a queue), instead of staying free with the requests listed."""
        self.exists, self.timeout_s, self.clock, self.wall_clock = exists, timeout_s, clock, wall_clock
        self.hand_on = hand_on
        self.store = store or MemoryStore()
        # a lease shared by processes is timed by the clock they share
        self._activity_clock = wall_clock if self.store.shared else clock

    # -- reading ----------------------------------------------------------------------------------
    def view(self, robot: str, connection: str | None = None) -> dict:
        with self.store.reading() as tx:
            return self._lease(tx, robot).public(connection)

    def holds(self, robot: str, connection: str) -> bool:
        with self.store.reading() as tx:
            return _drives(self._lease(tx, robot), connection)

    def driver_connection(self, robot: str) -> str | None:
        """The connection that drives ``robot`` now (it may be on another process), or None."""
        with self.store.reading() as tx:
            lease = self._lease(tx, robot)
            return lease.connection if lease.holder is not None else None

    # -- rules ------------------------------------------------------------------------------------
    def acquire(self, robot: str, user: str, connection: str) -> None:
        """Take a free lease (or refresh one's own); otherwise queue a request and raise."""
        with self.store.writing() as tx:
            lease = self._lease(tx, robot)
            held_by = lease.holder if lease.holder is not None and lease.connection != connection else None
            if held_by is None:
                self._hand(lease, user, connection)
            elif not any(r.connection == connection and r.user == user for r in lease.requests):
                lease.requests.append(Request(user, connection, self.store.process))
                tx.beat(self.wall_clock())  # this process is alive from the moment it asks
            tx.put(robot, lease)  # the request is kept although the answer is an error
        if held_by is not None:
            self.store.asking()
            raise LeaseHeld(f"{held_by} is driving {robot}; your request was sent")

    def grant(self, robot: str, by_connection: str, to: str, may_override: bool) -> None:
        """Hand the lease to the connection of ``to`` that asked for it first."""
        with self.store.writing() as tx:
            lease = self._lease(tx, robot)
            if lease.connection != by_connection and lease.holder is not None and not may_override:
                raise NotAllowed("only the driver or an operator can hand over control")
            asked = next((r for r in lease.requests if r.user == to), None)
            if asked is None:
                raise NotAllowed(f"{to} has not asked for control of {robot}")
            self._hand(lease, asked.user, asked.connection)
            tx.put(robot, lease)

    def take_over(self, robot: str, user: str, connection: str) -> str | None:
        """Take the lease whoever holds it; returns the previous holder."""
        with self.store.writing() as tx:
            lease = self._lease(tx, robot)
            previous = lease.holder
            self._hand(lease, user, connection)
            tx.put(robot, lease)
            return previous

    def touch(self, robot: str, connection: str) -> bool:
        """A command from ``connection``: refresh the lease if it holds it; False if not."""
        with self.store.reading() as tx:  # a shared store writes at most every touch_every_s
            lease = self._lease(tx, robot)
            if not _drives(lease, connection):
                return False
            if self._activity_clock() - lease.last_active < self.store.touch_every_s:
                return True
        with self.store.writing() as tx:
            lease = self._lease(tx, robot)
            if not _drives(lease, connection):
                return False
            lease.last_active = self._activity_clock()
            tx.put(robot, lease)
            return True

    def release(self, robot: str, connection: str) -> bool:
        """True if ``connection`` held the lease (it is free now)."""
        with self.store.writing() as tx:
            lease = self._lease(tx, robot)
            if not _drives(lease, connection):
                return False
            self._free(lease)
            tx.put(robot, lease)
            return True

    def dropped(self, connection: str) -> list[str]:
        """``connection`` closed: its leases are free, its requests gone; the robots it drove."""
        robots = []
        with self.store.writing() as tx:
            for robot, lease in tx.all().items():
                before = len(lease.requests)
                lease.requests = [r for r in lease.requests if r.connection != connection]
                drove = lease.holder is not None and lease.connection == connection
                if drove:
                    self._free(lease)
                    robots.append(robot)
                if drove or len(lease.requests) != before:
                    tx.put(robot, lease)
        return robots

    # -- inside a store transaction -----------------------------------------------------------------
    def _lease(self, tx, robot: str) -> Lease:
        if not self.exists(robot):
            raise NoSuchRobot(f"no robot {robot!r}")
        lease = tx.get(robot)
        if lease is None:
            lease = Lease()
            tx.put(robot, lease)  # memory keeps this object; a database writes it only if changed later
        if lease.holder is not None and self._activity_clock() - lease.last_active > self.timeout_s():
            lease.holder = lease.connection = lease.since = None  # lapsed
        if any(r.process is not None for r in lease.requests):  # asked through processes that may be gone
            alive = tx.processes_seen_since(self.wall_clock() - self.timeout_s())
            lease.requests = [r for r in lease.requests if r.process is None or r.process in alive]
        return lease

    def _free(self, lease: Lease) -> None:
        """The driver is gone: free, or with ``hand_on`` the next in the queue drives."""
        lease.holder = lease.connection = lease.since = None
        if self.hand_on() and lease.requests:
            first = lease.requests[0]
            self._hand(lease, first.user, first.connection)

    def _hand(self, lease: Lease, user: str, connection: str) -> None:
        if lease.connection != connection or lease.holder is None:
            lease.since = self.wall_clock()
        lease.holder, lease.connection, lease.last_active = user, connection, self._activity_clock()
        lease.requests = [r for r in lease.requests if r.connection != connection]


def _drives(lease: Lease, connection: str) -> bool:
    return lease.holder is not None and lease.connection == connection


# -- stores -------------------------------------------------------------------------------------------

class MemoryStore:
    """This process's leases, behind one lock (one dashboard process)."""

    shared = False
    touch_every_s = 0.0  # every command refreshes the lease
    process = None  # every connection is this process's

    def __init__(self):
        self._leases: dict[str, Lease] = {}
        self._lock = threading.Lock()

    def asking(self) -> None:
        pass

    def beat(self, at: float) -> None:
        pass

    @contextmanager
    def writing(self) -> Iterator["MemoryStore"]:
        with self._lock:
            yield self

    reading = writing

    def get(self, robot: str) -> Lease | None:
        return self._leases.get(robot)

    def put(self, robot: str, lease: Lease) -> None:
        self._leases[robot] = lease

    def all(self) -> dict[str, Lease]:
        return dict(self._leases)


metadata = MetaData()
lease_table = Table(
    "teleop_leases",
    metadata,
    Column("robot", String(128), primary_key=True),
    Column("holder", String(128), nullable=True),
    Column("connection", String(128), nullable=True),
    Column("since", Float, nullable=True),  # wall clock
    Column("last_active", Float, nullable=False),  # wall clock: every process reads the same
    Column("requests", Text, nullable=False),  # JSON [[user, connection, process], ...] in the order asked
)

# The dashboard processes whose connections asked for control, and when each last said it is
# alive (wall clock). Its own MetaData: version 1's create_all stays the first table only.
process_metadata = MetaData()
process_table = Table(
    "teleop_processes",
    process_metadata,
    Column("process", String(64), primary_key=True),
    Column("seen_at", Float, nullable=False),
)

MIGRATIONS = [Migration(1, "control leases shared by dashboard processes",
                        lambda conn: metadata.create_all(conn)),
              Migration(2, "the heartbeats of the processes whose connections ask for control",
                        lambda conn: process_table.create(conn))]


class DatabaseStore:
    """The leases in the dashboard's database, shared by every dashboard process using it.
    ``writing`` is one write transaction (serialized with every other writer: see the
    dashboard's Database), so a read-then-write such as a take is atomic across processes."""

    shared = True
    touch_every_s = 1.0  # a driver's commands refresh the row at most once a second (timeout >= 5 s)

    def __init__(self, db, clock: Callable[[], float] = time.time):
        self.db, self.clock = db, clock  # clock: the wall clock of the heartbeats (the leases' one)
        self.process = uuid.uuid4().hex  # this process (this store) in requests and heartbeats
        self.seen: dict[str, tuple[object, dict | None]] = {}  # robot -> (change marker, row) last read
        self.seen_beats: tuple[object, dict[str, float]] | None = None  # (change marker, heartbeats) last read
        self.seen_lock = threading.Lock()
        self._beating: threading.Thread | None = None
        self._beat_lock = threading.Lock()
        self._closed = threading.Event()

    @contextmanager
    def writing(self) -> Iterator["_DatabaseTransaction"]:
        with self.db.transaction() as conn:
            yield _DatabaseTransaction(conn, self.process)

    def beat(self, at: float | None = None) -> bool:
        """Say this process is alive (while requests of it wait); False once none does."""
        with self.writing() as tx:
            if not tx.asks():
                tx.forget()
                return False
            tx.beat(self.clock() if at is None else at)
            return True

    def asking(self) -> None:
        """A connection of this process asked for control: beat until no request of it waits."""
        with self._beat_lock:
            if self._beating is None and not self._closed.is_set():
                self._beating = threading.Thread(target=self._beat_while_asking, name="teleop-heartbeat",
                                                 daemon=True)
                self._beating.start()

    def close(self) -> None:
        """No more heartbeats (the process ends): its waiting requests lapse."""
        self._closed.set()
        with self._beat_lock:
            beating = self._beating
        if beating is not None:
            beating.join(10)

    def _beat_while_asking(self) -> None:
        while not self._closed.wait(HEARTBEAT_S):
            with self._beat_lock:
                try:
                    if self.beat():
                        continue
                except Exception:  # the database is away for a moment: try again next time
                    log.warning("teleop: could not write this process's heartbeat", exc_info=True)
                    continue
                self._beating = None  # no request of ours waits; the next one starts a new thread
                return

    @contextmanager
    def reading(self) -> Iterator["_Reads"]:
        with ExitStack() as stack:  # a read transaction only if something must be read
            yield _Reads(self, lambda: stack.enter_context(self.db.read()))


class _Reads:
    """Reads of the leases (every drive command checks its lease twice). A row is read again
    only when the database's change marker moved since it was last read: the marker is taken
    before the row, so any write committed after that read moves it. One round trip instead
    of a read transaction's several; unchanged rules."""

    def __init__(self, store: DatabaseStore, connect: Callable):
        self.store, self._connect, self._conn = store, connect, None

    def get(self, robot: str) -> Lease | None:
        marker = self.store.db.change_marker()
        with self.store.seen_lock:
            seen = self.store.seen.get(robot)
        if marker is not None and seen is not None and seen[0] == marker:
            row = seen[1]
        else:
            if self._conn is None:
                self._conn = self._connect()
            found = self._conn.execute(select(lease_table).where(lease_table.c.robot == robot)).mappings().first()
            row = None if found is None else dict(found)
            if marker is not None:
                with self.store.seen_lock:
                    self.store.seen[robot] = (marker, row)
        return None if row is None else _lease_of(row)  # a new object each time: callers change it

    def put(self, robot: str, lease: Lease) -> None:
        pass  # a lapse or a new lease seen while reading is written by the next change

    def all(self) -> dict[str, Lease]:
        if self._conn is None:
            self._conn = self._connect()
        return {row["robot"]: _lease_of(row) for row in self._conn.execute(select(lease_table)).mappings()}

    def processes_seen_since(self, since: float) -> set[str]:
        marker = self.store.db.change_marker()  # as get(): read again only after a write
        with self.store.seen_lock:
            seen = self.store.seen_beats
        if marker is None or seen is None or seen[0] != marker:
            if self._conn is None:
                self._conn = self._connect()
            seen = (marker, _heartbeats(self._conn))
            if marker is not None:
                with self.store.seen_lock:
                    self.store.seen_beats = seen
        return {process for process, at in seen[1].items() if at >= since}


class _DatabaseTransaction:
    def __init__(self, conn, process: str | None = None):
        self.conn, self.process = conn, process
        self._stored: dict[str, tuple] = {}  # what each row held when read, to write only changes

    def processes_seen_since(self, since: float) -> set[str]:
        return {process for process, at in _heartbeats(self.conn).items() if at >= since}

    def beat(self, at: float) -> None:
        """This process is alive at ``at`` (and the rows of processes gone long ago go)."""
        self.conn.execute(process_table.delete().where(process_table.c.seen_at < at - FORGET_PROCESSES_S))
        found = self.conn.execute(process_table.update().where(process_table.c.process == self.process)
                                  .values(seen_at=at)).rowcount
        if not found:
            self.conn.execute(process_table.insert().values(process=self.process, seen_at=at))

    def asks(self) -> bool:
        """Whether a request of this process waits in any lease."""
        return any(r.process == self.process for lease in self.all().values() for r in lease.requests)

    def forget(self) -> None:
        self.conn.execute(process_table.delete().where(process_table.c.process == self.process))

    def get(self, robot: str) -> Lease | None:
        row = self.conn.execute(select(lease_table).where(lease_table.c.robot == robot)).mappings().first()
        return None if row is None else self._remember(row)

    def all(self) -> dict[str, Lease]:
        return {row["robot"]: self._remember(row) for row in self.conn.execute(select(lease_table)).mappings()}

    def put(self, robot: str, lease: Lease) -> None:
        values = _row(lease)
        before = self._stored.get(robot)
        if before == tuple(values.values()):
            return
        if before is None:
            self.conn.execute(lease_table.insert().values(robot=robot, **values))
        else:
            self.conn.execute(lease_table.update().where(lease_table.c.robot == robot).values(**values))
        self._stored[robot] = tuple(values.values())

    def _remember(self, row) -> Lease:
        lease = _lease_of(row)
        self._stored[row["robot"]] = tuple(_row(lease).values())
        return lease


def _heartbeats(conn) -> dict[str, float]:
    return {process: at for process, at in conn.execute(select(process_table.c.process, process_table.c.seen_at))}


def _lease_of(row) -> Lease:
    # [user, connection, process]; rows written before processes were named have no process
    return Lease(holder=row["holder"], connection=row["connection"], since=row["since"],
                 last_active=row["last_active"],
                 requests=[Request(*asked) for asked in json.loads(row["requests"])])


def _row(lease: Lease) -> dict:
    return {"holder": lease.holder, "connection": lease.connection, "since": lease.since,
            "last_active": lease.last_active,
            "requests": json.dumps([[r.user, r.connection, r.process] for r in lease.requests])}


def store_for(db) -> MemoryStore | DatabaseStore:
    """The leases' store for a dashboard on ``db``: the database itself when other dashboard
    processes may share it (``db.shared``: PostgreSQL), else this process's memory."""
    return DatabaseStore(db) if getattr(db, "shared", False) else MemoryStore()
