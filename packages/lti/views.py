"""What browsers reach: the OIDC login initiation, the launch, the tool's JWKS, the deep-linking
pick, an exercise's stable URL and its "open in a new window" handoff (mount ``/lti/``), and
the REST routes of the admin page and the exercise page (``/api/lti/``).

A launch arrives as a cross-site form post inside the course's iframe, where the browser may
send no cookies at all. The launch's own signed id_token and the single-use login state
authenticate it; the state is bound to the browser that started the login (binding.py: the
platform's postMessage storage, else a state cookie, else a new window); the learner's page
then carries a short-lived credential of its own (``data-grant``), sent as a bearer token and in
Socket.IO's connect data, never a cookie."""

from __future__ import annotations

import hmac
import urllib.parse

from flask import Blueprint, current_app, jsonify, make_response, redirect, render_template, request, url_for
from pydantic import Field
from werkzeug.routing import BuildError

from dashboard.api import (ApiBlueprint, ApiModel, Forbidden, NotFound, allow_framing_from, cross_site_form,
                           current_principal, external_credential, external_robot_scope, external_url, public)

from . import exercise_robot, grants
from .binding import COOKIE, STORAGE, cookie_name, storage_key, storage_target
from .launch import AGS_CLAIM, CLAIM, DEEP_LINKING, DL_CLAIM, LaunchRefused, deep_linking_response
from .learner_robots import LearnerRobots
from .pages import PageKind
from .tool import CREDENTIAL_TTL_S, DEEP_LINK_TTL_S, LOGIN_TTL_S, WINDOW_CODE_TTL_S, Tool, origin_of

AUTHOR_ROLES = ("#Instructor", "#ContentDeveloper", "#Administrator")


def tool_urls() -> dict[str, str]:
    return {"login_url": external_url("lti_mount.login"), "launch_url": external_url("lti_mount.launch_view"),
            "jwks_url": external_url("lti_mount.jwks"),
            "exercise_url": external_url("lti_mount.exercise_link", exercise_id="EXERCISE")}


LOGIN_PARAMS = ("iss", "client_id", "login_hint", "target_link_uri", "lti_message_hint", "lti_deployment_id",
                "lti_storage_target")


def _refused(tool: Tool, package, reason: str, status: int = 400):
    allow_framing_from(sorted({o for p in tool.store.platforms() for o in tool.frame_origins(p)}))
    current_app.logger.info("LTI launch refused: %s", reason)
    return render_template("lti/refused.html", package=package, reason=reason, page=None, grant=None), status


def tool_target(target: str) -> str | None:
    """The exercise a course's target link names, None for the launch URL itself; a link that is
    not one of this tool's launch URLs is refused (a course must not send learners elsewhere)."""
    launch_url = external_url("lti_mount.launch_view")
    exercise_url = external_url("lti_mount.exercise_link", exercise_id="EXERCISE")
    if not target:
        raise LaunchRefused("the course names no target link (target_link_uri)")
    got, ours = urllib.parse.urlsplit(target), urllib.parse.urlsplit(launch_url)
    prefix = urllib.parse.urlsplit(exercise_url).path[: -len("EXERCISE")]
    if (got.scheme, got.netloc.lower()) == (ours.scheme, ours.netloc.lower()):
        if got.path == ours.path:
            return None
        rest = urllib.parse.unquote(got.path[len(prefix):]) if got.path.startswith(prefix) else ""
        if rest and "/" not in rest:
            return rest
    raise LaunchRefused(f"the course's target link {target} is not a launch URL of this tool "
                        f"(the launch URL {launch_url} or an exercise URL {exercise_url})")


def _launch_exercise(claims: dict) -> str:
    """The exercise of a resource link launch: its target link's, or the custom ``exercise``
    parameter (deep-linked items carry both, and they must agree)."""
    named = tool_target(claims.get(CLAIM + "target_link_uri", ""))
    custom = (claims.get(CLAIM + "custom") or {}).get("exercise")
    if named and custom and named != custom:
        raise LaunchRefused(f"the course's target link names exercise {named!r} and its custom parameter {custom!r}")
    if not (named or custom):
        raise LaunchRefused("the course's link names no exercise (an exercise URL or the custom parameter exercise)")
    return custom or named


# The IDE services this package declares (ide-services.toml), for the exercise pages that use them.
IDE_SERVICES = {PageKind.code: ("exercise", "ide.code", "code editor", "VS Code on your exercise folder"),
                PageKind.desktop: ("exercise-desktop", "ide.desktop", "desktop", "with the exercise's tools")}


def _ide_boxes(exercise, grant) -> list[dict]:
    """The exercise's IDE services the learner's grant allows, with the IDE's REST URLs (none
    when the IDE package is not active)."""
    boxes = []
    for page in exercise.pages:
        if page not in IDE_SERVICES or IDE_SERVICES[page][1] not in grant.permissions:
            continue
        service, _permission, name, note = IDE_SERVICES[page]
        try:
            boxes.append({"service": service, "name": name, "note": note,
                          "start": url_for("ide.start", service=service), "services": url_for("ide.services")})
        except BuildError:  # the IDE package is not active
            return []
    return boxes


def _drive_box(package, learners: LearnerRobots, exercise, grant, user: str) -> dict | None:
    """The learner's robot, and the embedded Drive page of it for a ``drive`` exercise whose
    grant lets the learner see it (the page's JS adds the tab's credential to the URL; ``url``
    is None, with the reason in ``problem``, while there is no robot). The learner's account is
    limited to that robot (deny by default: an exercise without one, to none), before any
    credential of the page exists."""
    choice = exercise_robot.choose(package, learners, exercise, user, grant.permissions)
    external_robot_scope(user, list(choice.scope))
    if choice.shown is None:
        return None
    url = url_for("cms.embed_page", pkg="teleop", page="drive", robot=choice.robot) if choice.robot else None
    return {"robot": choice.robot, "url": url, "can_drive": "teleop.drive" in grant.permissions,
            "problem": choice.problem, "shared": choice.shown == "shared"}


def _exercise_page(tool: Tool, package, learners: LearnerRobots, launch_id: str, user: str,
                   frame_origins: list[str], window: bool):
    found = tool.store.launch(launch_id)
    exercise = tool.exercise(found["exercise"])
    grant = grants.ensure(tool.platform(found["platform_id"]), exercise,  # the account's role, up to date
                          package.settings.learner_desktop)
    drive_box = _drive_box(package, learners, exercise, grant, user)  # the account's robot scope first
    credential = external_credential(user, CREDENTIAL_TTL_S, f"lti {exercise.id}")
    window_code = None if window else tool.store.new_code("window", {"launch": launch_id}, WINDOW_CODE_TTL_S)
    allow_framing_from(frame_origins)
    return render_template(
        "lti/exercise.html", package=package, page=None, grant=credential, exercise=exercise, launch=found,
        allowed=sorted(grant.permissions), withheld=sorted(grant.withheld), desktop_off=bool(grant.turned_off), ide_boxes=_ide_boxes(exercise, grant),
        drive_box=drive_box,
        alive_url=(url_for("lti.page_open", launch_id=launch_id)  # a practice robot is kept while the page is open
                   if drive_box and drive_box["robot"] and not drive_box["shared"] else None),
        alive_every_s=learners.report_every_s(),
        check_url=url_for("lti.run_check", launch_id=launch_id) if exercise.check else None,
        window_url=url_for("lti_mount.open_window", code=window_code) if window_code else None,
        in_window=window)


def course_framing(bp: Blueprint, tool: Tool) -> None:
    """The Drive page a learner's exercise page frames (``/embed/...``, opened with the tab's
    credential) has the course's page as its top ancestor, and a browser checks frame-ancestors
    against every ancestor: for an LTI learner's credential, the embedded page may be framed by
    the learner's course platforms (and this dashboard), not by the installation's embed origins.
    Runs before the dashboard's own response headers are written (a hook registered later runs
    first), so the policy it sets is the one sent; the course browser test fails otherwise."""

    @bp.after_app_request
    def _frame_ancestors_of_the_learners_course(resp):
        if request.endpoint != "cms.embed_page" or not current_principal.is_authenticated:
            return resp
        if current_principal.kind != "token":
            return resp
        platforms = [tool.store.platform(pid) for pid in tool.store.learner_platform_ids(current_principal.name)]
        origins = sorted({o for p in platforms if p is not None for o in tool.frame_origins(p)})
        if origins:
            allow_framing_from(origins)
        return resp


def create_mount(tool: Tool, package, learners: LearnerRobots) -> Blueprint:
    bp = Blueprint("lti_mount", __name__)
    course_framing(bp, tool)

    def refused(reason: str, status: int = 400):
        return _refused(tool, package, reason, status)

    def relogin_url(params: dict) -> str:
        kept = {k: v for k, v in params.items() if k != "lti_storage_target"}  # a new window has no platform frame
        return url_for("lti_mount.relogin", code=tool.store.new_code("relogin", kept, LOGIN_TTL_S))

    def start_login(params: dict):
        """Send the browser to the platform, the login bound to it (binding.py)."""
        tool_target(params.get("target_link_uri", ""))
        target = storage_target(params.get("lti_storage_target"))
        platform = tool.find_platform(params.get("iss", ""), params.get("client_id"))
        auth_url, state, _nonce = tool.begin_login(params, STORAGE if target else COOKIE,
                                                   external_url("lti_mount.launch_view"))
        if target:
            allow_framing_from(tool.frame_origins(platform))
            return render_template("lti/storage.html", package=package, page=None, grant=None, mode="put",
                                   target=target, origin=origin_of(platform["auth_login_url"]),
                                   key=storage_key(state), value=state, next_url=auth_url,
                                   fallback_url=relogin_url(params))
        resp = redirect(auth_url, code=302)
        resp.set_cookie(cookie_name(state), state, max_age=LOGIN_TTL_S, path=url_for("lti_mount.launch_view"),
                        secure=True, httponly=True, samesite="None")
        return resp

    @bp.route("/login", methods=["GET", "POST"])
    @cross_site_form
    @public
    def login():
        params = {k: request.values.get(k) for k in LOGIN_PARAMS if request.values.get(k)}
        try:
            return start_login(params)
        except LaunchRefused as exc:
            return refused(str(exc))

    @bp.route("/relogin/<code>")
    @public
    def relogin(code: str):
        """The login again, top-level in a new window, where the state cookie is first-party."""
        params = tool.store.use_code(code, "relogin")
        if params is None:
            return refused("this link was already used or has expired; open the exercise from the course again")
        try:
            return start_login(params)
        except LaunchRefused as exc:
            return refused(str(exc))

    def accept(platform: dict, claims: dict, exercise_id: str | None):
        """A launch bound to this browser: the deep-linking picker, or the learner's exercise."""
        if claims[CLAIM + "message_type"] == DEEP_LINKING:
            roles = claims.get(CLAIM + "roles") or []
            if not any(r.endswith(AUTHOR_ROLES) for r in roles):
                return refused("only a course's instructors or content developers pick exercises", 403)
            code = tool.store.new_code("deep_link", {"platform": platform["id"], "claims": claims}, DEEP_LINK_TTL_S)
            allow_framing_from(tool.frame_origins(platform))
            found, errors = tool.exercises()
            return render_template("lti/deep_link.html", package=package, page=None, grant=None,
                                   exercises=sorted(found.values(), key=lambda e: e.title),
                                   code=code, pick_url=url_for("lti_mount.deep_link_pick"))
        if exercise_id not in tool.exercises()[0]:
            return refused(f"the course links to exercise {exercise_id!r}, which this dashboard does not have", 404)
        learner, _grant = tool.learner(platform, claims, tool.exercise(exercise_id), package.settings.learner_desktop)
        tool.prepare_folder(learner["name"], tool.exercise(exercise_id))
        launch_id = tool.store.add_launch(platform["id"], learner["name"], str(claims["sub"]), exercise_id,
                                          claims.get(AGS_CLAIM) or {})
        return _exercise_page(tool, package, learners, launch_id, learner["name"], tool.frame_origins(platform),
                              window=False)

    @bp.route("/launch", methods=["POST"])
    @cross_site_form
    @public
    def launch_view():
        state = request.form.get("state", "")
        try:
            platform, claims, login = tool.complete_launch(state, request.form.get("id_token", ""))
            if claims[CLAIM + "message_type"] == DEEP_LINKING:
                if claims.get(CLAIM + "target_link_uri"):
                    tool_target(claims[CLAIM + "target_link_uri"])
                exercise_id = None
            else:
                exercise_id = _launch_exercise(claims)
        except LaunchRefused as exc:
            return refused(str(exc))
        params = login["params"]
        if login["binding"] == STORAGE:  # the page asks the platform's storage, then confirms
            code = tool.store.new_code("launch", {"platform": platform["id"], "claims": claims, "state": state,
                                                  "exercise": exercise_id}, LOGIN_TTL_S)
            allow_framing_from(tool.frame_origins(platform))
            return render_template("lti/storage.html", package=package, page=None, grant=None, mode="get",
                                   target=storage_target(params.get("lti_storage_target")),
                                   origin=origin_of(platform["auth_login_url"]), key=storage_key(state), value=state,
                                   code=code, confirm_url=url_for("lti_mount.confirm_launch"),
                                   fallback_url=relogin_url(params))
        if not hmac.compare_digest(request.cookies.get(cookie_name(state), ""), state):
            allow_framing_from(tool.frame_origins(platform))
            current_app.logger.info("LTI launch without its state cookie: offering a new window")
            return render_template("lti/unconfirmed.html", package=package, page=None, grant=None,
                                   relogin_url=relogin_url(params)), 400
        resp = make_response(accept(platform, claims, exercise_id))
        resp.delete_cookie(cookie_name(state), path=url_for("lti_mount.launch_view"), secure=True, httponly=True,
                           samesite="None")
        return resp

    @bp.route("/launch/confirm", methods=["POST"])
    @public
    def confirm_launch():
        """The storage page's answer (same origin only: a package mount's writes): the platform's
        storage in this browser holds the login's state."""
        data = tool.store.use_code(request.form.get("code", ""), "launch")
        if data is None:
            return refused("this launch was already used or has expired; open the exercise from the course again")
        if not hmac.compare_digest(request.form.get("state", ""), data["state"]):
            return refused("this launch was not started in this browser; open the exercise from the course again")
        return accept(tool.platform(data["platform"]), data["claims"], data["exercise"])

    @bp.route("/deep-link", methods=["POST"])
    @cross_site_form
    @public
    def deep_link_pick():
        session = tool.store.use_code(request.form.get("code", ""), "deep_link")
        if session is None:
            return refused("this exercise picker was already used or has expired; start again from the course")
        platform = tool.platform(session["platform"])
        exercise = tool.exercises()[0].get(request.form.get("exercise", ""))
        if exercise is None:
            return refused("pick one of the exercises listed", 422)
        item = {"type": "ltiResourceLink", "title": exercise.title,
                "url": external_url("lti_mount.exercise_link", exercise_id=exercise.id),
                "custom": {"exercise": exercise.id}}
        if exercise.check is not None:
            item["lineItem"] = {"scoreMaximum": exercise.grading.maximum, "label": exercise.title,
                                "resourceId": exercise.id}
        jwt_text = deep_linking_response(session["claims"], platform, [item], tool.key.sign)
        return_url = session["claims"][DL_CLAIM]["deep_link_return_url"]
        resp = make_response(render_template("lti/deep_link_return.html", package=package, page=None, grant=None,
                                             jwt=jwt_text, exercise=exercise, return_url=return_url))
        # this one page posts a form to the course (the dashboard's policy allows only its own)
        resp.headers["Content-Security-Policy"] = (
            "default-src 'none'; script-src 'self'; style-src 'self'; img-src 'self'; base-uri 'none'; "
            f"form-action {origin_of(return_url)}; frame-ancestors 'self' {' '.join(tool.frame_origins(platform))}")
        return resp

    @bp.route("/jwks.json")
    @public
    def jwks():
        resp = jsonify(tool.key.jwks())
        resp.headers["Cache-Control"] = "public, max-age=300"
        return resp

    @bp.route("/exercise/<exercise_id>")
    @public
    def exercise_link(exercise_id: str):
        """The exercise's stable URL: the course's target link. Opened directly, it says how."""
        exercise = tool.exercise(exercise_id)
        return render_template("lti/exercise_link.html", package=package, page=None, grant=None, exercise=exercise)

    @bp.route("/window/<code>")
    @public
    def open_window(code: str):
        data = tool.store.use_code(code, "window")
        if data is None:
            return refused("this link was already used or has expired; open the exercise from the course again")
        found = tool.store.launch(data["launch"])
        return _exercise_page(tool, package, learners, found["id"], found["user"], [], window=True)

    return bp


class PlatformBody(ApiModel):
    issuer: str = Field(min_length=1, max_length=500)
    client_id: str = Field(min_length=1, max_length=200)
    deployment_ids: list[str] = Field(min_length=1)
    auth_login_url: str
    auth_token_url: str
    jwks_url: str
    learner_role: str = "viewer"


class RoleBody(ApiModel):
    learner_role: str


def create_api(tool: Tool, package, learners: LearnerRobots) -> ApiBlueprint:
    api = ApiBlueprint("lti", __name__)
    manage, learn = package.permission("manage"), package.permission("learn")

    @api.get("/platforms", permission=manage, summary="The registered platforms and the tool's URLs")
    def list_platforms():
        return {"platforms": tool.store.platforms(), "tool": tool_urls()}

    @api.post("/platforms", permission=manage, body=PlatformBody, status=201, summary="Register a platform")
    def add_platform(body: PlatformBody):
        return tool.add_platform(current_principal, **body.model_dump())

    @api.patch("/platforms/<int:platform_id>", permission=manage, body=RoleBody,
               summary="Change the role a platform's learners get")
    def change_platform(platform_id: int, body: RoleBody):
        return tool.set_learner_role(current_principal, platform_id, body.learner_role)

    @api.delete("/platforms/<int:platform_id>", permission=manage, status=204, summary="Remove a platform")
    def remove_platform(platform_id: int):
        tool.remove_platform(current_principal, platform_id)
        return None

    @api.get("/exercises", permission=learn, summary="The exercises (and definition files that are invalid)")
    def list_exercises():
        found, errors = tool.exercises()
        return {"exercises": [e.model_dump(mode="json") for e in found.values()], "errors": errors}

    @api.post("/launches/<launch_id>/open", permission=learn,
              summary="Your exercise page is open: your practice robot is in use (sent while it is open)")
    def page_open(launch_id: str):
        found = tool.store.launch(launch_id)
        if found is None or found["user"] != current_principal.name:
            raise NotFound(f"no launch {launch_id!r} of yours")
        return {"robot_running": learners.seen(found["user"])}

    @api.post("/launches/<launch_id>/check", permission=learn,
              summary="Run the exercise's check for your launch and send the score to the course")
    def run_check(launch_id: str):
        if current_principal.kind not in ("token", "session"):
            raise Forbidden("a check runs for a learner's own launch")
        return tool.run_check(current_principal, launch_id)

    return api
