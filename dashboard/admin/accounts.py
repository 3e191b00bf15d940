"""Users, roles and API tokens, and the rules that decide who may do what with them.

Each function that depends on who asks takes ``by``: the principal acting (a request's or
event's ``current_principal``). The audit log names ``by`` for every change.
"""

from __future__ import annotations

from typing import Any

from ..auth import audit, roles, tokens, users
from ..auth.permissions import check, check_recent_login
from ..errors import Conflict, Forbidden, Invalid, NotFound
from ..state import state


def _db():
    return state().db


def record(by, action: str, target: str = "", *, ok: bool = True, **detail) -> None:
    """Add an audit log entry as ``by`` (with the request's client address, if any)."""
    from flask import has_request_context, request

    ip = (request.remote_addr or "") if has_request_context() else ""
    audit.record(_db(), getattr(by, "name", "system"), action, target, ok=ok, ip=ip, **detail)


def recent_audit(limit: int = 200, action: str | None = None) -> list[dict[str, Any]]:
    return audit.recent(_db(), limit, action)


# -- users ------------------------------------------------------------------------------------

def list_users() -> list[dict]:
    return users.list_users(_db())


def find_user(name: str) -> dict | None:
    return users.get_user(_db(), name)


def get_user(name: str) -> dict:
    user = users.get_user(_db(), name)
    if user is None:
        raise NotFound(f"user {name!r} not found")
    return user


def add_user(by, name: str, password: str, role: str, display_name: str = "") -> dict:
    db = _db()
    if users.get_user(db, name) is not None:
        raise Conflict(f"user {name!r} already exists", code="invalid_user")
    try:
        user = users.create_user(db, name, password, role, display_name)
    except users.UserError as exc:
        raise Invalid(str(exc), code="invalid_user") from exc
    record(by, "user_add", name, role=role)
    return user


def change_user(by, name: str, *, role: str | None = None, display_name: str | None = None,
                password: str | None = None) -> dict:
    db = _db()
    before = get_user(name)
    try:
        if role is not None and role != before["role"]:
            users.set_role(db, name, role)
            record(by, "role_change", name, old=before["role"], new=role)
        if display_name is not None:
            users.set_display_name(db, name, display_name)
        if password is not None:
            users.set_password(db, name, password)
            record(by, "password_reset", name)
    except users.UserError as exc:
        raise Invalid(str(exc), code="invalid_user") from exc
    return get_user(name)


def remove_user(by, name: str) -> None:
    get_user(name)
    try:
        users.remove_user(_db(), name)
    except users.UserError as exc:  # the last admin stays
        raise Conflict(str(exc)) from exc
    record(by, "user_remove", name)


def change_own_password(by, current_password: str, new_password: str) -> None:
    """Only a logged-in user changes their own password, knowing the current one."""
    db = _db()
    if by.kind != "session":
        raise Forbidden("only a logged-in user can change their password")
    if users.authenticate(db, by.name, current_password) is None:
        record(by, "password_change", by.name, ok=False)
        raise Forbidden("the current password is wrong", code="wrong_password")
    try:
        users.set_password(db, by.name, new_password)
    except users.UserError as exc:
        raise Invalid(str(exc), code="invalid_password") from exc
    record(by, "password_change", by.name)


# -- roles and permissions ----------------------------------------------------------------------

def list_roles() -> list[dict]:
    return roles.list_roles(_db())


def get_role(name: str) -> dict:
    found = next((r for r in list_roles() if r["name"] == name), None)
    if found is None:
        raise NotFound(f"role {name!r} not found")
    return found


def create_role(by, name: str, description: str = "") -> dict:
    try:
        roles.create_role(_db(), name, description)
    except roles.RoleError as exc:
        raise Invalid(str(exc), code="invalid_role") from exc
    record(by, "role_create", name)
    return get_role(name)


def set_role_permissions(by, name: str, permissions: list[str]) -> dict:
    get_role(name)
    try:
        roles.set_permissions(_db(), name, permissions, set(state().registry.permissions))
    except roles.RoleError as exc:
        raise Invalid(str(exc), code="invalid_role") from exc
    record(by, "role_permissions", name, permissions=sorted(permissions))
    return get_role(name)


def delete_role(by, name: str) -> None:
    get_role(name)
    try:
        roles.delete_role(_db(), name)
    except roles.RoleError as exc:  # builtin, or still assigned
        raise Conflict(str(exc)) from exc
    record(by, "role_delete", name)


def permission_catalogue() -> list[dict]:
    """Every permission the active packages declare: name, package, description, dangerous."""
    return [{"name": name, "package": pkg.id, "description": p.description, "dangerous": p.dangerous}
            for name, (pkg, p) in sorted(state().registry.permissions.items())]


def effective_permissions(by) -> list[str]:
    """What ``by`` may do, with "everything" spelled out."""
    return sorted(state().registry.permissions) if roles.ALL in by.permissions else sorted(by.permissions)


def role_exists(name: str) -> bool:
    return roles.role_exists(_db(), name)


# -- API tokens -------------------------------------------------------------------------------

MANAGE_TOKENS, ADMIN_VIEW = "core.manage_tokens", "core.admin_view"


def list_tokens(by, everyone: bool = False) -> list[dict]:
    """``by``'s own tokens; everyone's needs core.admin_view."""
    if everyone and not by.can(ADMIN_VIEW):
        raise Forbidden(f"listing everyone's tokens needs {ADMIN_VIEW}")
    return tokens.list_tokens(_db(), None if everyone else by.user_id)


def create_token(by, *, owner: str | None = None, role: str | None = None, name: str = "",
                 ttl_s: float | None = None) -> tuple[str, dict]:
    """A token for ``owner`` (default: ``by``). Another user's needs core.manage_tokens; the
    role must exist and carry nothing ``by`` may not do; a browser session must have logged in
    recently, since the token outlives that login. Returns (secret, info)."""
    db = _db()
    check_recent_login(by)
    owner_row = get_user(owner) if owner else users.get_user(db, by.name)
    if owner_row is None:
        raise Forbidden("this principal cannot own tokens")
    if owner_row["name"] != by.name:
        check(MANAGE_TOKENS, by)
    role = role or owner_row["role"]
    if not roles.role_exists(db, role):
        raise Invalid(f"no role {role!r}", code="invalid_role")
    missing = tokens.beyond(by, db, role)
    if missing:
        raise Forbidden(f"a token cannot carry more than you may do; role {role!r} needs {', '.join(missing)}")
    try:
        secret, info = tokens.create(db, owner_row["id"], role, name, ttl_s)
    except tokens.TokenError as exc:
        raise Invalid(str(exc), code="invalid_token") from exc
    record(by, "token_create", info["id"], owner=owner_row["name"], role=role)
    return secret, info


def revoke_token(by, token_id: str) -> None:
    """``by``'s own token, or anyone's with core.manage_tokens."""
    db = _db()
    info = tokens.get(db, token_id)
    if info is None:
        raise NotFound(f"token {token_id!r} not found")
    if info["user_id"] != by.user_id:
        check(MANAGE_TOKENS, by)
    try:
        tokens.revoke(db, token_id)
    except tokens.TokenError as exc:  # already revoked
        raise Conflict(str(exc)) from exc
    record(by, "token_revoke", token_id, owner=info["user"])
