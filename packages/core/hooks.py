"""Hooks of the core package: its settings model, its REST API and its pages' data, all through
the public API (``dashboard.api.admin``), like any other package."""

from dashboard.api import CoreSettings, admin, current_principal, hookimpl

from . import api


@hookimpl
def dashboard_settings_model(package):
    return CoreSettings


@hookimpl
def dashboard_setup(package):
    package.add_blueprint(api.create_blueprint(package))


@hookimpl
def dashboard_page_context(package, page):
    accounts, embeds, installation = admin.accounts, admin.embeds, admin.installation
    if page == "users":
        return {"users": accounts.list_users(), "roles": accounts.list_roles()}
    if page == "roles":
        return {"roles": accounts.list_roles(), "permissions": accounts.permission_catalogue()}
    if page == "tokens":
        show_all = current_principal.can("core.admin_view")
        return {"tokens": accounts.list_tokens(current_principal, everyone=show_all),
                "roles": accounts.list_roles(), "show_all": show_all}
    if page == "packages":
        return {"packages": installation.describe_packages()}
    if page == "settings":
        return {"forms": installation.settings_forms()}
    if page == "embeds":
        return {"links": embeds.list_links(), "roles": accounts.list_roles(), "pages": embeds.embeddable_pages()}
    if page == "audit":
        return {"entries": accounts.recent_audit(300)}
    if page == "about":
        return installation.about()
    if page == "account":
        return {"me": accounts.find_user(current_principal.name)}
    return {}
