"""Signed, short-lived embed links: an admin grants one embeddable page a narrow role, for
course exercises that frame the page from another site. The link carries a signed grant
(``rde_...``) that also works as a bearer credential for the page's own requests (streams,
REST, Socket.IO), so it works in a cross-site iframe even where third-party cookies are blocked."""

from __future__ import annotations

import secrets

from itsdangerous import BadSignature, URLSafeTimedSerializer
from sqlalchemy import select, update

from ..storage import Database
from ..storage.database import now
from ..storage.schema import embed_links

PREFIX = "rde_"
MAX_TTL_S = 7 * 24 * 3600


class EmbedLinkError(ValueError):
    pass


def _serializer(secret_key: str) -> URLSafeTimedSerializer:
    return URLSafeTimedSerializer(secret_key, salt="robot-dashboard.embed")


def create(db: Database, secret_key: str, package: str, page: str, role: str, ttl_s: float,
           created_by: str) -> tuple[str, dict]:
    if not 60 <= ttl_s <= MAX_TTL_S:
        raise EmbedLinkError(f"lifetime must be between 60 s and {MAX_TTL_S} s")
    link_id = secrets.token_hex(8)
    t = now()
    row = dict(id=link_id, package=package, page=page, role=role, created_by=created_by,
               created_at=t, expires_at=t + ttl_s, revoked=False)
    with db.transaction() as conn:
        conn.execute(embed_links.insert().values(**row))
    grant = PREFIX + _serializer(secret_key).dumps({"id": link_id})
    return grant, row


def resolve(db: Database, secret_key: str, grant: str) -> dict | None:
    """The live link a grant refers to, or None when forged, expired or revoked."""
    if not grant.startswith(PREFIX) or len(grant) > 500:
        return None
    try:
        data = _serializer(secret_key).loads(grant[len(PREFIX):], max_age=MAX_TTL_S)
    except BadSignature:
        return None
    if not isinstance(data, dict) or not isinstance(data.get("id"), str):
        return None
    with db.transaction() as conn:
        row = conn.execute(select(embed_links).where(embed_links.c.id == data["id"])).mappings().first()
    if row is None or row["revoked"] or row["expires_at"] < now():
        return None
    return dict(row)


def list_links(db: Database) -> list[dict]:
    with db.transaction() as conn:
        return [dict(r) for r in conn.execute(select(embed_links).order_by(embed_links.c.created_at.desc())).mappings()]


def revoke(db: Database, link_id: str) -> None:
    with db.transaction() as conn:
        result = conn.execute(update(embed_links).where(embed_links.c.id == link_id).values(revoked=True))
    if result.rowcount == 0:
        raise EmbedLinkError(f"no embed link {link_id!r}")
