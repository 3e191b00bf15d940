"""The database handle: SQLite in the data dir (WAL mode, so a crash mid-write never corrupts
the file), or PostgreSQL (``postgresql+psycopg://``) when several dashboard processes share
their state (docs/deploy.md, "Scaled-out course setup").

The code above this module was written for SQLite's rule that write transactions run one at a
time (``BEGIN IMMEDIATE``): a read-then-write transaction (create a user unless the name is
taken, seed the roles, apply a migration) can never interleave with another. On PostgreSQL a
write transaction takes one transaction-scoped advisory lock first, the same rule, so those
transactions stay atomic across processes (two dashboards starting at once migrate once)."""

from __future__ import annotations

import sqlite3
import threading
import time
from contextlib import contextmanager
from typing import Iterator

from sqlalchemy import Connection, create_engine, event, text
from sqlalchemy.engine import make_url
from sqlalchemy.exc import DBAPIError


# One advisory lock key for "a write transaction of robot-dashboard" (an arbitrary 63-bit number).
WRITE_LOCK_KEY = 0x7264_6173_6862  # "rdashb"
LOCK_TIMEOUT = "5s"  # as SQLite's busy_timeout: a writer waits this long for another, then fails
SUPPORTED_BACKENDS = ("sqlite", "postgresql")
_SNAPSHOT = text("SELECT pg_current_snapshot()::text")
_TAKE_WRITE_LOCK = text("SELECT set_config('lock_timeout', :timeout, true), pg_advisory_xact_lock(:key)")


class Database:
    def __init__(self, url: str):
        parsed = make_url(url)
        if parsed.drivername == "postgresql":  # SQLAlchemy's default driver is psycopg2; we ship psycopg 3
            url = parsed.set(drivername="postgresql+psycopg").render_as_string(hide_password=False)
        self.url = url
        backend = make_url(url).get_backend_name()
        if backend not in SUPPORTED_BACKENDS:
            raise ValueError(f"database_url: {backend!r} is not supported; use sqlite:/// or postgresql+psycopg://")
        self.is_sqlite = backend == "sqlite"
        # threads serve requests and Socket.IO events: a server's pool needs more than the default 5
        pool = {} if self.is_sqlite else {"pool_size": 10, "max_overflow": 20, "pool_timeout": 10}
        self.engine = create_engine(url, pool_pre_ping=not self.is_sqlite, **pool)
        database = make_url(url).database if self.is_sqlite else None
        self._marker_file = database if database and database != ":memory:" else None  # for change_marker
        self._marker_conn = None  # sqlite3.Connection, or a SQLAlchemy Connection on PostgreSQL
        self._marker_lock = threading.Lock()
        if self.is_sqlite:
            event.listen(self.engine, "connect", _sqlite_pragmas)
            event.listen(self.engine, "begin", _sqlite_begin)

    @property
    def shared(self) -> bool:
        """True when other dashboard processes may use this database too (PostgreSQL): state
        a process would otherwise keep in memory (teleop leases) belongs in it then."""
        return not self.is_sqlite

    @contextmanager
    def transaction(self) -> Iterator[Connection]:
        """One atomic unit of work: committed on success, rolled back on any exception."""
        with self.engine.begin() as conn:
            if not self.is_sqlite:  # one round trip: the lock's timeout (this transaction only), the lock
                conn.execute(_TAKE_WRITE_LOCK, {"timeout": LOCK_TIMEOUT, "key": WRITE_LOCK_KEY})
            yield conn

    @contextmanager
    def read(self) -> Iterator[Connection]:
        """A read-only unit of work: a deferred transaction that takes no write lock (in WAL
        mode readers run alongside the writer; on PostgreSQL a READ ONLY transaction). For the
        hot paths: every event re-checks its principal."""
        with self.engine.connect() as conn:
            # PostgreSQL: BEGIN READ ONLY (psycopg's read_only, reset when the pool takes it back)
            conn.execution_options(rd_read_only=True, **({} if self.is_sqlite else {"postgresql_readonly": True}))
            with conn.begin():
                yield conn

    def change_marker(self) -> int | str | None:
        """A value that changes whenever any connection, in any process, commits a write to
        the database: lets hot paths reuse what they read until something changed. SQLite: its
        ``data_version``. PostgreSQL: the current snapshot (``xmin:xmax:in-progress ids``),
        which moves only when a transaction that wrote ends (a read-only one takes no
        transaction id); an abort moves it too, which only costs a re-read. None when unknown
        (an in-memory SQLite database, or the query failed): do not cache then."""
        if self.is_sqlite and self._marker_file is None:
            return None
        with self._marker_lock:
            if self.is_sqlite:
                if self._marker_conn is None:
                    self._marker_conn = sqlite3.connect(self._marker_file, check_same_thread=False)
                return self._marker_conn.execute("PRAGMA data_version").fetchone()[0]
            try:
                if self._marker_conn is None:  # its own connection, autocommit: one round trip a look
                    self._marker_conn = self.engine.connect().execution_options(isolation_level="AUTOCOMMIT")
                return self._marker_conn.execute(_SNAPSHOT).scalar_one()
            except DBAPIError:
                self._drop_marker_conn()  # the server restarted or the connection broke: a new one next time
                return None

    def _drop_marker_conn(self) -> None:
        if self._marker_conn is not None:
            try:
                self._marker_conn.close()
            except Exception:
                pass
            self._marker_conn = None

    def dispose(self) -> None:
        with self._marker_lock:
            self._drop_marker_conn()
        self.engine.dispose()


def _sqlite_pragmas(dbapi_conn, _record) -> None:
    cur = dbapi_conn.cursor()
    cur.execute("PRAGMA journal_mode=WAL")  # readers never block the writer; atomic commits
    cur.execute("PRAGMA synchronous=NORMAL")  # durable against process crashes in WAL mode
    cur.execute("PRAGMA foreign_keys=ON")
    cur.execute("PRAGMA busy_timeout=5000")
    cur.close()
    # Let SQLAlchemy, not the sqlite3 module, open transactions, so DDL (migrations) is
    # transactional too (the SQLAlchemy pysqlite recipe).
    dbapi_conn.isolation_level = None


def _sqlite_begin(conn) -> None:
    # IMMEDIATE takes the write lock up front: concurrent writers wait (busy_timeout) instead
    # of failing when a read-then-write transaction tries to upgrade its lock. Reads need none.
    conn.exec_driver_sql("BEGIN" if conn.get_execution_options().get("rd_read_only") else "BEGIN IMMEDIATE")


def now() -> float:
    """Timestamps are stored as UNIX seconds (float), the same on SQLite and PostgreSQL."""
    return time.time()
