"""The one permission check, for page views, REST routes and Socket.IO events alike.

Every view must say what it needs: ``@require("pkg.verb")``, ``@signed_in`` (any logged-in
account, whatever its role) or ``@public``. A route that says nothing is refused (default deny,
see ``enforce_declared``) and fails the permission-matrix test.
"""

from __future__ import annotations

import functools
from typing import Callable

from flask import request
from flask_login import current_user

from ..storage.database import now


class AccessDenied(Exception):
    """Raised by ``check``; the HTTP error handlers and the Socket.IO wrapper turn it into a reply."""

    status = 403
    code = "forbidden"

    def __init__(self, message: str, permission: str | None = None):
        super().__init__(message)
        self.message = message
        self.permission = permission


class Unauthenticated(AccessDenied):
    status = 401
    code = "unauthenticated"


class ReauthRequired(AccessDenied):
    status = 401
    code = "reauth_required"


def check(permission: str, principal=None, *, recent: bool = True) -> None:
    """Raise unless ``principal`` (default: the current one) holds ``permission`` right now.
    With ``recent=False`` a dangerous permission does not ask for a recent login (for reaching
    what was started under one, e.g. an open editor)."""
    from ..state import state

    principal = principal if principal is not None else current_user
    if not getattr(principal, "is_authenticated", False):
        raise Unauthenticated("log in or send an API token", permission)
    if not principal.can(permission):
        raise AccessDenied(f"this needs the permission {permission!r}", permission)
    if recent and permission in state().registry.dangerous_permissions:
        check_recent_login(principal, permission)


def check_recent_login(principal=None, permission: str | None = None) -> None:
    """Raise unless a browser session's login is within the re-authentication window. Tokens
    and embed grants carry no login time: what they may do was fixed when they were made."""
    from ..state import state

    principal = principal if principal is not None else current_user
    if getattr(principal, "kind", None) != "session":
        return
    window = state().core_settings().reauth_minutes * 60
    if principal.auth_at is None or now() - principal.auth_at > window:
        raise ReauthRequired("confirm your password to continue", permission)


def in_socketio_event() -> bool:
    return getattr(request, "namespace", None) is not None and hasattr(request, "sid")


def socket_error(exc: AccessDenied) -> dict:
    return {"ok": False, "error": {"code": exc.code, "message": exc.message, "status": exc.status}}


def guarded(fn: Callable, checker: Callable) -> Callable:
    """``fn`` behind ``checker(principal)``: the Socket.IO event's principal (a refusal is the
    event's reply), or None for the request's own (a refusal is the error response)."""

    @functools.wraps(fn)
    def wrapper(*args, **kwargs):
        if in_socketio_event():
            from ..web.realtime import socket_principal

            try:
                checker(socket_principal())
            except AccessDenied as exc:
                return socket_error(exc)
            return fn(*args, **kwargs)
        checker(None)
        return fn(*args, **kwargs)

    return wrapper


def require(permission: str) -> Callable:
    def decorate(fn):
        wrapper = guarded(fn, lambda principal: check(permission, principal))
        wrapper._permission = permission
        return wrapper

    return decorate


def check_signed_in(principal=None) -> None:
    """Raise unless ``principal`` (default: the current one) is a logged-in account, a browser
    session or an API token, whatever its role holds. An embed grant is for its one page only."""
    principal = principal if principal is not None else current_user
    if not getattr(principal, "is_authenticated", False):
        raise Unauthenticated("log in or send an API token")
    if principal.kind == "embed":
        raise AccessDenied("an embed link opens its own page only")


def signed_in(fn):
    """Mark a view as open to any logged-in account: the shell's home page (which lists only the
    pages the account may open), logging out, re-authenticating. Nothing that shows data: a role
    holding only a package's permissions still needs its own to see anything."""
    wrapper = guarded(fn, check_signed_in)
    wrapper._signed_in = True
    return wrapper


def public(fn):
    """Mark a view as reachable without login (health checks, login page, static files)."""
    fn._public = True
    return fn


def require_dynamic(resolve: Callable[..., str | None], examples: Callable[[], list] = lambda: [],
                    *, recent: bool = True) -> Callable:
    """For generic routes (package pages, proxied services) whose permission depends on the URL
    arguments. ``resolve(**view_args)`` returns the permission, or None when the target does not
    exist. ``examples()`` lists ``(view_args, permission)`` for every existing target, so the
    permission-matrix test can enumerate them."""

    def decorate(fn):
        @functools.wraps(fn)
        def wrapper(*args, **kwargs):
            permission = resolve(**kwargs)
            if permission is not None:
                check(permission, recent=recent)
            return fn(*args, **kwargs)

        wrapper._permission_resolver = resolve
        wrapper._permission_examples = examples
        return wrapper

    return decorate


PUBLIC_ENDPOINTS = {"static"}


def declared(view) -> bool:
    return any(hasattr(view, a) for a in ("_permission", "_public", "_signed_in", "_permission_resolver"))


def enforce_declared(app) -> None:
    """Default deny: refuse any request to a view that declares no permission."""

    @app.before_request
    def _deny_undeclared():
        endpoint = request.endpoint
        if endpoint is None or endpoint in PUBLIC_ENDPOINTS:
            return None
        view = app.view_functions.get(endpoint)
        if view is not None and not declared(view):
            app.logger.error("refused %s: view %s declares no permission", request.path, endpoint)
            raise AccessDenied("this route declares no permission")
        return None
