"""Hooks of the core package: its settings model, its REST API and its pages' data."""

import platform
import sys

from dashboard import __version__
from dashboard.api import current_principal, hookimpl
from dashboard.auth import audit, embed_links, roles, tokens, users
from dashboard.core_settings import CoreSettings

from . import api


@hookimpl
def dashboard_settings_model(package):
    return CoreSettings


@hookimpl
def dashboard_setup(package):
    package.add_blueprint(api.create_blueprint(package))


@hookimpl
def dashboard_page_context(package, page):
    st = api.state()
    if page == "users":
        return {"users": users.list_users(st.db), "roles": roles.list_roles(st.db)}
    if page == "roles":
        return {"roles": roles.list_roles(st.db), "permissions": api.permission_catalogue(st)}
    if page == "tokens":
        show_all = current_principal.can("core.admin_view")
        return {"tokens": tokens.list_tokens(st.db, None if show_all else current_principal.user_id),
                "roles": roles.list_roles(st.db), "show_all": show_all}
    if page == "packages":
        return {"packages": st.registry.all_described()}
    if page == "settings":
        return {"forms": api.settings_forms(st)}
    if page == "embeds":
        return {"links": embed_links.list_links(st.db), "roles": roles.list_roles(st.db),
                "pages": api.embeddable_pages(st)}
    if page == "audit":
        return {"entries": audit.recent(st.db, 300)}
    if page == "about":
        return {"version": __version__, "python": sys.version.split()[0], "platform": platform.platform(),
                "packages": st.registry.all_described(), "database": st.db.engine.dialect.name,
                "async_mode": st.config.async_mode}
    if page == "account":
        return {"me": users.get_user(st.db, current_principal.name)}
    return {}
