"""The database handle. SQLite runs in WAL mode so a crash mid-write never corrupts the file."""

from __future__ import annotations

import time
from contextlib import contextmanager
from typing import Iterator

from sqlalchemy import Connection, create_engine, event
from sqlalchemy.engine import make_url


class Database:
    def __init__(self, url: str):
        self.url = url
        self.is_sqlite = make_url(url).get_backend_name() == "sqlite"
        self.engine = create_engine(url, pool_pre_ping=not self.is_sqlite)
        if self.is_sqlite:
            event.listen(self.engine, "connect", _sqlite_pragmas)
            event.listen(self.engine, "begin", _sqlite_begin)

    @contextmanager
    def transaction(self) -> Iterator[Connection]:
        """One atomic unit of work: committed on success, rolled back on any exception."""
        with self.engine.begin() as conn:
            yield conn

    def dispose(self) -> None:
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
    # of failing when a read-then-write transaction tries to upgrade its lock.
    conn.exec_driver_sql("BEGIN IMMEDIATE")


def now() -> float:
    """Timestamps are stored as UNIX seconds (float), the same on SQLite and PostgreSQL."""
    return time.time()
