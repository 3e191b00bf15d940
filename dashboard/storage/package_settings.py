"""Reads and writes of what an admin chose for packages (their settings, disabled or not), kept
in the database so that every dashboard process on it sees the same choice. Every write takes
the next revision of the table (write transactions run one at a time: see database.py), so a
process learns whether anything changed from one small read, ``revision()``; and that read is
made only after something was written to the database at all (``Database.change_marker``: on
SQLite a pragma, on PostgreSQL one round trip), since every process asks about once a second."""

from __future__ import annotations

import json
from dataclasses import dataclass
from typing import Any

from sqlalchemy import func, insert, select, update

from .database import Database, now
from .schema import package_settings as table


@dataclass(frozen=True)
class Choice:
    """An admin's choice for one package: its saved settings (None: the settings file's) and
    whether it is disabled."""

    settings: dict[str, Any] | None
    disabled: bool


class PackageSettings:
    def __init__(self, db: Database):
        self.db = db
        # (change marker, a revision read after it): one tuple, replaced whole by any thread
        self._known: tuple[int | str, int] | None = None

    def revision(self) -> int:
        """The newest revision (0 when nothing was ever chosen). Read again only when the
        database's change marker moved since the last read (or is unknown)."""
        marker = self.db.change_marker()  # before the read: a write in between moves it again
        known = self._known
        if marker is not None and known is not None and known[0] == marker:
            return known[1]
        with self.db.read() as conn:
            revision = int(conn.execute(select(func.coalesce(func.max(table.c.revision), 0))).scalar_one())
        if marker is not None:
            self._known = (marker, revision)
        return revision

    def choices(self) -> tuple[int, dict[str, Choice]]:
        """The newest revision and every package's choice, read together."""
        with self.db.read() as conn:
            rows = conn.execute(select(table.c.package, table.c.settings, table.c.disabled,
                                       table.c.revision)).all()
        found = {r.package: Choice(json.loads(r.settings) if r.settings is not None else None, bool(r.disabled))
                 for r in rows}
        return max((r.revision for r in rows), default=0), found

    def save_settings(self, package: str, values: dict[str, Any] | None, by: str) -> int:
        """Store ``values`` as the package's settings (None: back to the settings file's)."""
        return self._write(package, by, settings=None if values is None else json.dumps(values, sort_keys=True))

    def save_disabled(self, package: str, disabled: bool, by: str) -> int:
        return self._write(package, by, disabled=disabled)

    def _write(self, package: str, by: str, **values) -> int:
        with self.db.transaction() as conn:  # the write lock: no other writer takes the same revision
            revision = int(conn.execute(select(func.coalesce(func.max(table.c.revision), 0))).scalar_one()) + 1
            values.update(revision=revision, updated_at=now(), updated_by=by)
            if not conn.execute(update(table).where(table.c.package == package).values(**values)).rowcount:
                conn.execute(insert(table).values(package=package, **values))
        return revision
