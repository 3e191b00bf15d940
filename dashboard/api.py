"""The public API for packages. A package imports only from here (see docs/packages.md); the
rule is enforced by import-linter (pyproject.toml, tests/unit/test_import_rules.py)."""

import json

from flask_login import current_user as current_principal
from robot_link.ratelimit import TokenBucket


from . import __version__, admin
from .auth.permissions import AccessDenied, check, public, require, require_dynamic
from .children import start_child
from .cms.hookspecs import hookimpl
from .cms.package import Package, PackageError
from .core_settings import CoreSettings
from .errors import Conflict, DomainError, Forbidden, Invalid, NotFound, RateLimited, Unavailable, socket_error
from .robots.handle import Robot
from .robots.link import LinkError
from .storage import Migration
from .web.direct_emit import BinaryEvent, Channel
from .web.raw_connection import client_socket, served_directly
from .web.realtime import PackageNamespace, realtime_connections, socket_principal, still_valid
from .web.rest import ApiBlueprint, ApiError, ApiModel, not_found
from .web.security import allow_framing_from, cross_site_form, same_origin_only


def audit(action: str, target: str = "", *, ok: bool = True, **detail) -> None:
    """Add an entry to the audit log, as the current principal, from a request or event."""
    from .auth.permissions import in_socketio_event

    # a Socket.IO event authenticated by a token or an embed grant has no Flask-Login user
    by = socket_principal() if in_socketio_event() else current_principal
    admin.accounts.record(by, action, target, ok=ok, **detail)


def direct_channel(namespace: str, sid: str) -> Channel | None:
    """A channel that writes ``BinaryEvent``s straight to Socket.IO client ``sid`` (one
    encoding for many clients, a non-blocking send), or None where only emit works (another
    async mode, long-polling, another process): see dashboard/web/direct_emit.py."""
    from .state import state

    direct = state().direct
    return direct.channel(namespace, sid) if direct is not None else None


def server_health() -> dict:
    """This dashboard's machine (the host record robot agents report too) and process."""
    from .health import server_health as measure

    return measure(realtime_connections())


def server_disk() -> dict:
    """The part of ``server_health()`` the diagnostics checks read, alone: the machine's disk
    (the whole record also reads temperatures, network interfaces and this process's sockets)."""
    from robot_link.host import disk

    return disk()


def support_snapshot() -> dict:
    """For support bundles: this installation's configuration, settings file, the package
    settings and switches an admin saved (in the database), its packages, and ``redact(text)``, which hides the installation's secret values (its secret
    key, the robot link token) in text: the values themselves are not handed out."""
    from .config import read_settings_file
    from .state import state

    st = state()
    config = st.config
    secrets = {st.secret_key, *config.secret_values()}  # the key, passwords in database/Redis URLs
    token_files = [config.robot_token_file, *(link.token_file for link in config.robot_links.values())]
    for token_file in token_files:  # the default robot token and each robot's own
        if token_file and token_file.exists():
            secrets.add(token_file.read_text().strip())
    ordered = sorted((s for s in secrets if len(s) >= 6), key=len, reverse=True)

    def redact(text: str, placeholder: str = "<redacted>") -> str:
        for secret in ordered:
            text = text.replace(secret, placeholder)
        return text

    def hidden(value):  # the snapshot itself carries no secret value either
        return json.loads(redact(json.dumps(value, default=str)))

    from .storage.package_settings import PackageSettings

    saved = {pkg: {"settings": choice.settings, "disabled": choice.disabled}
             for pkg, choice in PackageSettings(st.db).choices()[1].items()}
    return {"config": hidden(config.model_dump(mode="json")),
            "settings_file": hidden(read_settings_file(config.settings_file)),
            "saved_settings": hidden(saved),
            "packages": st.registry.all_described(), "redact": redact}


EXTERNAL_CREDENTIAL_MAX_TTL_S = 12 * 3600


def external_account(name: str, role: str, display_name: str = "") -> dict:
    """The account of a person authenticated by another system (an LTI platform), created on
    first use with ``role`` and no password (it can never log in with one); an existing
    external account gets ``role`` and ``display_name``. A password account of that name is
    refused (Conflict): another system cannot take over a local account."""
    from .auth import users
    from .state import state

    db = state().db
    if users.get_user(db, name) is None:
        try:
            user = users.create_external_user(db, name, role, display_name)
        except users.UserError as exc:
            raise Invalid(str(exc), code="invalid_user") from exc
        admin.accounts.record(None, "user_add", name, role=role, external=True)
        return user
    if not users.is_external(db, name):
        raise Conflict(f"user {name!r} is a local account", code="invalid_user")
    return admin.accounts.change_user(None, name, role=role, display_name=display_name)


def external_robot_scope(name: str, robots: list[str] | None) -> None:
    """Limit an external account to ``robots`` (robot names; ``[]``: none), or lift the limit
    (None): its sessions, credentials and pages then see and reach only those robots, anywhere
    (``Package.robots`` applies it: another robot is "not found"). An account made by an admin
    is never limited this way (Forbidden)."""
    from .auth import users
    from .state import state

    db = state().db
    if users.get_user(db, name) is None or not users.is_external(db, name):
        raise Forbidden(f"{name!r} is not an external account")
    wanted = None if robots is None else frozenset(robots)
    if users.robot_scope(db, name) == wanted:
        return  # the launch of a learner who came before: no write
    try:
        users.set_robot_scope(db, name, robots)
    except users.UserError as exc:
        raise Invalid(str(exc), code="invalid_robot_scope") from exc
    admin.accounts.record(None, "robot_scope", name, robots=None if robots is None else sorted(wanted))


def attach_robot(address: str, token: str) -> Robot:
    """Link this dashboard to a robot agent a package started itself (``unix:PATH`` or
    ``tcp:HOST:PORT``, with its link token), until ``detach_robot``: the shell, the fleet and
    every package see it like a configured robot (within each principal's robot scope). It
    connects in the background; its ``name`` is its address until it answers. Not kept across
    restarts, and known to this dashboard process only."""
    from .state import state

    robots = state().robots
    if robots is None:
        raise Unavailable("this dashboard links no robots here (a command line?)")
    if not isinstance(token, str) or len(token) < 16:
        raise Invalid("a robot link token has at least 16 characters")
    try:
        return robots.connect(address, token)
    except ValueError as exc:  # a malformed address, or one linked already
        raise Invalid(str(exc), code="invalid_robot_address") from exc
    except RuntimeError as exc:  # the dashboard is stopping
        raise Unavailable(str(exc)) from exc


def detach_robot(robot: Robot) -> bool:
    """End the link ``attach_robot`` made (the agent stops its robot when its link closes);
    False if it was not linked."""
    from .state import state

    robots = state().robots
    return robots is not None and robots.remove(robot)


def external_credential(name: str, ttl_s: float, label: str = "") -> str:
    """A short-lived bearer credential (an API token with the account's role) for an external
    account only, for one browser tab of that person: it is never put in a cookie."""
    from .auth import tokens, users
    from .state import state

    db = state().db
    user = users.get_user(db, name)
    if user is None or not users.is_external(db, name):
        raise Forbidden(f"{name!r} is not an external account")
    if not 0 < ttl_s <= EXTERNAL_CREDENTIAL_MAX_TTL_S:
        raise Invalid(f"lifetime must be between 0 and {EXTERNAL_CREDENTIAL_MAX_TTL_S} s")
    secret, _ = tokens.create(db, user["id"], user["role"], label, ttl_s)
    return secret


def external_url(endpoint: str, **values) -> str:
    """An absolute URL for people elsewhere (a course site registering this dashboard): from
    the configured ``public_url``; without one, the request's own, or outside a request (a
    command line) the configured host and port."""
    from flask import current_app, has_request_context

    from .web.public_url import external_url as build

    if has_request_context():
        return build(endpoint, **values)
    from .server import base_url
    from .state import state

    with current_app.test_request_context(base_url=base_url(state().config)):
        return build(endpoint, **values)


__all__ = [
    "AccessDenied", "ApiBlueprint", "ApiError", "ApiModel", "BinaryEvent", "Channel", "Conflict", "CoreSettings",
    "DomainError", "Forbidden", "Invalid", "LinkError", "Migration", "NotFound", "Package", "PackageError",
    "PackageNamespace", "RateLimited", "Robot", "TokenBucket", "Unavailable", "__version__", "admin", "allow_framing_from", "audit",
    "attach_robot", "check", "client_socket", "cross_site_form", "current_principal", "detach_robot",
    "direct_channel", "external_account", "external_robot_scope", "external_credential", "external_url", "hookimpl", "not_found", "public",
    "realtime_connections", "require", "require_dynamic", "same_origin_only", "served_directly", "server_disk", "server_health",
    "socket_error", "socket_principal", "start_child", "still_valid", "support_snapshot", "maps",
]


def __getattr__(name: str):
    """``maps`` (duckietown_map) on first use: it loads numpy, which a dashboard without the
    Autolab console never needs (a robot's memory, issue 18)."""
    if name == "maps":
        import duckietown_map

        return duckietown_map
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
