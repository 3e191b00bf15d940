"""Turning credentials into a ``Principal``: the session cookie (Flask-Login), an API token or
an embed grant (``Authorization: Bearer ...``, or ``?grant=`` on GET requests for ``<img>``
streams inside embeds)."""

from __future__ import annotations

from flask import g, request
from flask_login import LoginManager

from . import embed_links, roles, sessions, tokens
from .users import parse_scope
from .principal import Anonymous, Principal

login_manager = LoginManager()
login_manager.anonymous_user = Anonymous
login_manager.session_protection = None  # sessions are server-side rows; see auth/sessions.py


def _state():
    from ..state import state

    return state()


def _role_permissions(role: str) -> frozenset[str]:
    cache = g.setdefault("_role_permissions", {})
    if role not in cache:
        cache[role] = roles.permissions_of(_state().db, role)
    return cache[role]


def _intersect(a: frozenset[str], b: frozenset[str], universe: set[str]) -> frozenset[str]:
    expand = lambda s: frozenset(universe) if roles.ALL in s else s  # noqa: E731
    if roles.ALL in a and roles.ALL in b:
        return frozenset({roles.ALL})
    return expand(a) & expand(b)


def principal_for_session(sid: str) -> Principal | None:
    row = sessions.load(_state().db, sid)
    if row is None:
        return None
    return Principal(
        kind="session", name=row["name"], role=row["role"], display_name=row["display_name"],
        permissions=_role_permissions(row["role"]), user_id=row["user_id"], session_id=sid,
        auth_at=row["auth_at"], robots=parse_scope(row["user_robots"]),
    )


def principal_for_credential(credential: str) -> Principal | None:
    st = _state()
    universe = set(st.registry.permissions)
    if credential.startswith(tokens.PREFIX):
        row = tokens.resolve(st.db, credential)
        if row is None:
            return None
        perms = _intersect(_role_permissions(row["role"]), _role_permissions(row["user_role"]), universe)
        return Principal(kind="token", name=row["user"], role=row["role"], display_name=row["display_name"],
                         permissions=perms, user_id=row["user_id"], token_id=row["id"], credential=credential,
                         robots=parse_scope(row["user_robots"]))
    if credential.startswith(embed_links.PREFIX):
        link = embed_links.resolve(st.db, st.secret_key, credential)
        pkg = st.registry.packages.get(link["package"]) if link else None
        if link is None or pkg is None:
            return None
        # Narrow: the non-dangerous permissions of this package and of the packages it requires
        # (the Drive page shows the camera's view), within the link's role.
        scope = {owner.permission(p.verb)
                 for owner in [pkg, *(st.registry.packages.get(r) for r in pkg.manifest.requires)] if owner is not None
                 for p in owner.manifest.permissions if not p.dangerous}
        perms = _intersect(_role_permissions(link["role"]), frozenset(scope), universe) & scope
        return Principal(kind="embed", name=f"embed:{link['id']}", role=link["role"],
                         display_name=f"embed link {link['id']}", permissions=frozenset(perms), embed=link,
                         credential=credential)
    return None


def bearer_credential() -> str | None:
    header = request.headers.get("Authorization", "")
    if header.startswith("Bearer "):
        return header[7:].strip()
    if request.method == "GET" and "grant" in request.args:
        return request.args.get("grant")
    return request.cookies.get("rd_embed")  # set by embed pages served over HTTPS


@login_manager.user_loader
def _load_user(sid: str):
    return principal_for_session(sid)


@login_manager.request_loader
def _load_from_request(_request):
    credential = bearer_credential()
    return principal_for_credential(credential) if credential else None
