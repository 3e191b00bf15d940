"""The first-run setup link: while no admin exists, ``dashboard serve`` prints a single-use URL
(``/setup?token=...``) that creates the first admin. Only a hash of the token is stored."""

from __future__ import annotations

import hashlib
import hmac
import json
import secrets

from sqlalchemy import delete, insert, select

from ..storage import Database
from ..storage.database import now
from ..storage.schema import meta
from . import users

_KEY = "setup_token"
LIFETIME_S = 24 * 3600


def issue(db: Database) -> str | None:
    """A fresh setup token (replacing any earlier one), or None when an admin already exists."""
    if users.count_admins(db) > 0:
        return None
    token = secrets.token_urlsafe(24)
    value = json.dumps({"sha256": hashlib.sha256(token.encode()).hexdigest(), "expires": now() + LIFETIME_S})
    with db.transaction() as conn:
        conn.execute(delete(meta).where(meta.c.key == _KEY))
        conn.execute(insert(meta).values(key=_KEY, value=value))
    return token


def _matches(stored_value: str, token: str) -> bool:
    stored = json.loads(stored_value)
    digest = hashlib.sha256(token.encode()).hexdigest()
    return hmac.compare_digest(stored["sha256"], digest) and stored["expires"] > now()


def is_valid(db: Database, token: str | None) -> bool:
    if not token or len(token) > 200 or users.count_admins(db) > 0:
        return False
    with db.transaction() as conn:
        row = conn.execute(select(meta.c.value).where(meta.c.key == _KEY)).first()
    return row is not None and _matches(row[0], token)


def claim(db: Database, token: str | None) -> str | None:
    """Use the link up: check and delete it in one transaction, so that of concurrent requests
    with the same token exactly one wins. Returns what was stored (for ``restore``), or None
    when the token is wrong, expired or already used."""
    if not token or len(token) > 200:
        return None
    with db.transaction() as conn:
        row = conn.execute(select(meta.c.value).where(meta.c.key == _KEY)).first()
        if row is None or not _matches(row[0], token):
            return None
        # The value in the WHERE clause makes the delete the check, on any database.
        deleted = conn.execute(delete(meta).where(meta.c.key == _KEY, meta.c.value == row[0])).rowcount
    return row[0] if deleted == 1 and users.count_admins(db) == 0 else None


def restore(db: Database, claimed: str) -> None:
    """Put a claimed link back when the admin it was for could not be created."""
    with db.transaction() as conn:
        if conn.execute(select(meta.c.key).where(meta.c.key == _KEY)).first() is None:
            conn.execute(insert(meta).values(key=_KEY, value=claimed))
