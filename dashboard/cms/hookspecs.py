"""The hooks a package's Python module may implement (pluggy). Every hook receives the
package's own ``Package`` object (``dashboard.api.Package``); mark implementations with
``@dashboard.api.hookimpl``. A hook that raises disables its package, never the dashboard."""

import pluggy

PROJECT = "robot_dashboard"
hookspec = pluggy.HookspecMarker(PROJECT)
hookimpl = pluggy.HookimplMarker(PROJECT)


@hookspec
def dashboard_settings_model(package):
    """Return a pydantic model class for this package's settings (drives the settings form)."""


@hookspec
def dashboard_settings_version(package):
    """Return the version (an int, default 1) of this package's settings model. Raise it when
    a change needs the stored values rewritten, and implement ``dashboard_settings_migrate``."""


@hookspec
def dashboard_settings_migrate(package, values, from_version):
    """Return ``values`` (a dict, as stored at ``from_version``) rewritten for the current
    version; called at load when the stored version is older. The result is then validated."""


@hookspec
def dashboard_migrations(package):
    """Return a list of ``dashboard.storage.Migration`` for this package's own tables."""


@hookspec
def dashboard_conditions(package):
    """Return ``{name: callable() -> bool}``: conditions that manifests can name."""


@hookspec
def dashboard_setup(package):
    """Register contributions: ``package.add_blueprint``, ``package.add_namespace``..."""


@hookspec
def dashboard_page_context(package, page):
    """Return extra template variables for one of this package's pages (``page`` is its id)."""


@hookspec
def dashboard_alerts(package):
    """Return what the current principal should be warned about now, on every page: a list of
    ``{"id", "level": "warning" | "danger", "message", "url" (optional)}``. Check permissions
    here; return nothing for principals that may not see it."""


@hookspec
def dashboard_shutdown(package):
    """Release what ``dashboard_setup`` acquired (threads, processes, connections)."""


@hookspec
def dashboard_cli_commands(package):
    """Return click commands or groups to add to the ``dashboard`` command line (``dashboard
    <name> ...``). The dashboard gives each of their commands a ``--data-dir`` option and runs it
    inside that installation's app context, with the live ``Package`` as the click context's
    ``obj`` (take it with ``@click.pass_obj``)."""
