"""REST API of the core package, under /api/core/ (documented in /api/openapi.json)."""

from __future__ import annotations

import platform
import sys
from typing import Any

from flask import request, url_for
from pydantic import BaseModel, Field

from dashboard import __version__
from dashboard.api import ApiBlueprint, ApiError, ApiModel, current_principal, not_found
from dashboard.auth import audit, embed_links, roles, tokens, users
from dashboard.cms.settings import set_package_enabled, update_package_settings
from dashboard.state import state
from dashboard.web.public_url import external_url


# -- models ------------------------------------------------------------------------------------

class Version(BaseModel):
    version: str
    python: str
    platform: str


class Me(BaseModel):
    name: str
    display_name: str
    role: str | None
    kind: str
    permissions: list[str]


class User(BaseModel):
    id: int
    name: str
    display_name: str
    role: str
    created_at: float


class NewUser(ApiModel):
    name: str = Field(max_length=64)
    password: str = Field(max_length=1024)
    role: str = Field(max_length=64)
    display_name: str = Field("", max_length=128)


class UserChange(ApiModel):
    role: str | None = Field(None, max_length=64)
    display_name: str | None = Field(None, max_length=128)
    password: str | None = Field(None, max_length=1024)


class PasswordChange(ApiModel):
    current_password: str = Field(max_length=1024)
    new_password: str = Field(max_length=1024)


class Role(BaseModel):
    name: str
    description: str
    builtin: bool
    permissions: list[str]


class NewRole(ApiModel):
    name: str = Field(max_length=32)
    description: str = Field("", max_length=256)


class RolePermissions(ApiModel):
    permissions: list[str] = Field(max_length=500)


class PermissionInfo(BaseModel):
    name: str
    package: str
    description: str
    dangerous: bool


class Token(BaseModel):
    id: str
    name: str
    role: str
    user: str
    created_at: float
    expires_at: float | None
    last_used_at: float | None
    revoked_at: float | None


class NewToken(ApiModel):
    name: str = Field("", max_length=128)
    role: str | None = Field(None, max_length=64, description="Default: the owner's role")
    user: str | None = Field(None, max_length=64, description="Owner; other users need core.manage_tokens")
    expires_in_days: float | None = Field(None, gt=0, le=3650)


class CreatedToken(BaseModel):
    token: str = Field(description="Shown once; store it now")
    info: Token


class TokenQuery(ApiModel):
    all: bool = False


class PackageInfo(BaseModel):
    id: str
    name: str
    version: str
    description: str
    source: str
    state: str
    error: str | None
    permissions: list[str]
    pages: list[str]
    conditions: list[str]
    has_settings: bool


class PackageState(BaseModel):
    id: str
    state: str
    restart_required: bool


class PackageSettings(BaseModel):
    package: str
    values: dict[str, Any]
    schema_: dict[str, Any] = Field(alias="schema", serialization_alias="schema")


class AuditEntry(BaseModel):
    id: int
    at: float
    actor: str
    action: str
    target: str
    ok: bool
    ip: str
    detail: dict[str, Any]


class AuditQuery(ApiModel):
    limit: int = Field(200, ge=1, le=5000)
    action: str | None = Field(None, max_length=64)


class NewEmbedLink(ApiModel):
    package: str = Field(max_length=64)
    page: str = Field(max_length=64)
    role: str = Field("viewer", max_length=64)
    ttl_minutes: float = Field(60, ge=1, le=7 * 24 * 60)


class EmbedLink(BaseModel):
    id: str
    package: str
    page: str
    role: str
    created_by: str
    created_at: float
    expires_at: float
    revoked: bool


class CreatedEmbedLink(BaseModel):
    url: str = Field(description="Put this in the course page's iframe src")
    grant: str
    link: EmbedLink


# -- helpers -----------------------------------------------------------------------------------

def _ip() -> str:
    return request.remote_addr or ""


def _audit(action: str, target: str = "", ok: bool = True, **detail) -> None:
    audit.record(state().db, current_principal.name, action, target, ok=ok, ip=_ip(), **detail)


def permission_catalogue(st) -> list[PermissionInfo]:
    return [PermissionInfo(name=name, package=pkg.id, description=p.description, dangerous=p.dangerous)
            for name, (pkg, p) in sorted(st.registry.permissions.items())]


def settings_forms(st) -> list[dict]:
    forms = []
    for pkg in st.registry.active():
        if pkg.settings_model is None:
            continue
        forms.append({"package": pkg, "schema": pkg.settings_model.model_json_schema(),
                      "values": pkg.settings.model_dump(mode="json") if pkg.settings else {}})
    return forms


def embeddable_pages(st) -> list[tuple[str, str, str]]:
    return [(pkg.id, page.id, f"{pkg.manifest.name} / {page.title}")
            for pkg in st.registry.active() for page in pkg.manifest.pages if page.embeddable]


def _user_or_404(name: str) -> dict:
    user = users.get_user(state().db, name)
    if user is None:
        raise not_found(f"user {name!r}")
    return user


def _role_must_exist(role: str) -> None:
    """Tokens act with their role intersected with the owner's current role (see auth/tokens.py)."""
    if not roles.role_exists(state().db, role):
        raise ApiError(422, "invalid_role", f"no role {role!r}")


# -- blueprint ---------------------------------------------------------------------------------

def create_blueprint(package) -> ApiBlueprint:
    api = ApiBlueprint("core", __name__)
    P = package.permission

    @api.get("/version", permission=P("view"), response=Version, summary="Dashboard version")
    def version():
        return Version(version=__version__, python=sys.version.split()[0], platform=platform.platform())

    @api.get("/me", permission=P("view"), response=Me, summary="Who am I, and what may I do")
    def me():
        p = current_principal
        perms = sorted(state().registry.permissions) if roles.ALL in p.permissions else sorted(p.permissions)
        return Me(name=p.name, display_name=p.display_name, role=p.role, kind=p.kind, permissions=perms)

    @api.put("/me/password", permission=P("view"), body=PasswordChange, status=204,
             summary="Change my own password (ends my other sessions)")
    def change_my_password(body: PasswordChange):
        st = state()
        if current_principal.kind != "session":
            raise ApiError(403, "forbidden", "only a logged-in user can change their password")
        if users.authenticate(st.db, current_principal.name, body.current_password) is None:
            _audit("password_change", current_principal.name, ok=False)
            raise ApiError(403, "wrong_password", "the current password is wrong")
        try:
            users.set_password(st.db, current_principal.name, body.new_password)
        except users.UserError as exc:
            raise ApiError(422, "invalid_password", str(exc)) from exc
        _audit("password_change", current_principal.name)
        return None, 204

    # users
    @api.get("/users", permission=P("admin_view"), response=list[User], summary="List users")
    def list_users():
        return users.list_users(state().db)

    @api.post("/users", permission=P("manage_users"), body=NewUser, response=User, status=201,
              summary="Add a user")
    def add_user(body: NewUser):
        try:
            user = users.create_user(state().db, body.name, body.password, body.role, body.display_name)
        except users.UserError as exc:
            raise ApiError(409 if "exists" in str(exc) else 422, "invalid_user", str(exc)) from exc
        _audit("user_add", body.name, role=body.role)
        return user, 201

    @api.patch("/users/<name>", permission=P("manage_users"), body=UserChange, response=User,
               summary="Change a user's role, display name or password")
    def change_user(name: str, body: UserChange):
        st = state()
        before = _user_or_404(name)
        try:
            if body.role is not None and body.role != before["role"]:
                users.set_role(st.db, name, body.role)
                _audit("role_change", name, old=before["role"], new=body.role)
            if body.display_name is not None:
                users.set_display_name(st.db, name, body.display_name)
            if body.password is not None:
                users.set_password(st.db, name, body.password)
                _audit("password_reset", name)
        except users.UserError as exc:
            raise ApiError(422, "invalid_user", str(exc)) from exc
        return users.get_user(st.db, name)

    @api.delete("/users/<name>", permission=P("manage_users"), status=204, summary="Remove a user")
    def remove_user(name: str):
        _user_or_404(name)
        try:
            users.remove_user(state().db, name)
        except users.UserError as exc:
            raise ApiError(409, "conflict", str(exc)) from exc
        _audit("user_remove", name)
        return None, 204

    # roles and permissions
    @api.get("/roles", permission=P("admin_view"), response=list[Role], summary="Roles and their permissions")
    def list_roles():
        return roles.list_roles(state().db)

    @api.post("/roles", permission=P("manage_roles"), body=NewRole, response=Role, status=201,
              summary="Create a role (with no permissions)")
    def create_role(body: NewRole):
        try:
            roles.create_role(state().db, body.name, body.description)
        except roles.RoleError as exc:
            raise ApiError(422, "invalid_role", str(exc)) from exc
        _audit("role_create", body.name)
        return next(r for r in roles.list_roles(state().db) if r["name"] == body.name), 201

    @api.put("/roles/<name>/permissions", permission=P("manage_roles"), body=RolePermissions,
             response=Role, summary="Replace the permission set of a role")
    def set_role_permissions(name: str, body: RolePermissions):
        st = state()
        try:
            roles.set_permissions(st.db, name, body.permissions, set(st.registry.permissions))
        except roles.RoleError as exc:
            status = 404 if str(exc).startswith("no role") else 422
            raise ApiError(status, "invalid_role", str(exc)) from exc
        _audit("role_permissions", name, permissions=sorted(body.permissions))
        return next(r for r in roles.list_roles(st.db) if r["name"] == name)

    @api.delete("/roles/<name>", permission=P("manage_roles"), status=204, summary="Remove a custom role")
    def delete_role(name: str):
        try:
            roles.delete_role(state().db, name)
        except roles.RoleError as exc:
            raise ApiError(404 if str(exc).startswith("no role") else 409, "conflict", str(exc)) from exc
        _audit("role_delete", name)
        return None, 204

    @api.get("/permissions", permission=P("admin_view"), response=list[PermissionInfo],
             summary="Every permission the installed packages declare")
    def list_permissions():
        return permission_catalogue(state())

    # API tokens
    @api.get("/tokens", permission=P("own_tokens"), query=TokenQuery, response=list[Token],
             summary="My API tokens (?all=true: everyone's, needs core.admin_view)")
    def list_tokens(query: TokenQuery):
        if query.all and not current_principal.can(P("admin_view")):
            raise ApiError(403, "forbidden", "listing everyone's tokens needs core.admin_view")
        return tokens.list_tokens(state().db, None if query.all else current_principal.user_id)

    @api.post("/tokens", permission=P("own_tokens"), body=NewToken, response=CreatedToken, status=201,
              summary="Create an API token; the secret is in the response only")
    def create_token(body: NewToken):
        from dashboard.auth.permissions import check, check_recent_login

        st = state()
        check_recent_login()  # a token outlives the login that made it, like a new password would
        owner = _user_or_404(body.user) if body.user else users.get_user(st.db, current_principal.name)
        if owner is None:
            raise ApiError(403, "forbidden", "this principal cannot own tokens")
        if owner["name"] != current_principal.name:
            check(P("manage_tokens"))
        role = body.role or owner["role"]
        _role_must_exist(role)
        missing = tokens.beyond(current_principal, st.db, role)
        if missing:
            raise ApiError(403, "forbidden", f"a token cannot carry more than you may do; role {role!r} "
                                             f"needs {', '.join(missing)}")
        ttl = body.expires_in_days * 86400 if body.expires_in_days else None
        secret, info = tokens.create(st.db, owner["id"], role, body.name, ttl)
        _audit("token_create", info["id"], owner=owner["name"], role=role)
        return CreatedToken(token=secret, info=Token(**info)), 201

    @api.delete("/tokens/<token_id>", permission=P("own_tokens"), status=204, summary="Revoke an API token")
    def revoke_token(token_id: str):
        from dashboard.auth.permissions import check

        st = state()
        info = tokens.get(st.db, token_id)
        if info is None:
            raise not_found(f"token {token_id!r}")
        if info["user_id"] != current_principal.user_id:
            check(P("manage_tokens"))
        try:
            tokens.revoke(st.db, token_id)
        except tokens.TokenError as exc:
            raise ApiError(409, "conflict", str(exc)) from exc
        _audit("token_revoke", token_id, owner=info["user"])
        return None, 204

    # packages and settings
    @api.get("/packages", permission=P("admin_view"), response=list[PackageInfo],
             summary="Every package found, with its state and error")
    def list_packages():
        return state().registry.all_described()

    @api.post("/packages/<pkg_id>/enable", permission=P("manage_packages"), response=PackageState,
              summary="Enable a package")
    def enable_package(pkg_id: str):
        result = set_package_enabled(state(), pkg_id, True)
        _audit("package_enable", pkg_id)
        return result

    @api.post("/packages/<pkg_id>/disable", permission=P("manage_packages"), response=PackageState,
              summary="Disable a package (its pages, API and channels stop at once)")
    def disable_package(pkg_id: str):
        result = set_package_enabled(state(), pkg_id, False)
        _audit("package_disable", pkg_id)
        return result

    @api.get("/settings/<pkg_id>", permission=P("admin_view"), response=PackageSettings,
             summary="A package's settings and their JSON schema")
    def get_settings(pkg_id: str):
        pkg = state().registry.packages.get(pkg_id)
        if pkg is None or pkg.settings_model is None or pkg.settings is None:
            raise not_found(f"settings of {pkg_id!r}")
        return {"package": pkg_id, "values": pkg.settings.model_dump(mode="json"),
                "schema": pkg.settings_model.model_json_schema()}

    @api.put("/settings/<pkg_id>", permission=P("manage_settings"), body=dict[str, Any],
             response=PackageSettings, summary="Replace a package's settings (validated by its model)")
    def put_settings(pkg_id: str, body: dict):
        model = update_package_settings(state(), pkg_id, body)
        _audit("settings_change", pkg_id, keys=sorted(body))
        pkg = state().registry.packages[pkg_id]
        return {"package": pkg_id, "values": model.model_dump(mode="json"),
                "schema": pkg.settings_model.model_json_schema()}

    # audit log
    @api.get("/audit", permission=P("admin_view"), query=AuditQuery, response=list[AuditEntry],
             summary="Recent security-relevant actions, newest first")
    def audit_log(query: AuditQuery):
        return audit.recent(state().db, query.limit, query.action)

    # embed links
    @api.get("/embed-links", permission=P("admin_view"), response=list[EmbedLink], summary="Embed links")
    def list_embed_links():
        return embed_links.list_links(state().db)

    @api.post("/embed-links", permission=P("create_embeds"), body=NewEmbedLink, response=CreatedEmbedLink,
              status=201, summary="Create a signed, short-lived link to one embeddable page")
    def create_embed_link(body: NewEmbedLink):
        st = state()
        found = st.registry.page(body.package, body.page)
        if found is None or not found[1].embeddable:
            raise ApiError(422, "not_embeddable", f"{body.package}/{body.page} is not an embeddable page")
        if body.role == roles.ADMIN or not roles.role_exists(st.db, body.role):
            raise ApiError(422, "invalid_role", "choose an existing role other than admin")
        try:
            grant, link = embed_links.create(st.db, st.secret_key, body.package, body.page, body.role,
                                             body.ttl_minutes * 60, current_principal.name)
        except embed_links.EmbedLinkError as exc:
            raise ApiError(422, "invalid_embed_link", str(exc)) from exc
        _audit("embed_create", link["id"], page=f"{body.package}/{body.page}", role=body.role)
        url = external_url("cms.embed_page", pkg=body.package, page=body.page, grant=grant)
        return CreatedEmbedLink(url=url, grant=grant, link=EmbedLink(**link)), 201

    @api.delete("/embed-links/<link_id>", permission=P("create_embeds"), status=204, summary="Revoke an embed link")
    def revoke_embed_link(link_id: str):
        try:
            embed_links.revoke(state().db, link_id)
        except embed_links.EmbedLinkError as exc:
            raise not_found(f"embed link {link_id!r}") from exc
        _audit("embed_revoke", link_id)
        return None, 204

    return api
