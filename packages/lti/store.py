"""The package's tables and plain reads and writes of them: registered platforms, the one-time
login states, launches, and the one-time codes that hand a launch to another window or back to
the course (deep linking). Rules live in launch.py and views.py; this module only stores."""

from __future__ import annotations

import json
import secrets
import time
from typing import Any

from sqlalchemy import text

from dashboard.api import Migration


def _create(conn) -> None:
    conn.execute(text(
        "CREATE TABLE lti_platforms (id INTEGER PRIMARY KEY AUTOINCREMENT, issuer TEXT NOT NULL, "
        "client_id TEXT NOT NULL, deployment_ids TEXT NOT NULL, auth_login_url TEXT NOT NULL, "
        "auth_token_url TEXT NOT NULL, jwks_url TEXT NOT NULL, learner_role TEXT NOT NULL, "
        "created_at REAL NOT NULL, UNIQUE (issuer, client_id))"))
    # state and nonce of one OIDC login; used once, within a few minutes
    conn.execute(text(
        "CREATE TABLE lti_logins (state TEXT PRIMARY KEY, nonce TEXT NOT NULL UNIQUE, platform_id INTEGER NOT NULL, "
        "expires_at REAL NOT NULL, used INTEGER NOT NULL DEFAULT 0)"))
    conn.execute(text(
        "CREATE TABLE lti_launches (id TEXT PRIMARY KEY, platform_id INTEGER NOT NULL, user TEXT NOT NULL, "
        "sub TEXT NOT NULL, exercise TEXT NOT NULL, ags TEXT NOT NULL DEFAULT '{}', created_at REAL NOT NULL, "
        "score REAL, graded_at REAL, grade_error TEXT)"))
    # one-time codes: "window" (open the exercise in a new window), "deep_link" (return a pick)
    conn.execute(text(
        "CREATE TABLE lti_codes (code TEXT PRIMARY KEY, kind TEXT NOT NULL, data TEXT NOT NULL, "
        "expires_at REAL NOT NULL, used INTEGER NOT NULL DEFAULT 0)"))


def _login_binding(conn) -> None:
    # how a login is bound to the browser that started it ("cookie" or "storage", see binding.py),
    # and the initiation's parameters (to start it again in a new window)
    conn.execute(text("ALTER TABLE lti_logins ADD COLUMN binding TEXT NOT NULL DEFAULT 'cookie'"))
    conn.execute(text("ALTER TABLE lti_logins ADD COLUMN params TEXT NOT NULL DEFAULT '{}'"))


MIGRATIONS = [Migration(1, "platforms, logins, launches, one-time codes", _create),
              Migration(2, "a login's browser binding and initiation parameters", _login_binding)]

PLATFORM_FIELDS = ("id", "issuer", "client_id", "deployment_ids", "auth_login_url", "auth_token_url",
                   "jwks_url", "learner_role", "created_at")


def _platform(row) -> dict[str, Any]:
    data = dict(row)
    data["deployment_ids"] = json.loads(data["deployment_ids"])
    return data


class Store:
    def __init__(self, db, clock=time.time):
        self.db, self.clock = db, clock

    # -- platforms ------------------------------------------------------------------------------
    def add_platform(self, issuer: str, client_id: str, deployment_ids: list[str], auth_login_url: str,
                     auth_token_url: str, jwks_url: str, learner_role: str) -> dict[str, Any]:
        with self.db.transaction() as conn:
            pid = conn.execute(text(
                "INSERT INTO lti_platforms (issuer, client_id, deployment_ids, auth_login_url, auth_token_url, "
                "jwks_url, learner_role, created_at) VALUES (:i, :c, :d, :l, :t, :j, :r, :at)"),
                {"i": issuer, "c": client_id, "d": json.dumps(deployment_ids), "l": auth_login_url,
                 "t": auth_token_url, "j": jwks_url, "r": learner_role, "at": self.clock()}).lastrowid
        return self.platform(pid)

    def update_platform(self, pid: int, **values) -> dict[str, Any]:
        if "deployment_ids" in values:
            values["deployment_ids"] = json.dumps(values["deployment_ids"])
        sets = ", ".join(f"{k} = :{k}" for k in values if k in PLATFORM_FIELDS and k != "id")
        with self.db.transaction() as conn:
            conn.execute(text(f"UPDATE lti_platforms SET {sets} WHERE id = :id"), {**values, "id": pid})
        return self.platform(pid)

    def remove_platform(self, pid: int) -> bool:
        with self.db.transaction() as conn:
            return conn.execute(text("DELETE FROM lti_platforms WHERE id = :id"), {"id": pid}).rowcount > 0

    def platform(self, pid: int) -> dict[str, Any] | None:
        with self.db.read() as conn:
            row = conn.execute(text("SELECT * FROM lti_platforms WHERE id = :id"), {"id": pid}).mappings().first()
        return _platform(row) if row else None

    def platforms_of(self, issuer: str) -> list[dict[str, Any]]:
        with self.db.read() as conn:
            rows = conn.execute(text("SELECT * FROM lti_platforms WHERE issuer = :i ORDER BY id"),
                                {"i": issuer}).mappings()
            return [_platform(r) for r in rows]

    def platforms(self) -> list[dict[str, Any]]:
        with self.db.read() as conn:
            return [_platform(r) for r in conn.execute(text("SELECT * FROM lti_platforms ORDER BY id")).mappings()]

    # -- OIDC logins ----------------------------------------------------------------------------
    def new_login(self, platform_id: int, ttl_s: float, binding: str, params: dict) -> tuple[str, str]:
        state, nonce = secrets.token_urlsafe(32), secrets.token_urlsafe(32)
        now = self.clock()
        with self.db.transaction() as conn:
            conn.execute(text("DELETE FROM lti_logins WHERE expires_at < :now"), {"now": now - 3600})
            conn.execute(text(
                "INSERT INTO lti_logins (state, nonce, platform_id, expires_at, binding, params) "
                "VALUES (:s, :n, :p, :e, :b, :q)"),
                {"s": state, "n": nonce, "p": platform_id, "e": now + ttl_s, "b": binding, "q": json.dumps(params)})
        return state, nonce

    def use_login(self, state: str) -> dict[str, Any] | None:
        """The login ``state`` belongs to, marked used; None if unknown, used or expired."""
        with self.db.transaction() as conn:
            taken = conn.execute(text(
                "UPDATE lti_logins SET used = 1 WHERE state = :s AND used = 0 AND expires_at >= :now"),
                                 {"s": state, "now": self.clock()}).rowcount
            if not taken:
                return None
            row = conn.execute(text("SELECT * FROM lti_logins WHERE state = :s"), {"s": state}).mappings().first()
        data = dict(row)
        data["params"] = json.loads(data["params"])
        return data

    # -- launches -------------------------------------------------------------------------------
    def add_launch(self, platform_id: int, user: str, sub: str, exercise: str, ags: dict) -> str:
        launch_id = secrets.token_hex(12)
        with self.db.transaction() as conn:
            conn.execute(text(
                "INSERT INTO lti_launches (id, platform_id, user, sub, exercise, ags, created_at) "
                "VALUES (:id, :p, :u, :s, :e, :a, :at)"),
                {"id": launch_id, "p": platform_id, "u": user, "s": sub, "e": exercise, "a": json.dumps(ags),
                 "at": self.clock()})
        return launch_id

    def launch(self, launch_id: str) -> dict[str, Any] | None:
        with self.db.read() as conn:
            row = conn.execute(text("SELECT * FROM lti_launches WHERE id = :id"), {"id": launch_id}).mappings().first()
        if row is None:
            return None
        data = dict(row)
        data["ags"] = json.loads(data["ags"])
        return data

    def learner_platform_ids(self, user: str) -> list[int]:
        """The platforms whose launches made ``user`` (a learner account is one platform's)."""
        with self.db.read() as conn:
            return list(conn.execute(text('SELECT DISTINCT platform_id FROM lti_launches WHERE "user" = :u'),
                                     {"u": user}).scalars())

    def record_grade(self, launch_id: str, score: float | None, error: str | None) -> None:
        with self.db.transaction() as conn:
            conn.execute(text("UPDATE lti_launches SET score = :s, graded_at = :at, grade_error = :e WHERE id = :id"),
                         {"s": score, "at": self.clock(), "e": error, "id": launch_id})

    # -- one-time codes -------------------------------------------------------------------------
    def new_code(self, kind: str, data: dict, ttl_s: float) -> str:
        code = secrets.token_urlsafe(32)
        now = self.clock()
        with self.db.transaction() as conn:
            conn.execute(text("DELETE FROM lti_codes WHERE expires_at < :now"), {"now": now - 3600})
            conn.execute(text("INSERT INTO lti_codes (code, kind, data, expires_at) VALUES (:c, :k, :d, :e)"),
                         {"c": code, "k": kind, "d": json.dumps(data), "e": now + ttl_s})
        return code

    def use_code(self, code: str, kind: str) -> dict[str, Any] | None:
        with self.db.transaction() as conn:
            taken = conn.execute(text(
                "UPDATE lti_codes SET used = 1 WHERE code = :c AND kind = :k AND used = 0 AND expires_at >= :now"),
                {"c": code, "k": kind, "now": self.clock()}).rowcount
            if not taken:
                return None
            row = conn.execute(text("SELECT data FROM lti_codes WHERE code = :c"), {"c": code}).first()
        return json.loads(row[0])
