"""User accounts. Names are short identifiers; display names are free text (always escaped)."""

from __future__ import annotations

import json
import re
from typing import Any

from sqlalchemy import delete, func, insert, select, update

from ..storage import Database
from ..storage.database import now
from ..storage.schema import robot_scopes, sessions, users
from . import passwords, roles

USER_NAME = re.compile(r"^[A-Za-z0-9][A-Za-z0-9_.-]{0,63}$")


class UserError(ValueError):
    pass


def _public(row) -> dict[str, Any] | None:
    if row is None:
        return None
    data = dict(row)
    data.pop("password_hash", None)
    return data


def validate_name(name: str) -> str:
    if not isinstance(name, str) or not USER_NAME.match(name):
        raise UserError("user names are 1-64 letters, digits, '.', '-' or '_' (starting with a letter or digit)")
    return name


def check_new_account(name: str, password: str) -> None:
    """Raise ``UserError`` if this name or password could not make an account (before using up
    something single-use for it, like the setup link)."""
    validate_name(name)
    try:
        passwords.check_policy(password, (name,))
    except passwords.PasswordPolicyError as exc:
        raise UserError(str(exc)) from exc


def _check_name_and_role(db: Database, name: str, role: str) -> None:
    validate_name(name)
    if not roles.role_exists(db, role):
        raise UserError(f"no role {role!r}")


def _insert_user(db: Database, name: str, role: str, display_name: str, password_hash: str) -> dict:
    with db.transaction() as conn:
        if conn.execute(select(users.c.id).where(users.c.name == name)).first():
            raise UserError(f"user {name!r} already exists")
        conn.execute(insert(users).values(
            name=name, display_name=(display_name or "")[:128], password_hash=password_hash,
            role=role, created_at=now(),
        ))
    return get_user(db, name)


def create_user(db: Database, name: str, password: str, role: str, display_name: str = "") -> dict:
    _check_name_and_role(db, name, role)
    try:
        password_hash = passwords.hash_password(password, (name,))
    except passwords.PasswordPolicyError as exc:
        raise UserError(str(exc)) from exc
    return _insert_user(db, name, role, display_name, password_hash)


def get_user(db: Database, name: str) -> dict | None:
    with db.transaction() as conn:
        return _public(conn.execute(select(users).where(users.c.name == name)).mappings().first())


def get_user_by_id(db: Database, user_id: int) -> dict | None:
    with db.transaction() as conn:
        return _public(conn.execute(select(users).where(users.c.id == user_id)).mappings().first())


def list_users(db: Database) -> list[dict]:
    with db.transaction() as conn:
        return [_public(r) for r in conn.execute(select(users).order_by(users.c.name)).mappings()]


def count_admins(db: Database) -> int:
    with db.transaction() as conn:
        return conn.execute(select(func.count()).select_from(users).where(users.c.role == roles.ADMIN)).scalar_one()


def authenticate(db: Database, name: str, password: str) -> dict | None:
    with db.transaction() as conn:
        row = conn.execute(select(users).where(users.c.name == name)).mappings().first()
    ok = passwords.verify_password(row["password_hash"] if row else None, password)
    return _public(row) if ok else None


def _require(db: Database, name: str) -> dict:
    user = get_user(db, name)
    if user is None:
        raise UserError(f"no user {name!r}")
    return user


def set_role(db: Database, name: str, role: str) -> dict:
    user = _require(db, name)
    if not roles.role_exists(db, role):
        raise UserError(f"no role {role!r}")
    if user["role"] == roles.ADMIN and role != roles.ADMIN and count_admins(db) <= 1:
        raise UserError("cannot demote the last admin")
    with db.transaction() as conn:
        conn.execute(update(users).where(users.c.name == name).values(role=role))
    return _require(db, name)


def set_display_name(db: Database, name: str, display_name: str) -> dict:
    _require(db, name)
    with db.transaction() as conn:
        conn.execute(update(users).where(users.c.name == name).values(display_name=display_name[:128]))
    return _require(db, name)


def set_password(db: Database, name: str, password: str) -> None:
    """Changing a password ends every session of that user."""
    user = _require(db, name)
    try:
        password_hash = passwords.hash_password(password, (name,))
    except passwords.PasswordPolicyError as exc:
        raise UserError(str(exc)) from exc
    with db.transaction() as conn:
        conn.execute(update(users).where(users.c.id == user["id"]).values(password_hash=password_hash))
        conn.execute(update(sessions).where(sessions.c.user_id == user["id"]).values(revoked=True))


def remove_user(db: Database, name: str) -> None:
    user = _require(db, name)
    if user["role"] == roles.ADMIN and count_admins(db) <= 1:
        raise UserError("cannot remove the last admin")
    with db.transaction() as conn:
        conn.execute(delete(robot_scopes).where(robot_scopes.c.user_id == user["id"]))  # a later id gets none
        conn.execute(delete(users).where(users.c.id == user["id"]))


NO_PASSWORD = "!"  # never a valid hash: the account exists but cannot log in with a password


def create_external_user(db: Database, name: str, role: str, display_name: str = "") -> dict:
    """An account whose person is authenticated elsewhere (an LTI platform): no password."""
    _check_name_and_role(db, name, role)
    return _insert_user(db, name, role, display_name, NO_PASSWORD)


def is_external(db: Database, name: str) -> bool:
    with db.transaction() as conn:
        found = conn.execute(select(users.c.password_hash).where(users.c.name == name)).first()
    return found is not None and found[0] == NO_PASSWORD


# -- robot scopes: the robots an account may see and use (None: every robot) -------------------
ROBOT_NAME = re.compile(r"^[A-Za-z0-9_][A-Za-z0-9_.:/-]{0,127}$")  # a link's name, or its address before it answers
MAX_SCOPE = 64


def parse_scope(stored: str | None) -> frozenset[str] | None:
    """A stored scope (the JSON list of ``robot_scopes.robots``) as a set; no row: None."""
    if stored is None:
        return None
    try:
        names = json.loads(stored)
    except ValueError:
        return frozenset()  # unreadable: no robot, never every robot
    return frozenset(n for n in names if isinstance(n, str)) if isinstance(names, list) else frozenset()


def robot_scope(db: Database, name: str) -> frozenset[str] | None:
    user = _require(db, name)
    with db.read() as conn:
        row = conn.execute(select(robot_scopes.c.robots).where(robot_scopes.c.user_id == user["id"])).first()
    return parse_scope(row[0] if row else None)


def set_robot_scope(db: Database, name: str, robots: list[str] | None) -> frozenset[str] | None:
    """Limit the account to ``robots`` (names; an empty list: none), or lift the limit (None)."""
    user = _require(db, name)
    if robots is not None:
        robots = sorted(set(robots))
        if len(robots) > MAX_SCOPE or not all(isinstance(r, str) and ROBOT_NAME.match(r) for r in robots):
            raise UserError(f"a robot scope is at most {MAX_SCOPE} robot names")
    with db.transaction() as conn:
        conn.execute(delete(robot_scopes).where(robot_scopes.c.user_id == user["id"]))
        if robots is not None:
            conn.execute(insert(robot_scopes).values(user_id=user["id"], robots=json.dumps(robots)))
    return None if robots is None else frozenset(robots)
