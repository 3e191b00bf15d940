"""The dashboard's shared services for one app, reachable as ``state()`` inside a request."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

from flask import current_app

from .config import Config
from .core_settings import CoreSettings
from .storage import Database

EXTENSION = "robot_dashboard"


@dataclass
class DashboardState:
    config: Config
    db: Database
    registry: Any  # cms.registry.Registry
    secret_key: str
    socketio: Any = None
    direct: Any = None  # web.direct_emit.DirectEmitter: camera frames written straight to sockets
    limiter: Any = None
    robots: Any = None  # robots.registry.Robots

    def core_settings(self) -> CoreSettings:
        return self.registry.settings("core") or CoreSettings()


def state() -> DashboardState:
    return current_app.extensions[EXTENSION]
