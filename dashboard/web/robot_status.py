"""The shell's robot status bar, pushed when a robot goes online or offline or is attached or
detached: to every shell of a principal that sees every robot at once (one room, one encoding),
and to each shell of a principal with a robot scope its own robots only, so that nobody learns
the names of robots they may not see (a course learner, of other learners' robots). A principal
without the robot list's permission (``core.view``, as ``GET /api/robots``) gets no push at all.
Each shell's principal is resolved again before a push whenever the database changed since
(a revoked session or token, a role without ``core.view``, a changed scope take effect at the
next push, not at the next connection)."""

from __future__ import annotations

import threading

from flask import current_app, request
from flask_socketio import join_room, leave_room

from .realtime import resolved_again

EXTENSION = "robot_status"
ROOM = "robots:all"
PERMISSION = "core.view"  # the robot list's (GET /api/robots): the bar shows the same data


class RobotStatusPush:
    def __init__(self, socketio, app):
        self.socketio, self.app = socketio, app  # the app: pushes come from the links' threads
        self._shells: dict[str, tuple[object, object]] = {}  # connection -> (principal, db change marker then)
        self._lock = threading.Lock()

    def push(self, statuses: list[dict]) -> None:
        with self.app.app_context():
            self._resolve_again()
        # this process's links, to this process's clients only: with a message queue a broadcast
        # would reach every process's clients, and a process going down would show them all offline
        self.socketio.emit("robots", statuses, namespace="/", to=ROOM, ignore_queue=True)
        with self._lock:
            scoped = [(sid, principal.robots) for sid, (principal, _) in self._shells.items()
                      if getattr(principal, "robots", None) is not None]
        for sid, scope in scoped:
            self.socketio.emit("robots", [s for s in statuses if s["name"] in scope], namespace="/", to=sid,
                               ignore_queue=True)

    def joined(self, principal) -> None:
        """A shell connection of ``principal`` (in its connect handler)."""
        from ..state import state

        if principal.can(PERMISSION):
            self._place(request.sid, principal, state().db.change_marker(), joining=True)

    def left(self) -> None:
        with self._lock:
            self._shells.pop(request.sid, None)

    def _place(self, sid: str, principal, marker, joining: bool = False) -> None:
        """Into the room of those who see every robot, or to its own scope's pushes."""
        scope = getattr(principal, "robots", None)
        with self._lock:
            if not joining and sid not in self._shells:
                return  # it left meanwhile
            self._shells[sid] = (principal, marker)
        if scope is None:
            join_room(ROOM, sid=sid, namespace="/")
        else:
            leave_room(ROOM, sid=sid, namespace="/")

    def _resolve_again(self) -> None:
        from ..state import state

        marker = state().db.change_marker()
        with self._lock:
            shells = list(self._shells.items())
        for sid, (principal, seen) in shells:
            if marker is not None and marker == seen:
                continue  # nothing was committed since: the principal is as it was
            fresh = resolved_again(principal)
            if fresh is not None and fresh.can(PERMISSION):
                self._place(sid, fresh, marker)
                continue
            with self._lock:
                self._shells.pop(sid, None)
            leave_room(ROOM, sid=sid, namespace="/")


def of_app() -> RobotStatusPush | None:
    return current_app.extensions.get(EXTENSION)
