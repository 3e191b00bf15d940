"""The ``dashboard`` command line. Every command takes ``--data-dir``."""

from __future__ import annotations

import getpass
import json
import logging
import shutil
import sys
import tempfile
from pathlib import Path

import click

from . import __version__
from .config import ConfigError, load_config

data_dir_option = click.option(
    "--data-dir", type=click.Path(file_okay=False, path_type=Path), default=None,
    help="Data directory (default: $DASHBOARD_DATA_DIR or ~/.local/share/robot-dashboard)",
)


def _config(data_dir, **cli):
    try:
        return load_config(data_dir, **cli)
    except ConfigError as exc:
        raise click.ClickException(str(exc)) from exc


def _database(config):
    from .auth import roles
    from .config import ensure_data_dir
    from .storage import Database, migrate
    from .storage.schema import CORE_MIGRATIONS

    ensure_data_dir(config)
    db = Database(config.effective_database_url)
    migrate(db, "core", CORE_MIGRATIONS)
    roles.ensure_builtin_roles(db)
    return db


def _fail(exc: Exception):
    raise click.ClickException(str(exc))


def _in_installation(package_id: str, command: click.Command) -> click.Command:
    """A package's command with ``--data-dir``, run in that installation's app context with
    the live package as ``ctx.obj`` (for groups: each of their commands)."""
    if isinstance(command, click.Group):
        for name, sub in list(command.commands.items()):
            command.commands[name] = _in_installation(package_id, sub)
        return command
    callback = command.callback

    def run(data_dir, **kwargs):
        from .app import create_app
        from .state import EXTENSION

        app = create_app(_config(data_dir))
        package = app.extensions[EXTENSION].registry.packages.get(package_id)
        if package is None or not package.active:
            raise click.ClickException(f"the package {package_id!r} is not active here"
                                       + (f": {package.error}" if package is not None and package.error else ""))
        with app.app_context():
            click.get_current_context().obj = package
            return callback(**kwargs)

    command.callback = run
    data_dir_option(command)  # click adds the option to a Command it decorates
    return command


def _package_commands() -> dict[str, click.Command]:
    """What packages add to the command line (hook ``dashboard_cli_commands``); bundled and
    installed packages, loaded without a web app."""
    from .cms import loader
    from .cms.registry import Registry

    registry = Registry()
    candidates, _ = loader.discover(None, safe_mode=False)
    registry.load(candidates, {})
    found: dict[str, click.Command] = {}
    for pkg in registry.active():
        try:
            commands = registry.call(pkg, "dashboard_cli_commands") or []
        except Exception as exc:  # a broken package must not break the command line
            logging.getLogger("dashboard").warning("package %s: no commands: %s", pkg.id, exc)
            continue
        for command in commands:
            found.setdefault(command.name, _in_installation(pkg.id, command))
    return found


class _WithPackageCommands(click.Group):
    def list_commands(self, ctx):
        return sorted(set(super().list_commands(ctx)) | set(_package_commands()))

    def get_command(self, ctx, name):
        return super().get_command(ctx, name) or _package_commands().get(name)


@click.group(cls=_WithPackageCommands, context_settings={"help_option_names": ["-h", "--help"]})
@click.version_option(__version__, prog_name="robot-dashboard")
def main():
    """robot-dashboard: the browser dashboard and IDE gateway for robots."""


def _server_options(command):
    """The production server's settings (``dashboard.server.ServerSettings``); each also from
    ``DASHBOARD_SERVER_<NAME>`` in the environment (docs/deploy.md)."""
    from .server import ServerSettings

    helps = {
        "threads": "Requests served at once, WebSockets and camera viewers included",
        "timeout": "Seconds before a stuck worker is restarted",
        "graceful-timeout": "Seconds requests in flight get after SIGTERM",
        "keepalive": "Seconds an idle HTTP connection is kept open, and the longest pause within a request head",
        "limit-request-line": "Longest request line in bytes (longer: 414)",
        "limit-request-fields": "Most header fields per request (more: 431)",
        "limit-request-field-size": "Longest header field in bytes (longer: 431)",
    }
    # gunicorn caps these two silently (its parser's MAX_REQUEST_LINE and MAX_HEADERS): refused instead
    highest = {"limit_request_line": 8190, "limit_request_fields": 32768}
    for name, text in reversed(helps.items()):
        field = name.replace("-", "_")
        command = click.option(f"--{name}", field, type=click.IntRange(min=1, max=highest.get(field)),
                               default=getattr(ServerSettings, field), show_default=True,
                               envvar=f"DASHBOARD_SERVER_{field.upper()}", help=text)(command)
    return command


@main.command()
@data_dir_option
@click.option("--host", default=None, help="Address to bind (default 127.0.0.1: this machine only)")
@click.option("--port", type=int, default=None, help="Port (default 8000)")
@click.option("--safe-mode", is_flag=True, default=None, help="Load bundled packages only")
@click.option("--public-url", default=None, help="Base URL people use, for printed links")
@click.option("--log-level", type=click.Choice(["debug", "info", "warning", "error"]), default=None)
@click.option("--robot", "robots", multiple=True, metavar="unix:PATH|tcp:HOST:PORT|tls:HOST:PORT[,more]",
              help="Robot agent(s) to connect to (repeatable or comma-separated)")
@click.option("--robot-token-file", type=click.Path(dir_okay=False, path_type=Path), default=None,
              help="File with the robot link token")
@click.option("--max-request-bytes", type=click.IntRange(min=1024), default=None,
              help="Largest request body in bytes (setting max_request_bytes; larger: 413)")
@click.option("--dev", is_flag=True, help="Werkzeug's development server instead of gunicorn: for development only")
@_server_options
def serve(data_dir, host, port, safe_mode, public_url, log_level, robots, robot_token_file, max_request_bytes,
          dev, **server):
    """Start the dashboard (prints a setup link while no admin exists)."""
    from .server import ServerSettings, configure_logging, serve as run

    addresses = [a.strip() for item in robots for a in item.split(",") if a.strip()] or None
    config = _config(data_dir, host=host, port=port, safe_mode=safe_mode, public_url=public_url,
                     log_level=log_level, robots=addresses, robot_token_file=robot_token_file,
                     max_request_bytes=max_request_bytes)
    configure_logging(config.log_level)
    run(config, ServerSettings(**server), dev=dev)


# -- users ---------------------------------------------------------------------------------------

@main.group()
def users():
    """Manage user accounts."""


def _read_password(prompt: str = "Password") -> str:
    if not sys.stdin.isatty():
        return sys.stdin.readline().rstrip("\r\n")
    first = getpass.getpass(f"{prompt}: ")
    if getpass.getpass("Repeat: ") != first:
        raise click.ClickException("the passwords differ")
    return first


@users.command("add")
@data_dir_option
@click.argument("name")
@click.option("--role", required=True, help="viewer, operator, developer, admin or a custom role")
@click.option("--display-name", default="")
def users_add(data_dir, name, role, display_name):
    """Add a user; the password is read from standard input when it is not a terminal."""
    from .auth import audit, users as accounts

    db = _database(_config(data_dir))
    try:
        user = accounts.create_user(db, name, _read_password(), role, display_name)
    except accounts.UserError as exc:
        _fail(exc)
    audit.record(db, "cli", "user_add", name, role=role)
    click.echo(f"added {user['name']} ({user['role']})")


@users.command("list")
@data_dir_option
@click.option("--json", "as_json", is_flag=True)
def users_list(data_dir, as_json):
    """List users."""
    from .auth import users as accounts

    rows = accounts.list_users(_database(_config(data_dir)))
    if as_json:
        click.echo(json.dumps(rows))
        return
    for u in rows:
        click.echo(f"{u['name']:24} {u['role']:12} {u['display_name']}")


@users.command("set-role")
@data_dir_option
@click.argument("name")
@click.argument("role")
def users_set_role(data_dir, name, role):
    """Change a user's role."""
    from .auth import audit, users as accounts

    db = _database(_config(data_dir))
    try:
        accounts.set_role(db, name, role)
    except accounts.UserError as exc:
        _fail(exc)
    audit.record(db, "cli", "role_change", name, new=role)
    click.echo(f"{name} is now {role}")


@users.command("set-password")
@data_dir_option
@click.argument("name")
def users_set_password(data_dir, name):
    """Set a user's password (from standard input when it is not a terminal)."""
    from .auth import audit, users as accounts

    db = _database(_config(data_dir))
    try:
        accounts.set_password(db, name, _read_password("New password"))
    except accounts.UserError as exc:
        _fail(exc)
    audit.record(db, "cli", "password_reset", name)
    click.echo(f"password of {name} changed; their sessions ended")


@users.command("remove")
@data_dir_option
@click.argument("name")
def users_remove(data_dir, name):
    """Remove a user (never the last admin)."""
    from .auth import audit, users as accounts

    db = _database(_config(data_dir))
    try:
        accounts.remove_user(db, name)
    except accounts.UserError as exc:
        _fail(exc)
    audit.record(db, "cli", "user_remove", name)
    click.echo(f"removed {name}")


# -- tokens --------------------------------------------------------------------------------------

@main.group()
def tokens():
    """Manage API tokens."""


@tokens.command("create")
@data_dir_option
@click.option("--user", "user_name", required=True)
@click.option("--role", default=None, help="Default: the user's role")
@click.option("--name", default="", help="What the token is for")
@click.option("--expires-days", type=float, default=None)
def tokens_create(data_dir, user_name, role, name, expires_days):
    """Create a token; the token itself is the last line of the output."""
    from .auth import audit, tokens as api_tokens, users as accounts

    db = _database(_config(data_dir))
    user = accounts.get_user(db, user_name)
    if user is None:
        _fail(ValueError(f"no user {user_name!r}"))
    try:
        secret, info = api_tokens.create(db, user["id"], role or user["role"], name,
                                         expires_days * 86400 if expires_days else None)
    except api_tokens.TokenError as exc:
        _fail(exc)
    audit.record(db, "cli", "token_create", info["id"], owner=user_name, role=info["role"])
    click.echo(f"token {info['id']} for {user_name} with role {info['role']} (shown once):")
    click.echo(secret)


@tokens.command("list")
@data_dir_option
@click.option("--user", "user_name", default=None)
def tokens_list(data_dir, user_name):
    """List tokens (never their secrets)."""
    from .auth import tokens as api_tokens, users as accounts

    db = _database(_config(data_dir))
    user_id = None
    if user_name:
        user = accounts.get_user(db, user_name)
        if user is None:
            _fail(ValueError(f"no user {user_name!r}"))
        user_id = user["id"]
    for t in api_tokens.list_tokens(db, user_id):
        state = "revoked" if t["revoked_at"] else "active"
        click.echo(f"{t['id']}  {t['user']:16} {t['role']:10} {state:8} {t['name']}")


@tokens.command("revoke")
@data_dir_option
@click.argument("token_id")
def tokens_revoke(data_dir, token_id):
    """Revoke a token by its id."""
    from .auth import audit, tokens as api_tokens

    db = _database(_config(data_dir))
    try:
        api_tokens.revoke(db, token_id)
    except api_tokens.TokenError as exc:
        _fail(exc)
    audit.record(db, "cli", "token_revoke", token_id)
    click.echo(f"revoked {token_id}")


# -- packages ------------------------------------------------------------------------------------

@main.group()
def packages():
    """Inspect packages."""


def _print_packages(rows) -> None:
    for p in rows:
        line = f"{p['id']:16} {p['version']:10} {p['source']:10} {p['state']}"
        click.echo(line + (f"  {p['error']}" if p["error"] else ""))


@packages.command("list")
@data_dir_option
@click.option("--safe-mode", is_flag=True, default=None)
def packages_list(data_dir, safe_mode):
    """List every package found and its state."""
    from .app import create_app
    from .state import EXTENSION

    app = create_app(_config(data_dir, safe_mode=safe_mode))
    _print_packages(app.extensions[EXTENSION].registry.all_described())


@packages.command("check")
@click.argument("path", required=False, type=click.Path(exists=True, file_okay=False, path_type=Path))
@data_dir_option
def packages_check(path, data_dir):
    """Load a package folder (or every package) in a scratch dashboard and report problems."""
    from .app import create_app
    from .state import EXTENSION

    with tempfile.TemporaryDirectory(prefix="dashboard-check-") as tmp:
        if path is not None:
            pkgs = Path(tmp) / "packages"
            pkgs.mkdir()
            shutil.copytree(path, pkgs / path.resolve().name)
            config = _config(Path(tmp) / "data", packages_dir=pkgs)
        else:
            config = _config(data_dir)
        app = create_app(config)
        rows = app.extensions[EXTENSION].registry.all_described()
        if path is not None:
            rows = [r for r in rows if r["source"] == "folder"]
        _print_packages(rows)
        if not rows or any(r["state"] == "error" for r in rows):
            sys.exit(1)


@main.command("config")
@data_dir_option
def show_config(data_dir):
    """Print the effective configuration (secrets hidden)."""
    config = _config(data_dir)
    data = json.loads(config.model_dump_json())
    if data.get("secret_key"):
        data["secret_key"] = "***"
    click.echo(json.dumps(data, indent=2))


if __name__ == "__main__":
    main()
