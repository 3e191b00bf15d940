"""Roles are named permission sets. Builtin: viewer, operator, developer, admin.

Admin always holds every permission (so nobody can lock the admins out); the other roles'
sets are editable. A package's permission declares which roles get it by default; those grants
are applied once, when the permission is first seen, so an admin's later removal sticks.
"""

from __future__ import annotations

import re
from typing import Iterable

from sqlalchemy import bindparam, delete, insert, select

from ..storage import Database
from ..storage.schema import permission_seeds, role_permissions, roles, users

ADMIN = "admin"
ALL = "*"
BUILTIN_ROLES = {
    "viewer": "Watch cameras and diagnostics",
    "operator": "Drive robots and run experiments",
    "developer": "Use the IDE, the desktop and code",
    ADMIN: "Everything, including users, packages and settings",
}
ROLE_NAME = re.compile(r"^[a-z][a-z0-9_-]{1,31}$")


class RoleError(ValueError):
    pass


def ensure_builtin_roles(db: Database) -> None:
    with db.transaction() as conn:
        have = set(conn.execute(select(roles.c.name)).scalars())
        for name, description in BUILTIN_ROLES.items():
            if name not in have:
                conn.execute(insert(roles).values(name=name, description=description, builtin=True))
        if not conn.execute(select(role_permissions).where(role_permissions.c.role == ADMIN)).first():
            conn.execute(insert(role_permissions).values(role=ADMIN, permission=ALL))


def seed_default_grants(db: Database, defaults: dict[str, Iterable[str]]) -> None:
    """``defaults`` maps a permission to the roles that get it when it is first seen."""
    with db.transaction() as conn:
        seeded = set(conn.execute(select(permission_seeds.c.permission)).scalars())
        known = set(conn.execute(select(roles.c.name)).scalars())
        for permission, granted in defaults.items():
            if permission in seeded:
                continue
            for role in set(granted) & known - {ADMIN}:
                conn.execute(insert(role_permissions).values(role=role, permission=permission))
            conn.execute(insert(permission_seeds).values(permission=permission))


def list_roles(db: Database) -> list[dict]:
    with db.transaction() as conn:
        rows = conn.execute(select(roles).order_by(roles.c.name)).mappings().all()
        perms = conn.execute(select(role_permissions)).all()
    by_role: dict[str, list[str]] = {}
    for role, perm in perms:
        by_role.setdefault(role, []).append(perm)
    return [{**dict(r), "permissions": sorted(by_role.get(r["name"], []))} for r in rows]


def role_exists(db: Database, name: str) -> bool:
    with db.transaction() as conn:
        return conn.execute(select(roles.c.name).where(roles.c.name == name)).first() is not None


_PERMISSIONS_OF = select(role_permissions.c.permission).where(role_permissions.c.role == bindparam("role"))


def permissions_of(db: Database, role: str) -> frozenset[str]:
    with db.read() as conn:
        return frozenset(conn.execute(_PERMISSIONS_OF, {"role": role}).scalars())


def create_role(db: Database, name: str, description: str = "") -> None:
    if not ROLE_NAME.match(name):
        raise RoleError("role names are 2-32 lowercase letters, digits, '-' or '_'")
    if role_exists(db, name):
        raise RoleError(f"role {name!r} already exists")
    with db.transaction() as conn:
        conn.execute(insert(roles).values(name=name, description=description[:256], builtin=False))


def set_permissions(db: Database, role: str, permissions: Iterable[str], known: set[str]) -> None:
    if role == ADMIN:
        raise RoleError("the admin role always holds every permission")
    if not role_exists(db, role):
        raise RoleError(f"no role {role!r}")
    wanted = set(permissions)
    unknown = wanted - known
    if unknown:
        raise RoleError(f"unknown permissions: {', '.join(sorted(unknown))}")
    with db.transaction() as conn:
        conn.execute(delete(role_permissions).where(role_permissions.c.role == role))
        for perm in sorted(wanted):
            conn.execute(insert(role_permissions).values(role=role, permission=perm))


def delete_role(db: Database, name: str) -> None:
    with db.transaction() as conn:
        row = conn.execute(select(roles).where(roles.c.name == name)).mappings().first()
        if row is None:
            raise RoleError(f"no role {name!r}")
        if row["builtin"]:
            raise RoleError("builtin roles cannot be removed")
        if conn.execute(select(users.c.id).where(users.c.role == name)).first():
            raise RoleError(f"role {name!r} is still assigned to users")
        conn.execute(delete(roles).where(roles.c.name == name))
