"""SQLite storage: migrations, WAL, transactions, and no corruption when a writer is killed."""

import os
import signal
import sqlite3
import subprocess
import sys
import textwrap
import time

import pytest
from sqlalchemy import Column, Integer, MetaData, String, Table, select, text

from dashboard.storage import Database, Migration, migrate
from dashboard.storage.migrations import current_version
from dashboard.storage.schema import CORE_MIGRATIONS


def test_core_schema_migrates_once_and_records_version(tmp_path):
    db = Database(f"sqlite:///{tmp_path / 'd.db'}")
    newest = CORE_MIGRATIONS[-1].version
    assert migrate(db, "core", CORE_MIGRATIONS) == newest
    assert migrate(db, "core", CORE_MIGRATIONS) == newest
    assert current_version(db, "core") == newest
    with db.transaction() as conn:
        assert conn.execute(text("PRAGMA journal_mode")).scalar() == "wal"
        assert conn.execute(text("PRAGMA foreign_keys")).scalar() == 1


def test_package_migrations_are_separate_and_incremental(tmp_path):
    db = Database(f"sqlite:///{tmp_path / 'd.db'}")
    meta = MetaData()
    notes = Table("pkg_notes", meta, Column("id", Integer, primary_key=True))
    steps = [Migration(1, "notes", lambda c: meta.create_all(c))]
    assert migrate(db, "notes", steps) == 1
    steps.append(Migration(2, "add text", lambda c: c.execute(text("ALTER TABLE pkg_notes ADD COLUMN body TEXT"))))
    assert migrate(db, "notes", steps) == 2
    with db.transaction() as conn:
        conn.execute(text("INSERT INTO pkg_notes (body) VALUES ('hi')"))
    assert notes.name == "pkg_notes"


def test_failed_migration_rolls_back_and_keeps_version(tmp_path):
    db = Database(f"sqlite:///{tmp_path / 'd.db'}")

    def broken(conn):
        conn.execute(text("CREATE TABLE half (x INTEGER)"))
        raise RuntimeError("boom")

    with pytest.raises(RuntimeError):
        migrate(db, "pkg", [Migration(1, "broken", broken)])
    assert current_version(db, "pkg") == 0
    with db.transaction() as conn:
        assert conn.execute(text("SELECT name FROM sqlite_master WHERE name='half'")).first() is None


def test_newer_database_than_software_is_refused(tmp_path):
    db = Database(f"sqlite:///{tmp_path / 'd.db'}")
    migrate(db, "pkg", [Migration(1, "a", lambda c: None), Migration(2, "b", lambda c: None)])
    with pytest.raises(RuntimeError, match="newer than this software"):
        migrate(db, "pkg", [Migration(1, "a", lambda c: None)])


def test_transaction_is_atomic(tmp_path):
    db = Database(f"sqlite:///{tmp_path / 'd.db'}")
    meta = MetaData()
    t = Table("t", meta, Column("id", Integer, primary_key=True), Column("v", String))
    meta.create_all(db.engine)
    with pytest.raises(ZeroDivisionError):
        with db.transaction() as conn:
            conn.execute(t.insert().values(v="a"))
            1 / 0
    with db.transaction() as conn:
        assert conn.execute(select(t)).all() == []


def test_killed_writer_never_corrupts_the_database(tmp_path):
    """A real crash: SIGKILL a process in the middle of a stream of committed transactions."""
    path = tmp_path / "crash.db"
    writer = textwrap.dedent(f"""
        import sys
        sys.path.insert(0, {os.getcwd()!r})
        from sqlalchemy import text
        from dashboard.storage import Database, migrate
        from dashboard.storage.schema import CORE_MIGRATIONS
        db = Database("sqlite:///{path}")
        migrate(db, "core", CORE_MIGRATIONS)
        print("ready", flush=True)
        i = 0
        while True:
            with db.transaction() as conn:
                for _ in range(50):
                    conn.execute(text("INSERT INTO audit_log (at, actor, action, target, ok, ip, detail) "
                                      "VALUES (0, 'w', 'a', :t, 1, '', '{{}}')"), {{"t": str(i)}})
                    i += 1
    """)
    proc = subprocess.Popen([sys.executable, "-c", writer], stdout=subprocess.PIPE, text=True)
    assert proc.stdout.readline().strip() == "ready"
    time.sleep(0.7)
    proc.send_signal(signal.SIGKILL)
    proc.wait(timeout=10)
    conn = sqlite3.connect(path)
    assert conn.execute("PRAGMA integrity_check").fetchone()[0] == "ok"
    count = conn.execute("SELECT COUNT(*) FROM audit_log").fetchone()[0]
    assert count > 0 and count % 50 == 0  # only whole transactions survive
