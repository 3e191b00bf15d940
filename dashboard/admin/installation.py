"""This installation: its packages (enable, disable), their settings (validated by each
package's model, kept in the database, applied at once here and within a second by every other
process on the database: see cms/registry.py) and what it runs."""

from __future__ import annotations

import platform
import sys

from pydantic import ValidationError

from .. import __version__
from ..cms.package import SETTINGS_VERSION_KEY
from ..config import read_settings_file, update_settings_file
from ..errors import Conflict, NotFound, Invalid
from ..state import state
from ..storage.package_settings import PackageSettings
from ..web.rest import validation_details
from .accounts import record


def describe_packages() -> list[dict]:
    """Every package found, with its state and, when it failed, why."""
    return state().registry.all_described()


def _settings_of(pkg_id: str):
    pkg = state().registry.packages.get(pkg_id)
    if pkg is None or pkg.settings_model is None or pkg.settings is None:
        raise NotFound(f"settings of {pkg_id!r} not found")
    return pkg


def package_settings(pkg_id: str) -> dict:
    """``{package, values, schema}`` of a package with a settings model."""
    pkg = _settings_of(pkg_id)
    return {"package": pkg_id, "values": pkg.settings.model_dump(mode="json"),
            "schema": pkg.settings_model.model_json_schema()}


def settings_forms() -> list[dict]:
    """One form per active package with settings: the package, its schema and current values."""
    return [{"package": pkg, "schema": pkg.settings_model.model_json_schema(),
             "values": pkg.settings.model_dump(mode="json") if pkg.settings else {}}
            for pkg in state().registry.active() if pkg.settings_model is not None]


def update_package_settings(by, pkg_id: str, values: dict) -> dict:
    st = state()
    pkg = _settings_of(pkg_id)
    try:
        model = pkg.settings_model.model_validate(values)
    except ValidationError as exc:
        raise Invalid("the settings are invalid", code="invalid_settings", details=validation_details(exc)) from exc
    stored = {**model.model_dump(mode="json"), SETTINGS_VERSION_KEY: pkg.settings_version}
    PackageSettings(st.db).save_settings(pkg_id, stored, _name(by))
    st.registry.replace_settings(pkg_id, model, stored)
    record(by, "settings_change", pkg_id, keys=sorted(values))
    return package_settings(pkg_id)


def set_package_enabled(by, pkg_id: str, enabled: bool) -> dict:
    """Disabling hides the package at once, in every process on the database. Enabling one
    that a process started without (disabled then) needs a restart of that process; enabling
    one this process's settings file disables also takes it out of that file."""
    st = state()
    pkg = st.registry.packages.get(pkg_id)
    if pkg is None:
        raise NotFound(f"no package {pkg_id!r}")
    if pkg_id == "core":
        raise Conflict("the core package cannot be disabled")
    PackageSettings(st.db).save_disabled(pkg_id, not enabled, _name(by))
    if enabled:  # the file's list is this process's own (e.g. packages that run in the primary only)
        listed = read_settings_file(st.config.settings_file).get("disabled_packages", [])
        if pkg_id in listed:
            update_settings_file(st.config.settings_file, ("disabled_packages",),
                                 sorted(set(listed) - {pkg_id}))
    restart = st.registry.switch(pkg, enabled)
    record(by, "package_enable" if enabled else "package_disable", pkg_id)
    return {"id": pkg_id, "state": pkg.state, "restart_required": restart}


def _name(by) -> str:
    return getattr(by, "name", "system")  # as the audit log names them


def about() -> dict:
    """What this dashboard runs: versions, platform, database, async mode and packages."""
    st = state()
    return {"version": __version__, "python": sys.version.split()[0], "platform": platform.platform(),
            "packages": st.registry.all_described(), "database": st.db.engine.dialect.name,
            "async_mode": st.config.async_mode}
