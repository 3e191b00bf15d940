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


def is_valid(db: Database, token: str | None) -> bool:
    if not token or len(token) > 200 or users.count_admins(db) > 0:
        return False
    with db.transaction() as conn:
        row = conn.execute(select(meta.c.value).where(meta.c.key == _KEY)).first()
    if row is None:
        return False
    stored = json.loads(row[0])
    digest = hashlib.sha256(token.encode()).hexdigest()
    return hmac.compare_digest(stored["sha256"], digest) and stored["expires"] > now()


def consume(db: Database) -> None:
    with db.transaction() as conn:
        conn.execute(delete(meta).where(meta.c.key == _KEY))
