"""``Package``: what a package's hooks receive, its whole view of the dashboard (the public API)."""

from __future__ import annotations

import logging
from pathlib import Path
from types import ModuleType
from typing import TYPE_CHECKING, Any

from flask import Blueprint, has_request_context, url_for
from pydantic import BaseModel

from .manifest import Manifest

if TYPE_CHECKING:
    from .registry import Registry

ACTIVE, DISABLED, ERROR = "active", "disabled", "error"
SETTINGS_VERSION_KEY = "settings_version"  # stored beside a package's values in the settings file


class PackageError(Exception):
    pass


def _asking():
    """The principal of this request or Socket.IO event."""
    from flask_login import current_user

    from ..auth.permissions import in_socketio_event

    if in_socketio_event():
        from ..web.realtime import socket_principal

        return socket_principal()
    return current_user


class Package:
    def __init__(self, manifest: Manifest, folder: Path, source: str, registry: "Registry"):
        self.manifest = manifest
        self.id = manifest.id
        self.folder = folder
        self.source = source  # "bundled" | "installed" | "folder"
        self.state = ACTIVE
        self.error: str | None = None
        self.loaded = False  # hooks imported and set up in this process
        self.module: ModuleType | None = None
        self.settings_model: type[BaseModel] | None = None
        self.settings_version = 1  # dashboard_settings_version, when the package implements it
        self.log = logging.getLogger(f"dashboard.pkg.{self.id}")
        self._registry = registry
        self._blueprints: list[Blueprint] = []
        self._namespaces: list[Any] = []
        self._mounts: list[Blueprint] = []

    # -- identity -------------------------------------------------------------------------
    def permission(self, verb: str) -> str:
        """The full name ``<pkg>.<verb>`` of one of this package's permissions."""
        return self.manifest.permission_name(verb)

    @property
    def active(self) -> bool:
        return self.state == ACTIVE

    def fail(self, message: str) -> None:
        self.state, self.error = ERROR, message
        self.log.error("package %s disabled: %s", self.id, message)

    # -- contributions (collected during dashboard_setup, applied when setup succeeded) ----
    def add_blueprint(self, blueprint: Blueprint) -> None:
        """A REST blueprint; it is mounted at ``/api/<pkg>/``."""
        if blueprint.name != self.id and not blueprint.name.startswith(self.id + "_"):
            raise PackageError(f"blueprint name {blueprint.name!r} must be {self.id!r} or start with '{self.id}_'")
        self._blueprints.append(blueprint)

    def add_mount(self, blueprint: Blueprint) -> None:
        """A blueprint for what is not REST (a reverse proxy, raw streams); it is mounted at
        ``/<pkg>/``. Its views declare permissions like any other, and unsafe methods are
        accepted from the dashboard's own origin only (no CSRF token: the client is not ours)."""
        if blueprint.name != f"{self.id}_mount" and not blueprint.name.startswith(f"{self.id}_mount_"):
            raise PackageError(f"mount blueprint name {blueprint.name!r} must be '{self.id}_mount' or start with it")
        blueprint.same_origin_writes = True  # see web.security: Origin check instead of a CSRF token
        self._mounts.append(blueprint)

    def add_namespace(self, namespace) -> None:
        """A Socket.IO namespace (a ``dashboard.api.PackageNamespace``) at ``/<pkg>`` or below."""
        from ..web.realtime import PackageNamespace

        if not isinstance(namespace, PackageNamespace):
            raise PackageError("namespaces must be dashboard.api.PackageNamespace instances")
        ns = namespace.namespace
        if ns != f"/{self.id}" and not ns.startswith(f"/{self.id}/"):
            raise PackageError(f"namespace {ns!r} must be '/{self.id}' or below it")
        namespace.package = self
        self._namespaces.append(namespace)

    # -- runtime helpers ------------------------------------------------------------------
    @property
    def settings(self) -> BaseModel | None:
        """This package's current settings (validated), or None if it has no settings model."""
        return self._registry.settings(self.id)

    @property
    def robots(self):
        """The robots this dashboard is linked to: ``.links``, ``.get(name)`` and
        ``.statuses()``; each link is a ``dashboard.api.Robot``. Inside a request or a Socket.IO
        event, only the robots the asking principal may see (its robot scope): the one place
        that scope is applied, so a robot outside it is "not found" on every page, REST route
        and event. Background threads (no request) see every robot."""
        from ..state import state

        robots = state().robots
        if robots is None or not has_request_context():
            return robots
        return robots.for_principal(_asking())

    @property
    def data_dir(self) -> Path:
        """A private folder for this package's files (created on first use)."""
        from ..state import state

        folder = state().config.data_dir / "package-data" / self.id
        folder.mkdir(parents=True, exist_ok=True, mode=0o700)
        return folder

    def peers(self) -> list[tuple[str, Path]]:
        """``(id, folder)`` of every active package, this one included: for packages that read
        declarations other packages ship (e.g. ``ide-services.toml``)."""
        return [(p.id, p.folder) for p in self._registry.active()]

    @property
    def db(self):
        from ..state import state

        return state().db

    def page_url(self, page: str, **values) -> str:
        return url_for("cms.page", pkg=self.id, page=page, **values)

    def static_url(self, filename: str) -> str:
        return url_for("cms.package_static", pkg=self.id, filename=filename)

    def peer_static_url(self, package_id: str, filename: str) -> str:
        """A static file of another package, which this one must list in ``requires``."""
        if package_id not in self.manifest.requires:
            raise PackageError(f"package {self.id!r} uses {package_id!r} without listing it in requires")
        return url_for("cms.package_static", pkg=package_id, filename=filename)

    def emit(self, event: str, data: Any, namespace: str | None = None, **kwargs) -> None:
        from ..state import state

        state().socketio.emit(event, data, namespace=namespace or f"/{self.id}", **kwargs)

    @property
    def templates_dir(self) -> Path:
        return self.folder / "templates"

    @property
    def static_dir(self) -> Path:
        return self.folder / "static"

    def describe(self) -> dict[str, Any]:
        m = self.manifest
        return {
            "id": self.id, "name": m.name, "version": m.version, "description": m.description,
            "source": self.source, "state": self.state, "error": self.error,
            "folder": str(self.folder),
            "permissions": [self.permission(p.verb) for p in m.permissions],
            "pages": [p.id for p in m.pages], "conditions": list(m.conditions), "requires": list(m.requires),
            "has_settings": self.settings_model is not None,
        }
