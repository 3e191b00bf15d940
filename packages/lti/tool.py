"""The LTI tool as a service: registered platforms, logins, launches, exercises and grades,
with the rules (a learner role is narrow, a launch is used once, a grade goes to the launch's
own line item). Views and the command line are thin adapters over it."""

from __future__ import annotations

import hashlib
import urllib.parse
from pathlib import Path
from typing import TYPE_CHECKING

from dashboard.api import Conflict, Invalid, NotFound, admin, external_account

from . import grants, launch
from .keys import KEY_FILE, ToolKey
from .pages import PageKind
from .store import Store

if TYPE_CHECKING:  # the exercise definitions' models: loaded when a course first reads an exercise
    from . import exercises

LOGIN_TTL_S = 300  # the platform answers a login at once; a state lives a few minutes
CREDENTIAL_TTL_S = 2 * 3600  # a learner's tab credential: one working session
WINDOW_CODE_TTL_S = 600
DEEP_LINK_TTL_S = 1800  # an author may browse the exercises a while


def origin_of(url: str) -> str:
    parts = urllib.parse.urlsplit(url)
    return f"{parts.scheme}://{parts.netloc}"


def _check_url(field: str, url: str) -> str:
    parts = urllib.parse.urlsplit(url)
    if parts.scheme not in ("https", "http") or not parts.netloc:
        raise Invalid(f"{field}: {url!r} is not an http(s) URL", code="invalid_platform")
    return url


class Tool:
    def __init__(self, db, data_dir: Path, bundled_exercises: Path):
        self.store = Store(db)
        self.key = ToolKey(self.store, legacy_file=data_dir / KEY_FILE)  # one key in the database
        self.jwks = launch.JwksCache()
        self.exercise_dirs = (bundled_exercises, data_dir / "exercises")
        self.workspaces = data_dir / "workspaces"  # also the IDE's for this package's service (ide-services.toml)

    # -- platforms ------------------------------------------------------------------------------
    def check_learner_role(self, role: str) -> str:
        if not admin.accounts.role_exists(role):
            raise Invalid(f"learner_role: no role {role!r}", code="invalid_role")
        if "*" in admin.accounts.get_role(role)["permissions"]:
            raise Invalid(f"learner_role: {role!r} may do everything; learners get a narrow role", code="invalid_role")
        return role

    def add_platform(self, by, *, issuer: str, client_id: str, deployment_ids: list[str], auth_login_url: str,
                     auth_token_url: str, jwks_url: str, learner_role: str = "viewer") -> dict:
        if not issuer.strip() or not client_id.strip():
            raise Invalid("issuer and client_id must not be empty", code="invalid_platform")
        if not deployment_ids or not all(d.strip() for d in deployment_ids):
            raise Invalid("deployment_ids: name at least one deployment", code="invalid_platform")
        for field, url in (("auth_login_url", auth_login_url), ("auth_token_url", auth_token_url),
                           ("jwks_url", jwks_url)):
            _check_url(field, url)
        self.check_learner_role(learner_role)
        if any(p["client_id"] == client_id for p in self.store.platforms_of(issuer)):
            raise Conflict(f"platform {issuer} with client id {client_id} is already registered")
        platform = self.store.add_platform(issuer, client_id, deployment_ids, auth_login_url, auth_token_url,
                                           jwks_url, learner_role)
        admin.accounts.record(by, "lti_platform_add", issuer, client_id=client_id, learner_role=learner_role)
        return platform

    def set_learner_role(self, by, platform_id: int, role: str) -> dict:
        self.platform(platform_id)
        platform = self.store.update_platform(platform_id, learner_role=self.check_learner_role(role))
        admin.accounts.record(by, "lti_platform_role", platform["issuer"], learner_role=role)
        return platform

    def remove_platform(self, by, platform_id: int) -> None:
        platform = self.platform(platform_id)
        self.store.remove_platform(platform_id)
        admin.accounts.record(by, "lti_platform_remove", platform["issuer"], client_id=platform["client_id"])

    def platform(self, platform_id: int) -> dict:
        found = self.store.platform(platform_id)
        if found is None:
            raise NotFound(f"no LTI platform {platform_id}")
        return found

    def frame_origins(self, platform: dict) -> list[str]:
        """Where a platform's course pages frame the tool from: its issuer's and login URL's origins."""
        return sorted({origin_of(platform["issuer"]), origin_of(platform["auth_login_url"])})

    # -- login and launch -----------------------------------------------------------------------
    def find_platform(self, issuer: str, client_id: str | None) -> dict:
        candidates = self.store.platforms_of(issuer)
        if client_id:
            candidates = [p for p in candidates if p["client_id"] == client_id]
        if len(candidates) != 1:
            raise launch.LaunchRefused(
                f"the platform {issuer!r} is not registered here" if not candidates else
                f"the platform {issuer!r} is registered several times; it must send its client_id")
        return candidates[0]

    def begin_login(self, params: dict, binding: str, redirect_uri: str) -> tuple[str, str, str]:
        """(the URL of the platform's authorization endpoint to send the browser to, the login's
        state, its nonce). ``params`` are the initiation's (iss, client_id, login_hint,
        target_link_uri, lti_message_hint, lti_deployment_id), kept to start it again."""
        if not params.get("login_hint"):
            raise launch.LaunchRefused("the login initiation names no login_hint")
        platform = self.find_platform(params.get("iss", ""), params.get("client_id"))
        state, nonce = self.store.new_login(platform["id"], LOGIN_TTL_S, binding, params)
        query = {"scope": "openid", "response_type": "id_token", "response_mode": "form_post", "prompt": "none",
                 "client_id": platform["client_id"], "redirect_uri": redirect_uri, "login_hint": params["login_hint"],
                 "state": state, "nonce": nonce}
        if params.get("lti_message_hint"):
            query["lti_message_hint"] = params["lti_message_hint"]
        base = platform["auth_login_url"]
        return base + ("&" if "?" in base else "?") + urllib.parse.urlencode(query), state, nonce

    def complete_launch(self, state: str, id_token: str) -> tuple[dict, dict, dict]:
        """(platform, claims, login) of a valid launch; the login state is used up either way."""
        login = self.store.use_login(state or "")
        if login is None:
            raise launch.LaunchRefused(
                "this launch was already used or has expired; open the exercise from the course again")
        platform = self.store.platform(login["platform_id"])
        if platform is None:
            raise launch.LaunchRefused("the platform of this login is no longer registered")
        claims = launch.validate(id_token, platform, login["nonce"], self.jwks)
        return platform, claims, login

    def learner(self, platform: dict, claims: dict, exercise: exercises.Exercise,
                learner_desktop: bool = False) -> tuple[dict, grants.Grant]:
        """The learner's account for this exercise (one per platform, user and exercise:
        ``lti-<person>-<exercise>``) with the exercise's role (grants.py), and that grant."""
        person = hashlib.sha256(f"{platform['issuer']}\n{platform['client_id']}\n{claims['sub']}".encode()).hexdigest()
        name = f"lti-{person[:16]}-{hashlib.sha256(exercise.id.encode()).hexdigest()[:8]}"
        grant = grants.ensure(platform, exercise, learner_desktop)
        display = str(claims.get("name") or claims.get("given_name") or claims.get("email") or "")[:128]
        return external_account(name, grant.role, display or f"course learner {person[:6]}"), grant

    # -- exercises ------------------------------------------------------------------------------
    def exercises(self) -> tuple[dict[str, exercises.Exercise], list[str]]:
        from .exercises import load_all

        return load_all(*self.exercise_dirs)

    def exercise(self, exercise_id: str) -> exercises.Exercise:
        found = self.exercises()[0].get(exercise_id)
        if found is None:
            raise NotFound(f"no exercise {exercise_id!r}")
        return found

    def learner_folder(self, user: str) -> Path:
        """The exercise folder of a learner account (one account per exercise): where the code
        editor opens and the check runs."""
        return self.workspaces / user

    def prepare_folder(self, user: str, exercise: exercises.Exercise) -> Path:
        """The learner's exercise folder, with the desktop tools the exercise names
        (``.desktop-tools``, read by the desktop's session)."""
        folder = self.learner_folder(user)
        folder.mkdir(parents=True, exist_ok=True)
        if PageKind.desktop in exercise.pages:
            (folder / ".desktop-tools").write_text("".join(f"{t}\n" for t in exercise.tools))
        return folder

    # -- grades ---------------------------------------------------------------------------------
    def run_check(self, by, launch_id: str) -> dict:
        found = self.store.launch(launch_id)
        if found is None or found["user"] != by.name:
            raise NotFound(f"no launch {launch_id!r} of yours")
        exercise = self.exercise(found["exercise"])
        if exercise.check is None:
            raise Invalid(f"exercise {exercise.id!r} has no check to run", code="no_check")
        from . import ags, checks  # with the first check a learner runs

        result = checks.run(exercise, self.learner_folder(found["user"]))
        grade_error = None
        try:
            if found["ags"]:
                ags.post_score(self.platform(found["platform_id"]), self.key.sign, found["ags"], found["sub"],
                               result.score, result.maximum, comment=f"check {'passed' if result.passed else 'failed'}")
            else:
                grade_error = "this launch has no grade line item: the score stays here"
        except ags.GradeError as exc:
            grade_error = str(exc)
        self.store.record_grade(launch_id, result.score, grade_error)
        admin.accounts.record(by, "lti_check", exercise.id, ok=result.passed, score=result.score,
                              sent=grade_error is None)
        return {"passed": result.passed, "score": result.score, "maximum": result.maximum,
                "output": result.output, "grade_sent": grade_error is None, "grade_error": grade_error}
