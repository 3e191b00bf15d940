"""The public API for packages. A package imports only from here (see docs/packages.md)."""

from flask_login import current_user as current_principal

from .auth.audit import record as _record
from .auth.permissions import AccessDenied, check, public, require, require_dynamic
from .cms.hookspecs import hookimpl
from .cms.package import Package, PackageError
from .storage import Migration
from .web.direct_emit import BinaryEvent, Channel
from .web.realtime import PackageNamespace, socket_principal, still_valid
from .web.rest import ApiBlueprint, ApiError, ApiModel, not_found
from .web.security import allow_framing_from, same_origin_only


def audit(action: str, target: str = "", *, ok: bool = True, **detail) -> None:
    """Add an entry to the audit log, as the current principal, from a request or event."""
    from flask import request

    from .state import state

    actor = getattr(current_principal, "name", "system") if current_principal else "system"
    _record(state().db, actor, action, target, ok=ok, ip=request.remote_addr or "", **detail)


def direct_channel(namespace: str, sid: str) -> Channel | None:
    """A channel that writes ``BinaryEvent``s straight to Socket.IO client ``sid`` (one
    encoding for many clients, a non-blocking send), or None where only emit works (another
    async mode, long-polling, another process): see dashboard/web/direct_emit.py."""
    from .state import state

    direct = state().direct
    return direct.channel(namespace, sid) if direct is not None else None


def support_snapshot() -> dict:
    """For support bundles: this installation's configuration and settings file, its packages
    and their state, and the secret values the caller must redact from what it collects."""
    from .config import read_settings_file
    from .state import state

    st = state()
    config = st.config
    secrets = {st.secret_key}
    if config.robot_token_file and config.robot_token_file.exists():
        secrets.add(config.robot_token_file.read_text().strip())
    return {"config": config.model_dump(mode="json"), "settings_file": read_settings_file(config.settings_file),
            "packages": st.registry.all_described(), "secrets": {s for s in secrets if s}}


__all__ = [
    "AccessDenied", "ApiBlueprint", "ApiError", "ApiModel", "BinaryEvent", "Channel", "Migration", "Package", "PackageError",
    "PackageNamespace", "allow_framing_from", "audit", "check", "current_principal", "direct_channel", "hookimpl", "not_found", "public",
    "require", "require_dynamic", "same_origin_only", "socket_principal", "still_valid",
    "support_snapshot",
]
