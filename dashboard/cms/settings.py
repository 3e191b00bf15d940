"""Changing package settings and the enabled set from the browser: validated by the package's
model, written atomically to the settings file, applied at once."""

from __future__ import annotations

from pydantic import ValidationError

from ..config import read_settings_file, update_settings_file
from ..web.rest import ApiError, validation_details


def update_package_settings(st, pkg_id: str, values: dict):
    pkg = st.registry.packages.get(pkg_id)
    if pkg is None or pkg.settings_model is None:
        raise ApiError(404, "not_found", f"package {pkg_id!r} has no settings")
    try:
        model = pkg.settings_model.model_validate(values)
    except ValidationError as exc:
        raise ApiError(422, "invalid_settings", "the settings are invalid", validation_details(exc)) from exc
    update_settings_file(st.config.settings_file, ("packages", pkg_id), model.model_dump(mode="json"))
    st.registry.replace_settings(pkg_id, model)
    return model


def set_package_enabled(st, pkg_id: str, enabled: bool) -> dict:
    """Disabling hides the package at once; enabling one that was not loaded needs a restart."""
    from .package import ACTIVE, DISABLED

    pkg = st.registry.packages.get(pkg_id)
    if pkg is None:
        raise ApiError(404, "not_found", f"no package {pkg_id!r}")
    if pkg_id == "core":
        raise ApiError(409, "conflict", "the core package cannot be disabled")
    data = read_settings_file(st.config.settings_file)
    disabled = set(data.get("disabled_packages", []))
    disabled = disabled - {pkg_id} if enabled else disabled | {pkg_id}
    update_settings_file(st.config.settings_file, ("disabled_packages",), sorted(disabled))
    restart = False
    if not enabled and pkg.state == ACTIVE:
        pkg.state = DISABLED
    elif enabled and pkg.state == DISABLED:
        if pkg.loaded:
            pkg.state = ACTIVE
        else:
            restart = True
    return {"id": pkg_id, "state": pkg.state, "restart_required": restart}
