"""The application factory: configuration -> storage -> packages -> web app."""

from __future__ import annotations

import logging

from flask import Flask, abort, request
from flask_limiter import Limiter
from flask_limiter.util import get_remote_address
from jinja2 import ChoiceLoader, FileSystemLoader, PrefixLoader
from werkzeug.middleware.proxy_fix import ProxyFix

from . import __version__
from .auth import roles
from .auth.identity import login_manager
from .auth.permissions import enforce_declared
from .cms import loader
from .cms.registry import Registry
from .cms.routes import RESERVED_IDS, bp as cms_blueprint
from .config import Config, ensure_data_dir, load_config, secret_key
from .paths import STATIC_DIR, TEMPLATES_DIR
from .state import EXTENSION, DashboardState, state
from .storage import Database, migrate
from .storage.package_settings import PackageSettings
from .storage.shared_secret import shared_secret
from .storage.schema import CORE_MIGRATIONS
from .web import errors, rest, security
from .web.direct_emit import DirectEmitter
from .web.realtime import CoreNamespace, make_socketio, same_origin_or_embed
from .web.robot_status import EXTENSION as ROBOT_STATUS
from .web.shell import create_meta_api, create_shell_blueprint

log = logging.getLogger("dashboard")


def create_app(config: Config | None = None) -> Flask:
    config = config or load_config()
    ensure_data_dir(config)
    app = Flask("dashboard", template_folder=str(TEMPLATES_DIR), static_folder=str(STATIC_DIR))
    db = Database(config.effective_database_url)
    migrate(db, "core", CORE_MIGRATIONS)
    roles.ensure_builtin_roles(db)
    app.config.update(
        SECRET_KEY=_signing_key(config, db),
        MAX_CONTENT_LENGTH=config.max_request_bytes,
        RATELIMIT_STORAGE_URI=config.rate_limit_storage,
        RATELIMIT_HEADERS_ENABLED=True,
    )

    registry = _load_packages(config, db, [r["name"] for r in roles.list_roles(db)])
    st = DashboardState(config=config, db=db, registry=registry, secret_key=app.config["SECRET_KEY"])
    app.extensions[EXTENSION] = st

    login_manager.init_app(app)
    security.register(app)
    errors.register(app)
    st.limiter = Limiter(get_remote_address, app=app)
    st.socketio = make_socketio(config.async_mode, config.message_queue,
                                same_origin_or_embed(lambda: st.core_settings().embed_origins))
    st.socketio.init_app(app)
    security.secure_socketio_responses(app)
    st.direct = DirectEmitter(st.socketio)

    app.register_blueprint(create_shell_blueprint(st.limiter))
    app.register_blueprint(create_meta_api())
    app.register_blueprint(cms_blueprint)
    st.socketio.on_namespace(CoreNamespace())

    st.robots, app.extensions[ROBOT_STATUS] = _robots(config, st, app)
    with app.app_context():  # hooks may use the package's services (db, robots, settings)
        _mount_packages(app, st)
    rest.limit_per_principal(app, st.limiter, lambda: st.core_settings().api_requests_per_minute)
    roles.seed_default_grants(db, registry.default_grants())

    app.jinja_env.loader = ChoiceLoader([
        FileSystemLoader(str(TEMPLATES_DIR)),
        PrefixLoader({p.id: FileSystemLoader(str(p.templates_dir)) for p in registry.active()}),
    ])
    app.context_processor(_shell_context)
    enforce_declared(app)

    if config.proxy_fix.enabled:  # outermost, so Socket.IO's origin check sees the fixed environ
        pf = config.proxy_fix
        app.wsgi_app = ProxyFix(app.wsgi_app, x_for=pf.x_for, x_proto=pf.x_proto, x_host=pf.x_host,
                                x_port=pf.x_port, x_prefix=pf.x_prefix)
    return app


def _signing_key(config: Config, db: Database) -> str:
    """The configured secret_key; else, on a database other processes share, one key kept in
    it (made by the first process), so a session or embed link signed by one process is valid
    in all; else the generated file in the data dir."""
    if config.secret_key or not db.shared:
        return secret_key(config)
    return shared_secret(db, "secret_key")


def _robots(config: Config, st: DashboardState, app: Flask) -> tuple:
    """Links to the configured robot agents (they connect in the background once started), and
    what tells the open shells of their changes."""
    from .robots.registry import Robots
    from .web.robot_status import RobotStatusPush

    def changed(link):  # tell the open shells about online/offline (no pose: that would keep telemetry coming)
        pushes.push(st.robots.statuses(with_pose=False))  # each shell the robots it may see

    pushes = RobotStatusPush(st.socketio, app)
    return Robots.from_config(config, on_change=changed), pushes


def _load_packages(config: Config, db: Database, known_roles: list[str]) -> Registry:
    registry = Registry()
    candidates, broken = loader.discover(config.effective_packages_dir, config.safe_mode)
    registry.broken.extend(broken)
    # an admin's choices (in the database, shared by every process) over the file's and environment's
    registry.load(candidates, config.packages, config.disabled_packages, shared=PackageSettings(db))
    for pkg in list(registry.active()):
        if pkg.id in RESERVED_IDS:
            pkg.fail(f"the id {pkg.id!r} is reserved by the dashboard")
    registry.check_default_roles(known_roles)
    return registry


def _mount_packages(app: Flask, st: DashboardState) -> None:
    """Run each package's setup and mount what it contributed; a failure disables only it."""
    registry = st.registry
    for pkg in registry.active():
        try:
            steps = registry.call(pkg, "dashboard_migrations")
            if steps:
                migrate(st.db, pkg.id, steps)
        except Exception as exc:
            pkg.fail(f"migrations failed: {loader.describe_exception(exc)}")
            continue
        if not registry.setup(pkg):
            continue
        try:
            for bp in pkg._blueprints:
                app.register_blueprint(bp, url_prefix=f"/api/{pkg.id}")
            for bp in pkg._mounts:
                app.register_blueprint(bp, url_prefix=f"/{pkg.id}")
            for ns in pkg._namespaces:
                st.socketio.on_namespace(ns)
        except Exception as exc:
            pkg.fail(f"cannot mount contributions: {loader.describe_exception(exc)}")
    registry.check_requires()  # a package whose setup failed takes those that require it along
    owners = {bp.name: pkg for pkg in registry.packages.values() for bp in pkg._blueprints + pkg._mounts}

    @app.before_request
    def _package_must_be_active():
        pkg = owners.get(request.blueprint or "")
        registry.follow_shared_choices()  # disabled through another process?
        if pkg is not None and not pkg.active:
            abort(404, f"package {pkg.id!r} is {pkg.state}")


def _shell_context() -> dict:
    from flask import url_for
    from flask_login import current_user

    st = state()
    return {
        "version": __version__,
        "site_name": st.core_settings().site_name,
        "menu": st.registry.menu_for(current_user, url_for),
        # the bar shows no pose, and only the robots the user may see
        "robots": st.robots.for_principal(current_user).statuses(with_pose=False) if current_user.is_authenticated
        else [],
        "current_user": current_user,
    }
