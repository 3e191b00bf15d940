"""The package registry: loads every package, isolates failures, and answers the questions the
rest of the dashboard asks (which permissions exist, what is in the menu, is this page live)."""

from __future__ import annotations

import difflib
import logging
import threading
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Callable, Iterable, Protocol

import pluggy
from pydantic import BaseModel, ValidationError

from . import hookspecs, loader
from .manifest import Page
from .package import ACTIVE, DISABLED, SETTINGS_VERSION_KEY, Package

log = logging.getLogger("dashboard.cms")

# How often a process asks the database whether an admin changed a package's settings or
# switch (through any process): a change is seen everywhere within about this long.
SETTINGS_POLL_S = 1.0


class SharedChoices(Protocol):
    """An admin's choices for packages, shared by every process (storage/package_settings.py)."""

    def revision(self) -> int: ...

    def choices(self) -> tuple[int, dict[str, Any]]: ...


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
        self._boot_settings: dict[str, dict[str, Any]] = {}  # the settings file's and environment's
        self._applied: dict[str, dict[str, Any]] = {}  # the stored values each package's model came from
        self._shared: SharedChoices | None = None
        self._revision = 0
        self._next_poll = 0.0
        self._poll_lock = threading.Lock()

    # -- loading --------------------------------------------------------------------------
    def load(self, candidates: Iterable[loader.Candidate], raw_settings: dict[str, dict],
             disabled: Iterable[str] = (), shared: SharedChoices | None = None) -> None:
        """``raw_settings`` and ``disabled`` come from the settings file and environment; with
        ``shared``, an admin's choices in the database go over them (and are followed later)."""
        self._boot_settings = dict(raw_settings)
        self._raw_settings = dict(raw_settings)
        disabled = set(disabled)
        if shared is not None:
            self._shared = shared
            self._revision, choices = shared.choices()
            self._next_poll = time.monotonic() + SETTINGS_POLL_S
            self._raw_settings.update({p: c.settings for p, c in choices.items() if c.settings is not None})
            disabled |= {p for p, c in choices.items() if c.disabled}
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
            missing = self._missing_templates(pkg)
            if missing:
                pkg.fail(missing)
                continue
            self._load_hooks(pkg, cand)
        self.check_requires()
        self.check_page_permissions()

    @staticmethod
    def _missing_templates(pkg: Package) -> str | None:
        for page in pkg.manifest.pages:
            name = page.template or f"{page.id}.html"
            if not (pkg.templates_dir / name).is_file():
                return f"{loader.MANIFEST_FILE}: page {page.id!r}: its template templates/{name} does not exist"
        return None

    def check_requires(self) -> None:
        """Disable every package whose required packages are not all active (repeatedly: one
        disabled for this disables those that require it)."""
        changed = True
        while changed:
            changed = False
            for pkg in self.active():
                for needed in pkg.manifest.requires:
                    other = self.packages.get(needed)
                    if other is None or not other.active:
                        why = "not installed" if other is None else f"{other.state}"
                        self._unload(pkg, f"{loader.MANIFEST_FILE}: requires package {needed!r}, which is {why}")
                        changed = True
                        break

    def check_page_permissions(self) -> None:
        """A page's permission of another package ('pkg.verb') must be one that package declares."""
        known = set(self.permissions)
        for pkg in self.active():
            for page in pkg.manifest.pages:
                name = pkg.manifest.permission_name(page.permission)
                if name not in known:
                    self._unload(pkg, f"{loader.MANIFEST_FILE}: page {page.id!r}: permission {name!r} "
                                      "is not declared by any active package")
                    break

    def check_default_roles(self, known_roles: Iterable[str]) -> None:
        """Default grants must name existing roles (else the grant would silently be dropped)."""
        known = set(known_roles)
        for pkg in self.active():
            for perm in pkg.manifest.permissions:
                unknown = sorted(set(perm.roles) - known)
                if unknown:
                    self._unload(pkg, f"{loader.MANIFEST_FILE}: permission {perm.verb!r}: unknown role "
                                      f"{', '.join(map(repr, unknown))} (roles: {', '.join(sorted(known))})")
                    break
        self.check_requires()

    def _load_hooks(self, pkg: Package, cand: loader.Candidate) -> None:
        if cand.source != "bundled":  # bundled packages are held to it by import-linter (make test)
            leaks = loader.internal_imports(cand.folder)
            if leaks:
                return pkg.fail(f"{leaks[0]}: packages import only {loader.PUBLIC_MODULE} of the dashboard"
                                + (f" (and {len(leaks) - 1} more)" if len(leaks) > 1 else ""))
        try:
            loader.check_compatible(pkg.manifest)
            pkg.module = loader.import_hooks(pkg.manifest, cand)
            if pkg.module is not None:
                self.pm.register(pkg.module, name=pkg.id)
                misspelled = self._unknown_hooks(pkg)
                if misspelled:
                    return self._unload(pkg, misspelled)
            pkg.settings_model = self.call(pkg, "dashboard_settings_model")
            pkg.settings_version = self.call(pkg, "dashboard_settings_version") or 1
            if pkg.settings_model is not None:
                raw = self._raw_settings.get(pkg.id, {})
                self._validate_settings(pkg, self._migrated_settings(pkg, dict(raw)))
                self._applied[pkg.id] = raw
            for name, fn in (self.call(pkg, "dashboard_conditions") or {}).items():
                self.conditions[name] = fn
        except Exception as exc:
            self._unload(pkg, loader.describe_exception(exc))

    def _unknown_hooks(self, pkg: Package) -> str | None:
        """A hook name pluggy has no spec for is a typo that would be silently ignored."""
        try:
            self.pm.check_pending()
            return None
        except pluggy.PluginValidationError:
            hooks = [n for n in dir(hookspecs) if n.startswith("dashboard_")]
            unknown = sorted(c.name for c in self.pm.get_hookcallers(pkg.module) or [] if not c.has_spec())
            hints = [f"{name!r}" + (f" (did you mean {close[0]!r}?)" if (close := difflib.get_close_matches(name, hooks, 1)) else "")
                     for name in unknown]
            return f"{Path(pkg.module.__file__).name}: unknown hook {', '.join(hints)}"

    def _migrated_settings(self, pkg: Package, raw: dict[str, Any]) -> dict[str, Any]:
        """Stored values at the package's current settings version (values written before
        versions existed count as version 1)."""
        stored = raw.pop(SETTINGS_VERSION_KEY, 1)
        current = pkg.settings_version
        if not raw or stored == current:
            return raw
        if not isinstance(stored, int) or stored > current:
            raise ValueError(f"settings [packages.{pkg.id}] are version {stored!r}; this package knows up to {current}")
        migrated = self.call(pkg, "dashboard_settings_migrate", values=raw, from_version=stored)
        if not isinstance(migrated, dict):
            raise ValueError(f"settings [packages.{pkg.id}] are version {stored}, the package's are {current}, "
                             "and its dashboard_settings_migrate returned no values")
        return migrated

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
        self.follow_shared_choices()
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
        self.follow_shared_choices()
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
        self.follow_shared_choices()
        return self._settings.get(pkg_id)

    def replace_settings(self, pkg_id: str, model: BaseModel, stored: dict[str, Any] | None = None) -> None:
        """Use ``model`` from now on; ``stored`` are the values as saved (with their version)."""
        self._settings[pkg_id] = model
        if stored is not None:
            self._applied[pkg_id] = stored

    def switch(self, pkg: Package, enabled: bool) -> bool:
        """Enable or disable ``pkg`` in this process at once; True when enabling it needs a
        restart (a package this process started without was never set up)."""
        if not enabled and pkg.state == ACTIVE:
            pkg.state = DISABLED
        elif enabled and pkg.state == DISABLED:
            if not pkg.loaded:
                return True
            pkg.state = ACTIVE
        return False

    def follow_shared_choices(self, force: bool = False) -> None:
        """Take up what an admin chose through another process (at most every SETTINGS_POLL_S,
        one small read when nothing changed). A failed read keeps what is in use."""
        if self._shared is None or (not force and time.monotonic() < self._next_poll):
            return
        if not self._poll_lock.acquire(blocking=False):
            return  # another thread is reading them
        try:
            self._next_poll = time.monotonic() + SETTINGS_POLL_S
            try:
                if self._shared.revision() == self._revision:
                    return
                revision, choices = self._shared.choices()
            except Exception:
                log.warning("could not read the packages' shared settings; keeping those in use", exc_info=True)
                return
            for pkg in list(self.packages.values()):
                self._follow(pkg, choices.get(pkg.id))
            self._revision = revision
        finally:
            self._poll_lock.release()

    def _follow(self, pkg: Package, choice) -> None:
        if pkg.settings_model is not None and pkg.id in self._settings:
            stored = choice.settings if choice is not None and choice.settings is not None \
                else self._boot_settings.get(pkg.id, {})
            if stored != self._applied.get(pkg.id):
                try:
                    self._validate_settings(pkg, self._migrated_settings(pkg, dict(stored)))
                    self._applied[pkg.id] = stored
                except Exception as exc:  # e.g. saved by a newer version: this process keeps its own
                    log.warning("package %s: the shared settings are not used here: %s", pkg.id, exc)
        if pkg.id != "core":
            self.switch(pkg, enabled=not (choice is not None and choice.disabled))
