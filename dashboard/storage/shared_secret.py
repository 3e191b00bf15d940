"""A secret every dashboard process on one shared database uses: made once, by whichever
process asks first, and kept in the ``meta`` table."""

from __future__ import annotations

import secrets

from sqlalchemy import insert, select

from .database import Database
from .schema import meta


def shared_secret(db: Database, name: str) -> str:
    key = f"secret:{name}"
    with db.read() as conn:
        value = conn.execute(select(meta.c.value).where(meta.c.key == key)).scalar()
    if value:
        return value
    with db.transaction() as conn:  # the write lock: of processes starting at once, one makes it
        value = conn.execute(select(meta.c.value).where(meta.c.key == key)).scalar()
        if not value:
            value = secrets.token_hex(32)
            conn.execute(insert(meta).values(key=key, value=value))
    return value
