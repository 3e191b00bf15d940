"""Security headers (CSP with frame-ancestors), CSRF on unsafe methods, session cookies."""

from __future__ import annotations

import logging
import re

from flask import g, request
from flask.sessions import SecureCookieSessionInterface
from flask_wtf.csrf import CSRFProtect

csrf = CSRFProtect()
UNSAFE = {"POST", "PUT", "PATCH", "DELETE"}
SESSION_COOKIE = "rd_session"


class SessionInterface(SecureCookieSessionInterface):
    """Session cookies are Secure whenever the request came over HTTPS (directly or via a
    trusted proxy), so one install works on http://robot.local and behind TLS."""

    def get_cookie_secure(self, app) -> bool:
        return request.is_secure or app.config.get("SESSION_COOKIE_SECURE", False)


def content_security_policy(frame_ancestors: str) -> str:
    return "; ".join([
        "default-src 'self'",
        "script-src 'self'",
        "style-src 'self'",
        "img-src 'self' data: blob:",
        "media-src 'self' blob:",
        "connect-src 'self'",
        "font-src 'self'",
        "object-src 'none'",
        "base-uri 'self'",
        "form-action 'self'",
        f"frame-ancestors {frame_ancestors}",
    ])


def same_origin_only() -> None:
    """Refuse a cookie-authenticated request a browser sent from another site (for routes whose
    client cannot carry our CSRF token). Browsers send Sec-Fetch-Site or Origin on unsafe
    requests and WebSocket upgrades; a request with neither is not from a browser page."""
    from werkzeug.exceptions import Forbidden

    site = request.headers.get("Sec-Fetch-Site")
    origin = request.headers.get("Origin")
    if site is not None and site not in ("same-origin", "none"):
        raise Forbidden("cross-site request refused")
    if origin is not None and origin != request.host_url.rstrip("/"):
        raise Forbidden(f"request from origin {origin} refused")


def authenticated_by_header() -> bool:
    """Whether the credential that authenticated this request came in its Authorization header.
    Browsers do not send that header on their own, so such a request cannot be forged cross-site
    and needs no CSRF token. Decided by the credential, not the header: a session cookie that
    authenticated needs the token whatever else is sent (Flask-Login prefers the session), and so
    does an embed grant from its cookie. A request nothing authenticated is refused by the
    permission check if it has a header (401), and CSRF-checked if not (the login form)."""
    from flask_login import current_user

    header = request.headers.get("Authorization", "")
    if not header.startswith("Bearer "):
        return False
    kind = getattr(current_user, "kind", None)
    if kind == "anonymous":
        return True
    return kind in ("token", "embed") and current_user.credential == header[7:].strip()


def cross_site_form(view):
    """Mark a view that accepts form posts from another site without a session or CSRF token
    because the form itself carries a signed, single-use credential that the view verifies
    (an LTI 1.3 login initiation or launch). Such a view must not act on cookies."""
    view.cross_site_form = True
    return view


def allow_framing_from(origins: list[str]) -> None:
    """Called by embed views: this response may be framed by the configured origins."""
    g.frame_ancestors = " ".join(["'self'", *origins])


_CONTROL = re.compile(r"[\x00-\x1f\x7f]")


def _escape(text: str) -> str:
    return _CONTROL.sub(lambda m: m.group().encode("unicode_escape").decode("ascii"), text)


class _Escaped:
    """An argument whose text is escaped however it is formatted (%s or %r)."""

    def __init__(self, value):
        self.value = value

    def __str__(self):
        return _escape(str(self.value))

    def __repr__(self):
        return _escape(repr(self.value))


def _escaped_arg(value):
    if isinstance(value, str):
        return _escape(value)
    if value is None or hasattr(value, "__index__") or hasattr(value, "__float__"):
        return value  # numbers (numpy's too) keep working with %d, %x, %.2f
    return _Escaped(value)


class DataEscapingLogRecord(logging.LogRecord):
    """A log line's arguments (request paths, user names, messages from clients) are data: a
    newline or other control character in them is written escaped, so it cannot forge a line
    of the log or the support bundle. The message text itself is the program's own."""

    def getMessage(self) -> str:
        if not self.args:
            return str(self.msg)
        args = self.args
        if isinstance(args, dict):
            args = {k: _escaped_arg(v) for k, v in args.items()}
        else:
            args = tuple(_escaped_arg(a) for a in args)
        try:
            return str(self.msg) % args
        except (TypeError, ValueError):  # a format the wrappers do not suit: escape the whole line
            return _escape(super().getMessage())


def secure_socketio_responses(app, path: str = "/socket.io/") -> None:
    """Engine.IO answers its HTTP requests (polling, handshakes) itself, outside Flask, so they
    miss the headers added below; add them there too. Call after Socket.IO wrapped the app."""
    inner = app.wsgi_app
    extra = [("Content-Security-Policy", "default-src 'none'; frame-ancestors 'none'"),
             ("X-Frame-Options", "DENY"), ("X-Content-Type-Options", "nosniff"),
             ("Referrer-Policy", "same-origin"), ("Cross-Origin-Opener-Policy", "same-origin"),
             ("Cache-Control", "no-store")]

    def wsgi(environ, start_response):
        if not environ.get("PATH_INFO", "").startswith(path):
            return inner(environ, start_response)

        def start(status, headers, exc_info=None):
            present = {name.lower() for name, _ in headers}
            return start_response(status, [*headers, *(h for h in extra if h[0].lower() not in present)], exc_info)

        return inner(environ, start)

    app.wsgi_app = wsgi


def register(app) -> None:
    logging.setLogRecordFactory(DataEscapingLogRecord)
    app.session_interface = SessionInterface()
    app.config.update(
        WTF_CSRF_CHECK_DEFAULT=False,  # checked below, only for cookie-authenticated requests
        WTF_CSRF_TIME_LIMIT=None,  # the token lives as long as the session
        SESSION_COOKIE_HTTPONLY=True,
        SESSION_COOKIE_SAMESITE="Lax",
        SESSION_COOKIE_NAME=SESSION_COOKIE,
    )
    csrf.init_app(app)

    @app.before_request
    def _csrf_for_cookie_sessions():
        if request.method in UNSAFE and not authenticated_by_header():
            if getattr(app.view_functions.get(request.endpoint), "cross_site_form", False):
                return  # its body is a signed credential the view checks (an LTI launch)
            blueprint = app.blueprints.get(request.blueprint or "")
            if getattr(blueprint, "same_origin_writes", False):
                same_origin_only()  # package mounts serve third-party clients (an editor, noVNC)
            else:
                csrf.protect()

    @app.after_request
    def _headers(resp):
        ancestors = g.get("frame_ancestors", "'self'")
        resp.headers.setdefault("Content-Security-Policy", content_security_policy(ancestors))
        if ancestors == "'self'":
            resp.headers.setdefault("X-Frame-Options", "SAMEORIGIN")
        resp.headers.setdefault("X-Content-Type-Options", "nosniff")
        resp.headers.setdefault("Referrer-Policy", "same-origin")
        resp.headers.setdefault("Cross-Origin-Opener-Policy", "same-origin")
        if request.endpoint not in ("static", "cms.package_static") and "Cache-Control" not in resp.headers:
            resp.headers["Cache-Control"] = "no-store"
        return resp
