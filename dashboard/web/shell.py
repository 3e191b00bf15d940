"""The shell's own routes: home, login/logout, first-run setup, re-authentication, health and
the OpenAPI document. Package pages live in dashboard/cms/routes.py."""

from __future__ import annotations

from typing import Literal

from flask import Blueprint, abort, current_app, redirect, render_template, request, session, url_for
from flask_login import current_user, login_user, logout_user
from sqlalchemy import text

from .. import __version__
from ..auth import audit, sessions, setup_link, users
from ..auth.permissions import public, require, signed_in
from ..state import state
from .rest import ApiBlueprint, openapi_document
from pydantic import BaseModel


def safe_next(target: str | None) -> str:
    """Only local paths: never redirect to another site after login."""
    if not target or not target.startswith("/") or target.startswith("//") or "\\" in target:
        return url_for("shell.home")
    return request.script_root + target  # targets are app-relative paths (request.full_path)


def client_ip() -> str:
    return request.remote_addr or ""


def start_session(user: dict) -> None:
    st = state()
    lifetime = st.core_settings().session_hours * 3600
    sid = sessions.create(st.db, user["id"], lifetime, client_ip())
    session.clear()  # nothing from before the login survives it: a new CSRF token too
    login_user(principal_from_sid(sid))


def principal_from_sid(sid: str):
    from ..auth.identity import principal_for_session

    return principal_for_session(sid)


def create_shell_blueprint(limiter) -> Blueprint:
    bp = Blueprint("shell", __name__)

    def login_limit() -> str:
        return f"{state().core_settings().login_attempts_per_minute}/minute"

    def failed(response) -> bool:
        return response.status_code in (400, 401)

    @bp.route("/")
    @signed_in  # where every login lands: a role of package permissions only (no core.view) too
    def home():
        return render_template("home.html")

    @bp.route("/api/docs")
    @require("core.view")
    def api_docs():
        """The REST API reference, browsable (Swagger UI over /api/openapi.json)."""
        return render_template("api_docs.html")

    @bp.route("/login", methods=["GET", "POST"])
    @public
    @limiter.limit(login_limit, methods=["POST"], deduct_when=failed)
    @limiter.limit(login_limit, methods=["POST"], deduct_when=failed,
                   key_func=lambda: "user:" + request.form.get("username", "")[:64])
    def login():
        st = state()
        needs_setup = users.count_admins(st.db) == 0
        if request.method == "GET":
            if current_user.is_authenticated and current_user.kind == "session":
                return redirect(safe_next(request.args.get("next")))
            return render_template("login.html", needs_setup=needs_setup, next=request.args.get("next", ""))
        name = request.form.get("username", "")[:64]
        user = users.authenticate(st.db, name, request.form.get("password", "")[:1024])
        if user is None:
            audit.record(st.db, name or "?", "login", name, ok=False, ip=client_ip())
            return render_template("login.html", error="Wrong user name or password.", username=name,
                                   needs_setup=needs_setup, next=request.form.get("next", "")), 401
        start_session(user)
        audit.record(st.db, user["name"], "login", user["name"], ip=client_ip())
        return redirect(safe_next(request.form.get("next")))

    @bp.route("/logout", methods=["POST"])
    @signed_in
    def logout():
        st = state()
        if current_user.kind == "session":
            sessions.revoke(st.db, current_user.session_id)
            audit.record(st.db, current_user.name, "logout", current_user.name, ip=client_ip())
        logout_user()
        return redirect(url_for("shell.login"))

    @bp.route("/reauth", methods=["GET", "POST"])
    @signed_in  # a package's dangerous permission asks for it, whether or not the role has core.view
    def reauth():
        st = state()
        if current_user.kind != "session":
            abort(400, "only browser sessions re-authenticate")
        if request.method == "GET":
            return render_template("reauth.html", next=request.args.get("next", ""))
        user = users.authenticate(st.db, current_user.name, request.form.get("password", "")[:1024])
        if user is None:
            audit.record(st.db, current_user.name, "reauth", current_user.name, ok=False, ip=client_ip())
            return render_template("reauth.html", error="Wrong password.", next=request.form.get("next", "")), 401
        sessions.reauthenticated(st.db, current_user.session_id)
        audit.record(st.db, current_user.name, "reauth", current_user.name, ip=client_ip())
        return redirect(safe_next(request.form.get("next")))

    def setup_refused(response) -> bool:
        return response.status_code in (400, 403)  # a wrong token counts: guessing is limited

    def invalid_setup_link():
        audit.record(state().db, "anonymous", "setup", ok=False, ip=client_ip())
        return render_template("error.html", status=403, code="setup_link_invalid",
                               message="This setup link is invalid, expired or already used. "
                                       "Restart `dashboard serve` for a new one if no admin exists yet."), 403

    @bp.route("/setup", methods=["GET", "POST"])
    @public
    @limiter.limit(login_limit, deduct_when=setup_refused)
    def setup():
        st = state()
        token = request.values.get("token", "")
        if not setup_link.is_valid(st.db, token):
            return invalid_setup_link()
        if request.method == "GET":
            return render_template("setup.html", token=token)
        name = request.form.get("username", "")[:64]
        password = request.form.get("password", "")[:1024]
        if password != request.form.get("confirm", ""):
            return render_template("setup.html", token=token, username=name, error="The passwords differ."), 400
        try:
            users.check_new_account(name, password)
        except users.UserError as exc:
            return render_template("setup.html", token=token, username=name, error=str(exc)), 400
        claimed = setup_link.claim(st.db, token)  # of concurrent requests, one gets past here
        if claimed is None:
            return invalid_setup_link()
        try:
            user = users.create_user(st.db, name, password, "admin", request.form.get("display_name", "")[:128])
        except users.UserError as exc:
            setup_link.restore(st.db, claimed)
            return render_template("setup.html", token=token, username=name, error=str(exc)), 400
        audit.record(st.db, user["name"], "setup", user["name"], ip=client_ip())
        start_session(user)
        return redirect(url_for("shell.home"))

    return bp


class Pose(BaseModel):
    x: float
    y: float
    yaw: float


class Alert(BaseModel):
    id: str
    package: str
    level: Literal["warning", "danger"]
    message: str
    url: str | None = None


class RobotInfo(BaseModel):
    name: str
    address: str
    status: str
    backend: str | None
    type: str | None
    capabilities: list[str]
    latency_ms: float | None
    pose: Pose | None
    error: str | None


class Health(BaseModel):
    status: str
    version: str
    database: str
    packages_active: int
    packages_failed: int


def create_meta_api() -> ApiBlueprint:
    api = ApiBlueprint("meta", __name__)

    @api.get("/healthz", public=True, response=Health, summary="Liveness and basic health (no login)")
    def healthz():
        st = state()
        try:
            with st.db.transaction() as conn:
                conn.execute(text("SELECT 1"))
            database = "ok"
        except Exception:
            database = "error"
        failed = len([p for p in st.registry.all_described() if p["state"] == "error"])
        return Health(status="ok" if database == "ok" else "degraded", version=__version__,
                      database=database, packages_active=len(st.registry.active()), packages_failed=failed)

    @api.get("/api/robots", permission="core.view", response=list[RobotInfo],
             summary="The robots this dashboard knows, with their link status")
    def robots():
        return state().robots.for_principal(current_user).statuses()  # those the caller may see

    @api.get("/api/alerts", permission="core.view", response=list[Alert],
             summary="What the caller should be warned about on every page (packages' dashboard_alerts)")
    def alerts():
        st = state()
        out = []
        for pkg in st.registry.active():
            try:
                items = st.registry.call(pkg, "dashboard_alerts") or []
                out.extend(Alert(package=pkg.id, **item) for item in items)
            except Exception:  # one package's broken alerts must not hide the others'
                current_app.logger.exception("alerts of package %s failed", pkg.id)
        return out

    @api.get("/api/openapi.json", public=True, summary="This OpenAPI 3.1 document")
    def openapi():
        return openapi_document(current_app, "robot-dashboard", __version__)

    return api
