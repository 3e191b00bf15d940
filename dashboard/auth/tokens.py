"""API tokens: ``rdt_<id>_<secret>``. Only a SHA-256 of the secret is stored (the secret is
random and long, so a slow hash adds nothing); a token acts with the intersection of its role
and its owner's current role, so demoting a user also narrows their tokens."""

from __future__ import annotations

import hashlib
import hmac
import secrets

from sqlalchemy import bindparam, select, update

from ..storage import Database
from ..storage.database import now
from ..storage.schema import api_tokens, robot_scopes, users
from . import roles

PREFIX = "rdt_"
# Built once: every request and event with a token resolves it, and building is half the cost.
_BY_ID = (
    select(api_tokens, users.c.name.label("user"), users.c.display_name, users.c.role.label("user_role"),
           robot_scopes.c.robots.label("user_robots"))  # the owner's robot scope (NULL: every robot)
    .join(users, users.c.id == api_tokens.c.user_id)
    .outerjoin(robot_scopes, robot_scopes.c.user_id == users.c.id)
    .where(api_tokens.c.id == bindparam("token_id"))
)


class TokenError(ValueError):
    pass


def _digest(secret: str) -> str:
    return hashlib.sha256(secret.encode()).hexdigest()


def create(db: Database, user_id: int, role: str, name: str = "", ttl_s: float | None = None) -> tuple[str, dict]:
    if not roles.role_exists(db, role):
        raise TokenError(f"no role {role!r}")
    if ttl_s is not None and ttl_s <= 0:
        raise TokenError("expiry must be in the future")
    token_id = secrets.token_hex(8)
    secret = secrets.token_urlsafe(32)
    t = now()
    with db.transaction() as conn:
        conn.execute(api_tokens.insert().values(
            id=token_id, user_id=user_id, name=name[:128], role=role, secret_hash=_digest(secret),
            created_at=t, expires_at=(t + ttl_s) if ttl_s else None,
        ))
    return f"{PREFIX}{token_id}_{secret}", get(db, token_id)


def beyond(principal, db: Database, role: str) -> list[str]:
    """The permissions of ``role`` that ``principal`` does not hold: a token made by someone
    may never do more than they may (another token cannot mint a wider one)."""
    wanted = roles.permissions_of(db, role)
    if roles.ALL in wanted:
        return [] if principal.can(roles.ALL) else [roles.ALL]
    return sorted(p for p in wanted if not principal.can(p))


def get(db: Database, token_id: str) -> dict | None:
    query = (
        select(api_tokens.c.id, api_tokens.c.name, api_tokens.c.role, api_tokens.c.created_at,
               api_tokens.c.expires_at, api_tokens.c.last_used_at, api_tokens.c.revoked_at,
               api_tokens.c.user_id, users.c.name.label("user"))
        .join(users, users.c.id == api_tokens.c.user_id)
        .where(api_tokens.c.id == token_id)
    )
    with db.transaction() as conn:
        row = conn.execute(query).mappings().first()
    return dict(row) if row else None


def list_tokens(db: Database, user_id: int | None = None) -> list[dict]:
    query = (
        select(api_tokens.c.id, api_tokens.c.name, api_tokens.c.role, api_tokens.c.created_at,
               api_tokens.c.expires_at, api_tokens.c.last_used_at, api_tokens.c.revoked_at,
               api_tokens.c.user_id, users.c.name.label("user"))
        .join(users, users.c.id == api_tokens.c.user_id)
        .order_by(api_tokens.c.created_at.desc())
    )
    if user_id is not None:
        query = query.where(api_tokens.c.user_id == user_id)
    with db.transaction() as conn:
        return [dict(r) for r in conn.execute(query).mappings()]


def revoke(db: Database, token_id: str) -> None:
    with db.transaction() as conn:
        result = conn.execute(
            update(api_tokens).where(api_tokens.c.id == token_id, api_tokens.c.revoked_at.is_(None))
            .values(revoked_at=now())
        )
    if result.rowcount == 0:
        raise TokenError(f"no active token {token_id!r}")


LAST_USED_RESOLUTION_S = 60.0


def resolve(db: Database, token: str) -> dict | None:
    """The token's row joined with its owner, or None when malformed, unknown, revoked or expired."""
    if not token.startswith(PREFIX) or len(token) > 200:
        return None
    token_id, _, secret = token[len(PREFIX):].partition("_")
    if not token_id or not secret:
        return None
    with db.read() as conn:
        row = conn.execute(_BY_ID, {"token_id": token_id}).mappings().first()
    if row is None or not hmac.compare_digest(row["secret_hash"], _digest(secret)):
        return None
    if row["revoked_at"] is not None or (row["expires_at"] is not None and row["expires_at"] < now()):
        return None
    if row["last_used_at"] is None or now() - row["last_used_at"] > LAST_USED_RESOLUTION_S:
        with db.transaction() as conn:  # a write at most once a minute, not on every request or event
            conn.execute(update(api_tokens).where(api_tokens.c.id == token_id).values(last_used_at=now()))
    return dict(row)
