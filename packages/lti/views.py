"""What browsers reach: the OIDC login initiation, the launch, the tool's JWKS, the deep-linking
pick, an exercise's stable URL and its "open in a new window" handoff (mount ``/lti/``), and
the REST routes of the admin page and the exercise page (``/api/lti/``).

A launch arrives as a cross-site form post inside the course's iframe, where the browser may
send no cookies at all: nothing here uses a cookie. The launch's own signed id_token and the
single-use login state authenticate it; the learner's page then carries a short-lived
credential of its own (``data-grant``), sent as a bearer token and in Socket.IO's connect data."""

from __future__ import annotations

from flask import Blueprint, current_app, jsonify, make_response, redirect, render_template, request, url_for
from pydantic import Field

from dashboard.api import (ApiBlueprint, ApiModel, Forbidden, allow_framing_from, cross_site_form, current_principal,
                           external_credential, external_url, public)

from .launch import AGS_CLAIM, CLAIM, DEEP_LINKING, DL_CLAIM, LaunchRefused, deep_linking_response
from .tool import CREDENTIAL_TTL_S, DEEP_LINK_TTL_S, WINDOW_CODE_TTL_S, Tool, origin_of

AUTHOR_ROLES = ("#Instructor", "#ContentDeveloper", "#Administrator")


def tool_urls() -> dict[str, str]:
    return {"login_url": external_url("lti_mount.login"), "launch_url": external_url("lti_mount.launch_view"),
            "jwks_url": external_url("lti_mount.jwks"),
            "exercise_url": external_url("lti_mount.exercise_link", exercise_id="EXERCISE")}


def _refused(tool: Tool, reason: str, status: int = 400):
    allow_framing_from(sorted({o for p in tool.store.platforms() for o in tool.frame_origins(p)}))
    current_app.logger.info("LTI launch refused: %s", reason)
    return render_template("lti/refused.html", reason=reason, page=None, grant=None), status


def _exercise_id_from(target: str) -> str | None:
    prefix = external_url("lti_mount.exercise_link", exercise_id="X")[:-1]
    return target[len(prefix):] if target.startswith(prefix) and "/" not in target[len(prefix):] else None


def _exercise_page(tool: Tool, launch_id: str, user: str, frame_origins: list[str], window: bool):
    found = tool.store.launch(launch_id)
    exercise = tool.exercise(found["exercise"])
    credential = external_credential(user, CREDENTIAL_TTL_S, f"lti {exercise.id}")
    window_code = None if window else tool.store.new_code("window", {"launch": launch_id}, WINDOW_CODE_TTL_S)
    allow_framing_from(frame_origins)
    return render_template(
        "lti/exercise.html", page=None, grant=credential, exercise=exercise, launch=found,
        check_url=url_for("lti.run_check", launch_id=launch_id) if exercise.check else None,
        window_url=url_for("lti_mount.open_window", code=window_code) if window_code else None,
        in_window=window)


def create_mount(tool: Tool) -> Blueprint:
    bp = Blueprint("lti_mount", __name__)

    @bp.route("/login", methods=["GET", "POST"])
    @cross_site_form
    @public
    def login():
        params = request.values
        try:
            target = tool.begin_login(params.get("iss", ""), params.get("client_id"), params.get("login_hint", ""),
                                      params.get("target_link_uri", ""), params.get("lti_message_hint"),
                                      external_url("lti_mount.launch_view"))
        except LaunchRefused as exc:
            return _refused(tool, str(exc))
        return redirect(target, code=302)

    @bp.route("/launch", methods=["POST"])
    @cross_site_form
    @public
    def launch_view():
        try:
            platform, claims = tool.complete_launch(request.form.get("state", ""), request.form.get("id_token", ""))
        except LaunchRefused as exc:
            return _refused(tool, str(exc))
        if claims[CLAIM + "message_type"] == DEEP_LINKING:
            roles = claims.get(CLAIM + "roles") or []
            if not any(r.endswith(AUTHOR_ROLES) for r in roles):
                return _refused(tool, "only a course's instructors or content developers pick exercises", 403)
            code = tool.store.new_code("deep_link", {"platform": platform["id"], "claims": claims}, DEEP_LINK_TTL_S)
            allow_framing_from(tool.frame_origins(platform))
            found, errors = tool.exercises()
            return render_template("lti/deep_link.html", page=None, grant=None,
                                   exercises=sorted(found.values(), key=lambda e: e.title),
                                   code=code, pick_url=url_for("lti_mount.deep_link_pick"))
        target = claims.get(CLAIM + "target_link_uri", "")
        exercise_id = (claims.get(CLAIM + "custom") or {}).get("exercise") or _exercise_id_from(target)
        if not exercise_id or exercise_id not in tool.exercises()[0]:
            return _refused(
                tool, f"the course links to no exercise of this dashboard ({target or 'no target link'})", 404)
        learner = tool.learner(platform, claims)
        launch_id = tool.store.add_launch(platform["id"], learner["name"], str(claims["sub"]), exercise_id,
                                          claims.get(AGS_CLAIM) or {})
        return _exercise_page(tool, launch_id, learner["name"], tool.frame_origins(platform), window=False)

    @bp.route("/deep-link", methods=["POST"])
    @cross_site_form
    @public
    def deep_link_pick():
        session = tool.store.use_code(request.form.get("code", ""), "deep_link")
        if session is None:
            return _refused(tool, "this exercise picker was already used or has expired; start again from the course")
        platform = tool.platform(session["platform"])
        exercise = tool.exercises()[0].get(request.form.get("exercise", ""))
        if exercise is None:
            return _refused(tool, "pick one of the exercises listed", 422)
        item = {"type": "ltiResourceLink", "title": exercise.title,
                "url": external_url("lti_mount.exercise_link", exercise_id=exercise.id),
                "custom": {"exercise": exercise.id}}
        if exercise.check is not None:
            item["lineItem"] = {"scoreMaximum": exercise.grading.maximum, "label": exercise.title,
                                "resourceId": exercise.id}
        jwt_text = deep_linking_response(session["claims"], platform, [item], tool.key.sign)
        return_url = session["claims"][DL_CLAIM]["deep_link_return_url"]
        resp = make_response(render_template("lti/deep_link_return.html", page=None, grant=None, jwt=jwt_text,
                                             exercise=exercise, return_url=return_url))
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
        return render_template("lti/exercise_link.html", page=None, grant=None, exercise=exercise)

    @bp.route("/window/<code>")
    @public
    def open_window(code: str):
        data = tool.store.use_code(code, "window")
        if data is None:
            return _refused(tool, "this link was already used or has expired; open the exercise from the course again")
        found = tool.store.launch(data["launch"])
        return _exercise_page(tool, found["id"], found["user"], [], window=True)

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


def create_api(tool: Tool, package) -> ApiBlueprint:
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

    @api.post("/launches/<launch_id>/check", permission=learn,
              summary="Run the exercise's check for your launch and send the score to the course")
    def run_check(launch_id: str):
        if current_principal.kind not in ("token", "session"):
            raise Forbidden("a check runs for a learner's own launch")
        return tool.run_check(current_principal, launch_id)

    return api
