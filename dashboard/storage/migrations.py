"""Schema migrations: an ordered list of steps per component ("core" or a package id).

Each component's applied version is kept in the ``schema_versions`` table; ``migrate`` applies
the missing steps in one transaction each, so a failed step leaves the previous version intact.
Each step re-reads the version inside its write transaction (SQLite's write lock, PostgreSQL's
advisory lock: see database.py), so two processes starting at once apply every step once.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Callable, Sequence

from sqlalchemy import Column, Connection, Integer, MetaData, String, Table, select

from .database import Database

_meta = MetaData()
schema_versions = Table(
    "schema_versions",
    _meta,
    Column("component", String(64), primary_key=True),
    Column("version", Integer, nullable=False),
)


@dataclass(frozen=True)
class Migration:
    version: int
    description: str
    apply: Callable[[Connection], None]


def current_version(db: Database, component: str) -> int:
    with db.transaction() as conn:
        return _version(conn, component)


def _version(conn: Connection, component: str) -> int:
    _meta.create_all(conn)  # checks first: under the write lock, another process's table is seen
    row = conn.execute(
        select(schema_versions.c.version).where(schema_versions.c.component == component)
    ).first()
    return row[0] if row else 0


def migrate(db: Database, component: str, steps: Sequence[Migration]) -> int:
    """Bring ``component`` up to its newest version; returns that version."""
    versions = [s.version for s in steps]
    if versions != sorted(set(versions)) or (versions and versions[0] < 1):
        raise ValueError(f"{component}: migration versions must be unique and increasing from 1")
    version = current_version(db, component)
    for step in steps:
        if step.version <= version:
            continue
        with db.transaction() as conn:
            version = _version(conn, component)  # another process may have applied it meanwhile
            if step.version <= version:
                continue
            step.apply(conn)
            if version == 0:
                conn.execute(schema_versions.insert().values(component=component, version=step.version))
            else:
                conn.execute(
                    schema_versions.update()
                    .where(schema_versions.c.component == component)
                    .values(version=step.version)
                )
        version = step.version
    if versions and version > versions[-1]:
        raise RuntimeError(
            f"{component}: database schema is version {version}, newer than this software "
            f"knows ({versions[-1]}); upgrade robot-dashboard"
        )
    return version
