"""REST API of the core package, under /api/core/ (documented in /api/openapi.json)."""

from __future__ import annotations

import platform
import sys
from typing import Any

from pydantic import BaseModel, Field

from dashboard.api import ApiBlueprint, ApiModel, __version__, admin, current_principal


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


# -- blueprint: thin adapters over dashboard.api.admin ------------------------------------------

def create_blueprint(package) -> ApiBlueprint:
    api = ApiBlueprint("core", __name__)
    permission = package.permission
    accounts, embeds, installation = admin.accounts, admin.embeds, admin.installation

    @api.get("/version", permission=permission("view"), response=Version, summary="Dashboard version")
    def version():
        return Version(version=__version__, python=sys.version.split()[0], platform=platform.platform())

    @api.get("/me", permission=permission("view"), response=Me, summary="Who am I, and what may I do")
    def me():
        p = current_principal
        return Me(name=p.name, display_name=p.display_name, role=p.role, kind=p.kind,
                  permissions=accounts.effective_permissions(p))

    @api.put("/me/password", permission=permission("view"), body=PasswordChange, status=204,
             summary="Change my own password (ends my other sessions)")
    def change_my_password(body: PasswordChange):
        accounts.change_own_password(current_principal, body.current_password, body.new_password)
        return None, 204

    # users
    @api.get("/users", permission=permission("admin_view"), response=list[User], summary="List users")
    def list_users():
        return accounts.list_users()

    @api.post("/users", permission=permission("manage_users"), body=NewUser, response=User, status=201,
              summary="Add a user")
    def add_user(body: NewUser):
        return accounts.add_user(current_principal, body.name, body.password, body.role, body.display_name), 201

    @api.patch("/users/<name>", permission=permission("manage_users"), body=UserChange, response=User,
               summary="Change a user's role, display name or password")
    def change_user(name: str, body: UserChange):
        return accounts.change_user(current_principal, name, role=body.role, display_name=body.display_name,
                                    password=body.password)

    @api.delete("/users/<name>", permission=permission("manage_users"), status=204, summary="Remove a user")
    def remove_user(name: str):
        accounts.remove_user(current_principal, name)
        return None, 204

    # roles and permissions
    @api.get("/roles", permission=permission("admin_view"), response=list[Role], summary="Roles and their permissions")
    def list_roles():
        return accounts.list_roles()

    @api.post("/roles", permission=permission("manage_roles"), body=NewRole, response=Role, status=201,
              summary="Create a role (with no permissions)")
    def create_role(body: NewRole):
        return accounts.create_role(current_principal, body.name, body.description), 201

    @api.put("/roles/<name>/permissions", permission=permission("manage_roles"), body=RolePermissions,
             response=Role, summary="Replace the permission set of a role")
    def set_role_permissions(name: str, body: RolePermissions):
        return accounts.set_role_permissions(current_principal, name, body.permissions)

    @api.delete("/roles/<name>", permission=permission("manage_roles"), status=204, summary="Remove a custom role")
    def delete_role(name: str):
        accounts.delete_role(current_principal, name)
        return None, 204

    @api.get("/permissions", permission=permission("admin_view"), response=list[PermissionInfo],
             summary="Every permission the installed packages declare")
    def list_permissions():
        return accounts.permission_catalogue()

    # API tokens
    @api.get("/tokens", permission=permission("own_tokens"), query=TokenQuery, response=list[Token],
             summary="My API tokens (?all=true: everyone's, needs core.admin_view)")
    def list_tokens(query: TokenQuery):
        return accounts.list_tokens(current_principal, everyone=query.all)

    @api.post("/tokens", permission=permission("own_tokens"), body=NewToken, response=CreatedToken, status=201,
              summary="Create an API token; the secret is in the response only")
    def create_token(body: NewToken):
        secret, info = accounts.create_token(
            current_principal, owner=body.user, role=body.role, name=body.name,
            ttl_s=body.expires_in_days * 86400 if body.expires_in_days else None)
        return CreatedToken(token=secret, info=Token(**info)), 201

    @api.delete("/tokens/<token_id>", permission=permission("own_tokens"), status=204, summary="Revoke an API token")
    def revoke_token(token_id: str):
        accounts.revoke_token(current_principal, token_id)
        return None, 204

    # packages and settings
    @api.get("/packages", permission=permission("admin_view"), response=list[PackageInfo],
             summary="Every package found, with its state and error")
    def list_packages():
        return installation.describe_packages()

    @api.post("/packages/<pkg_id>/enable", permission=permission("manage_packages"), response=PackageState,
              summary="Enable a package")
    def enable_package(pkg_id: str):
        return installation.set_package_enabled(current_principal, pkg_id, True)

    @api.post("/packages/<pkg_id>/disable", permission=permission("manage_packages"), response=PackageState,
              summary="Disable a package (its pages, API and channels stop at once)")
    def disable_package(pkg_id: str):
        return installation.set_package_enabled(current_principal, pkg_id, False)

    @api.get("/settings/<pkg_id>", permission=permission("admin_view"), response=PackageSettings,
             summary="A package's settings and their JSON schema")
    def get_settings(pkg_id: str):
        return installation.package_settings(pkg_id)

    @api.put("/settings/<pkg_id>", permission=permission("manage_settings"), body=dict[str, Any],
             response=PackageSettings, summary="Replace a package's settings (validated by its model)")
    def put_settings(pkg_id: str, body: dict):
        return installation.update_package_settings(current_principal, pkg_id, body)

    # audit log
    @api.get("/audit", permission=permission("admin_view"), query=AuditQuery, response=list[AuditEntry],
             summary="Recent security-relevant actions, newest first")
    def audit_log(query: AuditQuery):
        return accounts.recent_audit(query.limit, query.action)

    # embed links
    @api.get("/embed-links", permission=permission("admin_view"), response=list[EmbedLink], summary="Embed links")
    def list_embed_links():
        return embeds.list_links()

    @api.post("/embed-links", permission=permission("create_embeds"), body=NewEmbedLink, response=CreatedEmbedLink,
              status=201, summary="Create a signed, short-lived link to one embeddable page")
    def create_embed_link(body: NewEmbedLink):
        url, grant, link = embeds.create_link(current_principal, body.package, body.page, body.role,
                                              body.ttl_minutes * 60)
        return CreatedEmbedLink(url=url, grant=grant, link=EmbedLink(**link)), 201

    @api.delete("/embed-links/<link_id>", permission=permission("create_embeds"), status=204,
                summary="Revoke an embed link")
    def revoke_embed_link(link_id: str):
        embeds.revoke_link(current_principal, link_id)
        return None, 204

    return api
