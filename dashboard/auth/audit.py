"""The audit log of security-relevant actions (logins, role changes, tokens, settings...)."""

from __future__ import annotations

import json
import logging
from typing import Any

from sqlalchemy import select

from ..storage import Database
from ..storage.database import now
from ..storage.schema import audit_log

log = logging.getLogger("dashboard.audit")


def record(db: Database, actor: str, action: str, target: str = "", *, ok: bool = True,
           ip: str = "", **detail: Any) -> None:
    log.info("audit %s %s %s ok=%s %s", actor, action, target, ok, detail or "")
    with db.transaction() as conn:
        conn.execute(audit_log.insert().values(
            at=now(), actor=actor[:128], action=action[:64], target=target[:256], ok=ok,
            ip=ip[:64], detail=json.dumps(detail, default=str)[:4000],
        ))


def recent(db: Database, limit: int = 200, action: str | None = None) -> list[dict[str, Any]]:
    query = select(audit_log).order_by(audit_log.c.id.desc()).limit(limit)
    if action:
        query = query.where(audit_log.c.action == action)
    with db.transaction() as conn:
        rows = conn.execute(query).mappings().all()
    return [{**dict(r), "detail": json.loads(r["detail"] or "{}")} for r in rows]
