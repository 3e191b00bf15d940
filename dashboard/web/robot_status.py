"""The shell's robot status bar, pushed when a robot goes online or offline or is attached or
detached: to every shell of a principal that sees every robot at once (one room, one encoding),
and to each shell of a principal with a robot scope its own robots only, so that nobody learns
the names of robots they may not see (a course learner, of other learners' robots). A principal
without the robot list's permission (``core.view``, as ``GET /api/robots``) gets no push at all."""

from __future__ import annotations

import threading

from flask import current_app, request
from flask_socketio import join_room

EXTENSION = "robot_status"
ROOM = "robots:all"
PERMISSION = "core.view"  # the robot list's (GET /api/robots): the bar shows the same data


class RobotStatusPush:
    def __init__(self, socketio):
        self.socketio = socketio
        self._scoped: dict[str, frozenset[str]] = {}  # shell connection -> its principal's robot scope
        self._lock = threading.Lock()

    def push(self, statuses: list[dict]) -> None:
        # this process's links, to this process's clients only: with a message queue a broadcast
        # would reach every process's clients, and a process going down would show them all offline
        self.socketio.emit("robots", statuses, namespace="/", to=ROOM, ignore_queue=True)
        with self._lock:
            scoped = list(self._scoped.items())
        for sid, scope in scoped:
            self.socketio.emit("robots", [s for s in statuses if s["name"] in scope], namespace="/", to=sid,
                               ignore_queue=True)

    def joined(self, principal) -> None:
        """A shell connection of ``principal`` (in its connect handler)."""
        if not principal.can(PERMISSION):
            return
        scope = getattr(principal, "robots", None)
        if scope is None:
            join_room(ROOM)
        else:
            with self._lock:
                self._scoped[request.sid] = scope

    def left(self) -> None:
        with self._lock:
            self._scoped.pop(request.sid, None)


def of_app() -> RobotStatusPush | None:
    return current_app.extensions.get(EXTENSION)
