"""Who is asking: a logged-in session, an API token or an embed grant, with its permission set."""

from __future__ import annotations

from dataclasses import dataclass, field

from flask_login import AnonymousUserMixin, UserMixin

from .roles import ALL


@dataclass(frozen=True)
class Principal(UserMixin):
    kind: str  # "session" | "token" | "embed"
    name: str
    role: str
    permissions: frozenset[str] = field(default_factory=frozenset)
    display_name: str = ""
    user_id: int | None = None
    session_id: str | None = None
    auth_at: float | None = None
    token_id: str | None = None
    embed: dict | None = None  # the embed link (package, page) an embed principal is limited to
    credential: str | None = field(default=None, repr=False)  # token or grant, to re-check streams
    # The robots this principal may see and use (its account's robot scope); None: every robot.
    # Package.robots applies it (dashboard/robots/registry.py), so a robot outside is "not found".
    robots: frozenset[str] | None = None

    def get_id(self) -> str | None:  # Flask-Login keeps this in the session cookie
        return self.session_id

    def can(self, permission: str) -> bool:
        return ALL in self.permissions or permission in self.permissions

    @property
    def label(self) -> str:
        return self.display_name or self.name


class Anonymous(AnonymousUserMixin):
    kind = "anonymous"
    name = "anonymous"
    role = None
    label = "anonymous"
    permissions: frozenset[str] = frozenset()
    robots = None  # no scope of its own: anonymous requests reach no robot route (permissions)

    def can(self, permission: str) -> bool:
        return False
