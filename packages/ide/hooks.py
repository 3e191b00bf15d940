"""IDE gateway hooks: the services REST API, the ``/ide/<service>/`` proxy, the launch page."""

from __future__ import annotations

import secrets
import urllib.parse
from typing import Literal

from flask import Blueprint, abort, redirect, request, url_for
from pydantic import BaseModel, Field

from dashboard.api import ApiBlueprint, ApiError, allow_framing_from, audit, check, current_principal, hookimpl, \
    not_found, require_dynamic, same_origin_only, still_valid

from . import proxy
from .instances import READY, Manager, StartRefused
from .runners.docker import DockerRunner
from .runners.local import LocalRunner
from .services import discover


class Settings(BaseModel):
    runner: Literal["auto", "local", "docker"] = Field(
        "auto", title="Runner", description="auto: Docker when the image is on this machine, else local processes")
    idle_minutes: float = Field(30, gt=0, le=24 * 60, title="Stop a service after this many idle minutes")
    max_instances: int = Field(4, ge=1, le=64, title="Most IDE services running at once")
    workspace_root: str = Field("", title="Workspaces folder", description="Default: <data dir>/package-data/ide/workspaces")
    programs: dict[str, str] = Field(default_factory=dict, title="Program paths",
                                     description="e.g. code-server = /opt/code-server/bin/code-server")
    docker_url: str = Field("", title="Docker engine URL", description="Default: DOCKER_HOST or the local socket")
    docker_image: str = Field("robot-dashboard/ide:latest", title="Docker image for services")
    docker_memory_mb: int = Field(2048, ge=64, le=65536, title="Memory limit per container (MB)")
    docker_cpus: float = Field(1.5, gt=0, le=64, title="CPU limit per container (cores)")
    docker_pids: int = Field(512, ge=16, le=65536, title="Process limit per container")
    docker_user: str = Field("", title="User inside the container (default: the image's)")
    docker_mounts: list[str] = Field(default_factory=list, title="Extra mounts (host:container[:ro|rw])")


class ServiceState(BaseModel):
    id: str
    title: str
    description: str
    scope: str
    state: str  # stopped | starting | ready | failed
    error: str | None = None
    problems: list[str] = Field(default_factory=list, description="Why it cannot start on this machine")
    runner: str | None = None
    url: str = Field(description="Where the launch link opens (through the proxy)")
    started_at: float | None = None
    ready_at: float | None = None
    idle_s: float | None = None


class Logs(BaseModel):
    service: str
    text: str


_managers: dict[str, Manager] = {}


def manager() -> Manager:
    return _managers["ide"]


def _spec(service: str):
    spec = manager().specs.get(service)
    if spec is None:
        raise not_found(f"IDE service {service!r}")
    return spec


def _proxy_prefix(service: str) -> str:
    return url_for("ide_mount.proxy_root", service=service)  # the services are declared, so it exists


def describe(spec, user: str) -> dict:
    mgr = manager()
    inst = mgr.get(spec, user)
    open_path = spec.open_path.format(proxy_path=_proxy_prefix(spec.id).lstrip("/")).lstrip("/")
    runner, problems = mgr.placement(spec) if inst is None else (inst.runner, [])
    out = {"id": spec.id, "title": spec.title, "description": spec.description, "scope": spec.scope,
           "state": "stopped", "problems": problems, "runner": runner, "url": _proxy_prefix(spec.id) + open_path}
    if inst is not None:
        out.update(state=inst.state, error=inst.error, started_at=inst.started_at, ready_at=inst.ready_at,
                   idle_s=round(inst.idle_s(), 1))
    return out


def visible_specs():
    return [s for s in manager().specs.values() if current_principal.can(s.permission)]


def create_api(package) -> ApiBlueprint:
    api = ApiBlueprint("ide", __name__)
    view = package.permission("view")

    @api.get("/services", permission=view, response=list[ServiceState],
             summary="The IDE services the caller may use, with their state and proxy URL")
    def services():
        return [describe(s, current_principal.name) for s in visible_specs()]

    def _control(service: str, action: str):
        spec = _spec(service)
        check(spec.permission)  # dangerous: needs a recent login
        mgr = manager()
        mgr.base_paths.setdefault(spec.id, _proxy_prefix(spec.id))
        try:
            if action in ("stop", "restart"):
                mgr.stop(spec, current_principal.name)
            if action in ("start", "restart"):
                mgr.start(spec, current_principal.name)
        except StartRefused as exc:
            audit(f"ide.{action}", spec.id, ok=False, reason=str(exc))
            raise ApiError(exc.status, "cannot_start", str(exc)) from exc
        audit(f"ide.{action}", spec.id)
        return describe(spec, current_principal.name)

    cannot_start = {409: "no free display", 429: "the instance limit is reached",
                    503: "a program the service needs is not installed"}

    @api.post("/services/<service>/start", permission=view, response=ServiceState, status=202,
              summary="Start a service (needs its permission and a recent login); returns at once",
              errors=cannot_start)
    def start(service: str):
        return _control(service, "start")

    @api.post("/services/<service>/stop", permission=view, response=ServiceState,
              summary="Stop the caller's instance of a service (shared ones for everyone)")
    def stop(service: str):
        return _control(service, "stop")

    @api.post("/services/<service>/restart", permission=view, response=ServiceState, status=202,
              summary="Stop and start again", errors=cannot_start)
    def restart(service: str):
        return _control(service, "restart")

    @api.get("/services/<service>/logs", permission=view, response=Logs,
             summary="The last lines of the caller's instance output")
    def logs(service: str):
        spec = _spec(service)
        check(spec.permission, recent=False)
        inst = manager().get(spec, current_principal.name)
        return {"service": spec.id, "text": manager().logs(inst) if inst else ""}

    return api


def _service_permission(service: str, subpath: str = "") -> str | None:
    spec = manager().specs.get(service)
    return spec.permission if spec else None


def _service_examples() -> list:
    return [({"service": s.id, "subpath": ""}, s.permission) for s in manager().specs.values()]


# The core reads a credential from this cookie too (dashboard/auth/identity.py, bearer_credential);
# dashboard.api has no public way yet to let a tab's credential reach a mount's subresources.
# tests/lti/test_lti_course_browser.py opens code-server this way and fails if the name changes.
CREDENTIAL_COOKIE = "rd_embed"


def _credential_handoff(service: str):
    """A link that carries a tab credential (``?grant=``, an LTI learner's, who has no session):
    the credential goes into an HttpOnly cookie of this service's path only (Partitioned and
    SameSite=None, so it also works in a course's frame), and the browser comes back without it
    in the URL, so the service never sees it (the proxy never forwards the cookie either). Only a
    link followed from the dashboard's own pages: another site's link would put its credential
    in a visitor's browser (who would then work in someone else's service)."""
    same_origin_only()  # only our own pages hand a credential over (a link on another site: refused)
    query = urllib.parse.urlencode([(k, v) for k, v in request.args.items(multi=True) if k != "grant"])
    resp = redirect(request.script_root + request.path + (f"?{query}" if query else ""), code=303)
    resp.set_cookie(CREDENTIAL_COOKIE, request.args["grant"], path=_proxy_prefix(service), secure=True,
                    httponly=True, samesite="None", partitioned=True)
    return resp


def create_mount(service_ids: list[str]) -> Blueprint:
    bp = Blueprint("ide_mount", __name__)
    methods = ["GET", "HEAD", "POST", "PUT", "PATCH", "DELETE", "OPTIONS"]
    # Only declared services have a URL (and /ide/<page> stays the package's pages).
    # Quoted: an id with "-" (exercise-desktop) is not a bare converter argument.
    service = f"<any({', '.join(repr(i) for i in service_ids)}):service>"

    # Reaching a running service needs its permission on a live session, checked on every
    # request and every half second on WebSockets; the recent login was asked for at start.
    @bp.route(f"/{service}/", defaults={"subpath": ""}, methods=methods, endpoint="proxy_root")
    @bp.route(f"/{service}/<path:subpath>", methods=methods)
    @bp.route(f"/{service}/", defaults={"subpath": ""}, websocket=True, endpoint="proxy_root_ws")
    @bp.route(f"/{service}/<path:subpath>", websocket=True, endpoint="proxy_ws")
    @require_dynamic(_service_permission, _service_examples, recent=False)
    def proxy_view(service: str, subpath: str):
        spec = manager().specs.get(service)
        if spec is None:
            abort(404, f"no IDE service {service!r}")
        inst = manager().get(spec, current_principal.name)
        if inst is None or inst.state != READY:
            state = inst.state if inst else "stopped"
            abort(503, f"{spec.title} is {state}; start it from the IDE page")
        inst.touch()
        if request.method == "GET" and "grant" in request.args and current_principal.kind == "token":
            return _credential_handoff(service)
        if proxy.is_websocket():
            same_origin_only()
            principal = current_principal._get_current_object()
            inst.connections += 1
            try:
                return proxy.forward_websocket(
                    inst.port, subpath, on_activity=inst.touch,
                    still_allowed=lambda: still_valid(principal, spec.permission, recent=False)
                    and manager().get(spec, principal.name) is inst)
            finally:
                inst.connections -= 1
        allow_framing_from([])  # the launch page may show it in a frame; the CSP is the service's own
        resp = proxy.forward_http(inst.port, subpath, _proxy_prefix(service), on_activity=inst.touch)
        resp.headers.add("Content-Security-Policy", "frame-ancestors 'self'")
        return resp

    return bp


@hookimpl
def dashboard_settings_model(package):
    return Settings


@hookimpl
def dashboard_setup(package):
    log = package.log
    specs = discover(package.peers(), log)
    id_file = package.data_dir / "install-id"
    if not id_file.exists():
        id_file.write_text(secrets.token_hex(6))
    install_id = id_file.read_text().strip()
    settings = lambda: package.settings or Settings()  # noqa: E731
    runners = {"local": LocalRunner(package.data_dir / "local-instances.json", log),
               "docker": DockerRunner(install_id, settings, log)}
    mgr = Manager(specs, settings, runners, package.data_dir, log)
    mgr.cleanup_orphans()
    _managers[package.id] = mgr
    package.add_blueprint(create_api(package))
    pages = {p.id for p in package.manifest.pages}
    for clash in pages & set(specs):
        log.error("IDE service %r has the name of a page of this package; it is ignored", clash)
        del specs[clash]
    if specs:
        package.add_mount(create_mount(sorted(specs)))


@hookimpl
def dashboard_page_context(package, page):
    return {"services": [describe(s, current_principal.name) for s in visible_specs()],
            "services_url": url_for("ide.services")}


@hookimpl
def dashboard_shutdown(package):
    mgr = _managers.pop(package.id, None)
    if mgr is not None:
        mgr.shutdown()
