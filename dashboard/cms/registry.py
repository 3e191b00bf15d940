"""The package registry: loads every package, isolates failures, and answers the questions the
rest of the dashboard asks (which permissions exist, what is in the menu, is this page live)."""

from __future__ import annotations

import logging
from dataclasses import dataclass
from typing import Any, Callable, Iterable

import pluggy
from pydantic import BaseModel, ValidationError

from . import hookspecs, loader
from .manifest import Page
from .package import ACTIVE, DISABLED, Package

log = logging.getLogger("dashboard.cms")


@dataclass(frozen=True)
class MenuItem:
    label: str
    url: str
    icon: str | None
    order: int
    package: str
    page: str


class Registry:
    def __init__(self):
        self.pm = pluggy.PluginManager(hookspecs.PROJECT)
        self.pm.add_hookspecs(hookspecs)
        self.packages: dict[str, Package] = {}
        self.broken: list[loader.Broken] = []
        self.conditions: dict[str, Callable[[], bool]] = {"always": lambda: True}
        self._settings: dict[str, BaseModel] = {}
        self._raw_settings: dict[str, dict[str, Any]] = {}

    # -- loading --------------------------------------------------------------------------
    def load(self, candidates: Iterable[loader.Candidate], raw_settings: dict[str, dict],
             disabled: Iterable[str] = ()) -> None:
        self._raw_settings = dict(raw_settings)
        disabled = set(disabled)
        for cand in candidates:
            try:
                manifest = loader.read_manifest(cand.folder)
            except ValueError as exc:
                self.broken.append(loader.Broken(cand.folder.name, cand.folder, cand.source, str(exc)))
                continue
            if manifest.id in self.packages:
                other = self.packages[manifest.id]
                self.broken.append(loader.Broken(
                    manifest.id, cand.folder, cand.source,
                    f"id {manifest.id!r} is already used by {other.folder} ({other.source}); skipped"))
                continue
            pkg = Package(manifest, cand.folder, cand.source, self)
            self.packages[pkg.id] = pkg
            if pkg.id in disabled and pkg.id != "core":
                pkg.state = DISABLED
                continue
            self._load_hooks(pkg, cand)

    def _load_hooks(self, pkg: Package, cand: loader.Candidate) -> None:
        try:
            loader.check_compatible(pkg.manifest)
            pkg.module = loader.import_hooks(pkg.manifest, cand)
            if pkg.module is not None:
                self.pm.register(pkg.module, name=pkg.id)
            pkg.settings_model = self.call(pkg, "dashboard_settings_model")
            if pkg.settings_model is not None:
                self._validate_settings(pkg, self._raw_settings.get(pkg.id, {}))
            for name, fn in (self.call(pkg, "dashboard_conditions") or {}).items():
                self.conditions[name] = fn
        except Exception as exc:
            self._unload(pkg, loader.describe_exception(exc))

    def _unload(self, pkg: Package, message: str) -> None:
        pkg.fail(message)
        if pkg.module is not None and self.pm.is_registered(pkg.module):
            self.pm.unregister(pkg.module)

    def call(self, pkg: Package, hook: str, **kwargs) -> Any:
        """Call one package's implementation of ``hook`` (pluggy validated its signature)."""
        for impl in getattr(self.pm.hook, hook).get_hookimpls():
            if impl.plugin_name == pkg.id:
                args = {"package": pkg, **kwargs}
                return impl.function(**{k: args[k] for k in impl.argnames})
        return None

    def setup(self, pkg: Package) -> bool:
        """Run ``dashboard_setup``; on failure the package is disabled and nothing it added is kept."""
        if not pkg.active:
            return False
        try:
            self.call(pkg, "dashboard_setup")
            pkg.loaded = True
            return True
        except Exception as exc:
            pkg._blueprints.clear()
            pkg._mounts.clear()
            pkg._namespaces.clear()
            self._unload(pkg, loader.describe_exception(exc))
            return False

    def shutdown(self) -> None:
        for pkg in self.active():
            try:
                self.call(pkg, "dashboard_shutdown")
            except Exception:
                log.exception("package %s failed to shut down", pkg.id)

    # -- questions ------------------------------------------------------------------------
    def active(self) -> list[Package]:
        return [p for p in self.packages.values() if p.state == ACTIVE]

    def all_described(self) -> list[dict]:
        return [p.describe() for p in self.packages.values()] + [b.describe() for b in self.broken]

    @property
    def permissions(self) -> dict[str, tuple[Package, Any]]:
        return {pkg.permission(p.verb): (pkg, p) for pkg in self.active() for p in pkg.manifest.permissions}

    @property
    def dangerous_permissions(self) -> set[str]:
        return {name for name, (_, p) in self.permissions.items() if p.dangerous}

    def default_grants(self) -> dict[str, list[str]]:
        return {name: list(p.roles) for name, (_, p) in self.permissions.items()}

    def conditions_met(self, names: Iterable[str]) -> str | None:
        """None when every condition holds, else the name of the first that does not."""
        for name in names:
            fn = self.conditions.get(name)
            try:
                if fn is None or not fn():
                    return name
            except Exception:
                log.exception("condition %s raised", name)
                return name
        return None

    def page(self, pkg_id: str, page_id: str) -> tuple[Package, Page] | None:
        pkg = self.packages.get(pkg_id)
        if pkg is None or not pkg.active:
            return None
        for page in pkg.manifest.pages:
            if page.id == page_id:
                return pkg, page
        return None

    def page_available(self, pkg: Package, page: Page) -> str | None:
        """None when the page can be shown, else why not."""
        failed = self.conditions_met([*pkg.manifest.conditions, *page.conditions])
        return None if failed is None else f"condition {failed!r} is not met"

    def package_inactive_reason(self, pkg: Package) -> str | None:
        failed = self.conditions_met(pkg.manifest.conditions)
        return None if failed is None else f"condition {failed!r} is not met"

    def menu_for(self, principal, url_for: Callable[..., str]) -> list[tuple[str, list[MenuItem]]]:
        sections: dict[str, list[MenuItem]] = {}
        for pkg in self.active():
            for page in pkg.manifest.pages:
                if page.menu is None or not principal.can(pkg.manifest.permission_name(page.permission)):
                    continue
                if self.page_available(pkg, page) is not None:
                    continue
                sections.setdefault(page.menu.section, []).append(MenuItem(
                    page.menu.label or page.title, url_for("cms.page", pkg=pkg.id, page=page.id),
                    page.menu.icon, page.menu.order, pkg.id, page.id))
        ordered = sorted(sections.items(), key=lambda kv: (min(i.order for i in kv[1]), kv[0]))
        return [(name, sorted(items, key=lambda i: (i.order, i.label))) for name, items in ordered]

    # -- settings -------------------------------------------------------------------------
    def _validate_settings(self, pkg: Package, raw: dict[str, Any]) -> BaseModel:
        try:
            model = pkg.settings_model.model_validate(raw)
        except ValidationError as exc:
            problems = "; ".join(f"{'.'.join(map(str, e['loc']))}: {e['msg']}" for e in exc.errors())
            raise ValueError(f"settings [packages.{pkg.id}] are invalid: {problems}") from exc
        self._settings[pkg.id] = model
        return model

    def settings(self, pkg_id: str) -> BaseModel | None:
        return self._settings.get(pkg_id)

    def replace_settings(self, pkg_id: str, model: BaseModel) -> None:
        self._settings[pkg_id] = model
