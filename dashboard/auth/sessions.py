"""Server-side login sessions: the cookie holds only a random session id, so logout, password
changes and removals end a session everywhere at once."""

from __future__ import annotations

import secrets

from sqlalchemy import bindparam, select, update

from ..storage import Database
from ..storage.database import now
from ..storage.schema import robot_scopes, sessions, users


def create(db: Database, user_id: int, lifetime_s: float, ip: str = "") -> str:
    sid = secrets.token_urlsafe(32)
    t = now()
    with db.transaction() as conn:
        conn.execute(sessions.insert().values(
            id=sid, user_id=user_id, created_at=t, auth_at=t, last_seen=t,
            expires_at=t + lifetime_s, revoked=False, ip=ip[:64],
        ))
    return sid


_BY_ID = (  # built once: every request and event of a logged-in user loads its session
    select(sessions, users.c.name, users.c.display_name, users.c.role,
           robot_scopes.c.robots.label("user_robots"))  # the user's robot scope (NULL: every robot)
    .join(users, users.c.id == sessions.c.user_id)
    .outerjoin(robot_scopes, robot_scopes.c.user_id == users.c.id)
    .where(sessions.c.id == bindparam("sid"))
)


def load(db: Database, sid: str) -> dict | None:
    """The live session joined with its user, or None when unknown, revoked or expired."""
    with db.read() as conn:
        row = conn.execute(_BY_ID, {"sid": sid}).mappings().first()
    if row is None or row["revoked"] or row["expires_at"] < now():
        return None
    return dict(row)


def reauthenticated(db: Database, sid: str) -> None:
    with db.transaction() as conn:
        conn.execute(update(sessions).where(sessions.c.id == sid).values(auth_at=now()))


def revoke(db: Database, sid: str) -> None:
    with db.transaction() as conn:
        conn.execute(update(sessions).where(sessions.c.id == sid).values(revoked=True))

