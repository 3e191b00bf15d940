"""Socket.IO: one server, same-origin only (plus configured embed origins), no connection
without a valid session, token or embed grant, and every event checked by ``require``."""

from __future__ import annotations

import logging
import time

from flask import g, request
from flask_login import current_user
from flask_socketio import Namespace, SocketIO

from ..auth.identity import principal_for_credential
from ..auth.permissions import AccessDenied, declared, require, signed_in
from ..errors import DomainError, NotFound, socket_error
from .handler_threads import HandlerThreads

log = logging.getLogger("dashboard.realtime")
_credentials: dict[tuple[str, str], str | None] = {}
_principals: dict[tuple[str, str], tuple[object, int | None, float]] = {}  # reused while valid


class DashboardSocketIO(SocketIO):
    """Flask-SocketIO whose background tasks, each event's handler among them, run on kept
    threads in the threading mode instead of a new thread each (handler_threads.py: the new
    thread was the slowest hop of a drive command). python-socketio starts every task through
    its server's public ``start_background_task``; tests/realtime/test_handler_threads.py fails
    if events stop coming through it."""

    def init_app(self, app, **kwargs):
        super().init_app(app, **kwargs)
        if self.server is not None and self.server.async_mode == "threading":
            self.server.start_background_task = HandlerThreads().start_background_task


def make_socketio(async_mode: str, message_queue: str | None, origin_allowed) -> SocketIO:
    return DashboardSocketIO(async_mode=async_mode, message_queue=message_queue, manage_session=False,
                             cors_allowed_origins=origin_allowed, max_http_buffer_size=1_000_000,
                             logger=False, engineio_logger=False)


def same_origin_or_embed(embed_origins):
    """An engine.io origin check: the page's own origin, or one of ``embed_origins()``."""

    def allowed(origin, environ) -> bool:
        own = f"{environ.get('wsgi.url_scheme', 'http')}://{environ.get('HTTP_HOST', '')}"
        ok = origin == own or origin in embed_origins()
        if not ok:
            log.warning("refused Socket.IO connection from origin %r", origin)
        return ok

    return allowed


PRINCIPAL_REUSE_S = 1.0  # at most this long, and only while the database is unchanged


def realtime_connections() -> int:
    """Socket.IO connections open in this process, over every namespace."""
    return len(_credentials)


def socket_principal():
    """The principal of the current Socket.IO event, re-validated at every event, so a
    logout, revocation or expiry takes effect on open sockets at once. What was resolved is
    reused while nothing was committed to the database since (any process: the database's
    change marker, SQLite's data_version or PostgreSQL's snapshot) and for at most a second: a 20 Hz drive stream needs no queries per command."""
    if "_socket_principal" in g:
        return g._socket_principal
    from ..state import state

    key = (request.namespace, request.sid)
    marker, now = state().db.change_marker(), time.monotonic()
    cached = _principals.get(key)
    if cached is not None and marker is not None and cached[1] == marker and now - cached[2] < PRINCIPAL_REUSE_S:
        principal = cached[0]
    else:
        credential = _credentials.get(key)
        principal = principal_for_credential(credential) if credential else current_user._get_current_object()
        if not getattr(principal, "is_authenticated", False):
            principal = current_user._get_current_object()  # anonymous
        if key in _credentials:  # a connected socket (not one being refused)
            _principals[key] = (principal, marker, now)
    g._socket_principal = principal
    return principal


def resolved_again(principal):
    """The principal as its credential (session row, token or grant) resolves now: its role,
    permissions and robot scope of now; None once revoked or expired. Needs an app context."""
    from ..auth.identity import principal_for_credential, principal_for_session

    if principal.kind == "session":
        return principal_for_session(principal.session_id)
    credential = getattr(principal, "credential", None)
    return principal_for_credential(credential) if credential else None


def still_valid(principal, permission: str, *, recent: bool = True) -> bool:
    """Re-resolve a principal from its credential (session row, token or grant) and check it
    still holds ``permission``; for long-running streams. Needs an app context."""
    from ..auth.permissions import check

    fresh = resolved_again(principal)
    if fresh is None:
        return False
    try:
        check(permission, fresh, recent=recent)
        return True
    except AccessDenied:
        return False


class PackageNamespace(Namespace):
    """Base class for every Socket.IO namespace. Subclasses define ``on_<event>`` handlers
    decorated with ``@require("pkg.verb")``; undeclared handlers are refused. Override
    ``connected(principal)`` / ``disconnected()`` instead of on_connect / on_disconnect."""

    package = None
    connect_permission: str | None = None  # default: any authenticated principal

    def on_connect(self, auth=None):
        credential = None
        if isinstance(auth, dict) and isinstance(auth.get("token"), str):
            credential = auth["token"][:600]
        _credentials[(request.namespace, request.sid)] = credential
        _principals.pop((request.namespace, request.sid), None)  # a sid is never reused, but be sure
        principal = socket_principal()
        if not getattr(principal, "is_authenticated", False):
            _credentials.pop((request.namespace, request.sid), None)
            raise ConnectionRefusedError("unauthorized: log in or pass auth.token")
        if self.connect_permission and not principal.can(self.connect_permission):
            _credentials.pop((request.namespace, request.sid), None)
            raise ConnectionRefusedError(f"forbidden: needs {self.connect_permission}")
        self.connected(principal)

    def on_disconnect(self, reason=None):
        try:
            self.disconnected()
        finally:
            _credentials.pop((request.namespace, request.sid), None)
            _principals.pop((request.namespace, request.sid), None)

    def connected(self, principal) -> None:
        pass

    def disconnected(self) -> None:
        pass

    def trigger_event(self, event, *args):
        if event == "disconnect":
            return super().trigger_event(event, *args)
        if self.package is not None and not self.package.active:
            if event == "connect":
                return False
            return socket_error(NotFound("package is disabled"))
        if event == "connect":
            return super().trigger_event(event, *args)
        handler = getattr(self, "on_" + event, None)
        if handler is None:
            return socket_error(NotFound(f"no event {event!r}", code="unknown_event"))
        if not declared(handler):
            log.error("refused event %s on %s: handler declares no permission", event, self.namespace)
            return socket_error(AccessDenied("this event declares no permission"))
        try:
            return super().trigger_event(event, *args)
        except (DomainError, AccessDenied) as exc:  # a handler's typed error is its reply
            return socket_error(exc)

    def handlers(self) -> dict[str, object]:
        """Event name -> handler, for the docs and the permission-matrix test."""
        return {name[3:]: getattr(self, name) for name in dir(self)
                if name.startswith("on_") and name not in ("on_connect", "on_disconnect")}


class CoreNamespace(PackageNamespace):
    """The shell's own channel: connection status and the browser <-> dashboard round trip."""

    def __init__(self):
        super().__init__("/")

    def connected(self, principal) -> None:  # the robots it may see come pushed (robot_status.py)
        from .robot_status import of_app

        if (pushes := of_app()) is not None:
            pushes.joined(principal)

    def disconnected(self) -> None:
        from .robot_status import of_app

        if (pushes := of_app()) is not None:
            pushes.left()

    @signed_in  # the clock round trip of package pages (camera frame age): no data of its own
    def on_ping(self, data=None):
        return {"ok": True, "t": time.time(), "echo": data if isinstance(data, (int, float, str)) else None}

    @require("core.view")
    def on_whoami(self, data=None):
        p = socket_principal()
        return {"ok": True, "name": p.name, "role": p.role, "kind": p.kind}
