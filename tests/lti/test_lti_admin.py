"""Registering platforms (the admin page, REST, the command line) and exercise definitions."""

from __future__ import annotations

import json
import sys

import pytest
from helpers import ROOT, cli

sys.path.insert(0, str(ROOT / "packages"))
from lti.exercises import ExerciseError, json_schema, load_all, load_file  # noqa: E402

EXERCISES = ROOT / "tests" / "data" / "lti" / "exercises"
PLATFORM = {"issuer": "https://moodle.example.org", "client_id": "abc", "deployment_ids": ["1"],
            "auth_login_url": "https://moodle.example.org/mod/lti/auth.php",
            "auth_token_url": "https://moodle.example.org/mod/lti/token.php",
            "jwks_url": "https://moodle.example.org/mod/lti/certs.php"}


@pytest.fixture
def lti_app(make_app, accounts_for):
    app = make_app()
    return app, accounts_for(app)


def _bearer(token: str) -> dict:
    return {"Authorization": f"Bearer {token}"}


def test_the_admin_page_shows_the_tools_urls_and_is_for_admins(lti_app):
    app, tokens = lti_app
    client = app.test_client()
    from helpers import login

    login(client, "admin")
    page = client.get("/lti/platforms").get_data(as_text=True)
    assert "http://localhost/lti/login" in page and "http://localhost/lti/launch" in page
    assert "http://localhost/lti/jwks.json" in page
    assert "drive-a-square" in page and "bad-field" not in page  # bundled only here
    viewer = app.test_client()
    login(viewer, "viewer")
    assert viewer.get("/lti/platforms").status_code == 403


def test_platforms_over_rest(lti_app):
    app, tokens = lti_app
    client = app.test_client()
    admin = _bearer(tokens["admin"])
    made = client.post("/api/lti/platforms", json=PLATFORM, headers=admin)
    assert made.status_code == 201, made.get_json()
    assert made.get_json()["learner_role"] == "viewer"
    again = client.post("/api/lti/platforms", json=PLATFORM, headers=admin)
    assert again.status_code == 409
    listed = client.get("/api/lti/platforms", headers=admin).get_json()
    assert [p["issuer"] for p in listed["platforms"]] == [PLATFORM["issuer"]]
    assert listed["tool"]["launch_url"] == "http://localhost/lti/launch"
    pid = listed["platforms"][0]["id"]
    changed = client.patch(f"/api/lti/platforms/{pid}", json={"learner_role": "operator"}, headers=admin)
    assert changed.status_code == 200 and changed.get_json()["learner_role"] == "operator"
    assert client.delete(f"/api/lti/platforms/{pid}", headers=admin).status_code == 204
    assert client.get("/api/lti/platforms", headers=admin).get_json()["platforms"] == []
    assert client.post("/api/lti/platforms", json=PLATFORM, headers=_bearer(tokens["operator"])).status_code == 403


@pytest.mark.parametrize("change, message", [
    ({"learner_role": "admin"}, "learner_role: 'admin' may do everything"),
    ({"learner_role": "nobody"}, "learner_role: no role 'nobody'"),
    ({"jwks_url": "ftp://x/keys"}, "jwks_url: 'ftp://x/keys' is not an http(s) URL"),
    ({"deployment_ids": [" "]}, "deployment_ids: name at least one deployment"),
])
def test_a_bad_platform_is_refused_naming_the_field(lti_app, change, message):
    app, tokens = lti_app
    resp = app.test_client().post("/api/lti/platforms", json={**PLATFORM, **change}, headers=_bearer(tokens["admin"]))
    assert resp.status_code == 422
    assert resp.get_json()["error"]["message"].startswith(message)


def test_cli_refuses_a_wide_learner_role(tmp_path):
    done = cli("lti", "add-platform", "--issuer", "https://lms.example.org", "--client-id", "c", "--deployment-id", "d",
               "--auth-login-url", "https://lms.example.org/auth", "--auth-token-url", "https://lms.example.org/token",
               "--jwks-url", "https://lms.example.org/jwks", "--learner-role", "admin", data_dir=tmp_path)
    assert done.returncode != 0 and "learner_role: 'admin' may do everything" in done.stderr
    assert cli("lti", "platforms", data_dir=tmp_path).stdout == ""
    schema = json.loads(cli("lti", "exercise-schema", data_dir=tmp_path).stdout)
    assert {"id", "title", "pages", "robot", "check", "grading"} <= set(schema["properties"])


def test_exercise_definitions_name_the_file_and_field_of_an_error(tmp_path):
    with pytest.raises(ExerciseError, match=r"^bad-field.yaml: pages.1: Input should be 'drive', 'code' or 'desktop'"):
        load_file(EXERCISES / "bad-field.yaml")
    renamed = tmp_path / "other.yaml"
    renamed.write_text((EXERCISES / "graded-score.yaml").read_text())
    with pytest.raises(ExerciseError, match="id 'graded-score' must match the file name 'other'"):
        load_file(renamed)
    found, errors = load_all(ROOT / "packages" / "lti" / "exercises", EXERCISES)
    assert set(found) == {"drive-a-square", "graded-score", "desktop-tools", "code-only", "practice-drive",
                          "shared-drive"}
    assert len(errors) == 1 and errors[0].startswith("bad-field.yaml: pages.1")
    assert (found["practice-drive"].robot.kind, found["practice-drive"].robot.sharing) == ("sim", "per_learner")
    assert (found["shared-drive"].robot.sharing, found["shared-drive"].robot.name) == ("shared", "duckiebot")
    assert json_schema()["properties"]["robot"]


@pytest.mark.parametrize("robot, sharing", [({}, "per_learner"), ({"kind": "sim"}, "per_learner"),
                                            ({"kind": "real", "name": "db21"}, "shared"),
                                            ({"kind": "sim", "sharing": "shared"}, "shared")])
def test_a_robots_sharing_defaults_by_its_kind(robot, sharing):
    from lti.exercises import RobotSpec

    assert RobotSpec.model_validate(robot).sharing == sharing


@pytest.mark.parametrize("robot, message", [({"kind": "real"}, "needs the name of the linked robot"),
                                            ({"kind": "real", "name": "db21", "sharing": "per_learner"},
                                             "a real robot is shared")])
def test_a_real_robot_is_named_and_shared(tmp_path, robot, message):
    (tmp_path / "real.yaml").write_text(json.dumps({"id": "real", "title": "Real", "pages": ["drive"], "robot": robot}))
    with pytest.raises(ExerciseError, match=message):
        load_file(tmp_path / "real.yaml")


def test_a_scope_limits_only_external_accounts(lti_app):
    from dashboard.api import Forbidden, external_account, external_robot_scope

    app, _ = lti_app
    with app.app_context():
        with pytest.raises(Forbidden):
            external_robot_scope("admin", [])  # an admin's account: never limited by a package
        external_account("lti-scoped", "viewer")
        external_robot_scope("lti-scoped", ["duckiebot"])
        from dashboard.auth import users
        from dashboard.state import state

        assert users.robot_scope(state().db, "lti-scoped") == {"duckiebot"}
        external_robot_scope("lti-scoped", None)
        assert users.robot_scope(state().db, "lti-scoped") is None


def test_a_file_that_is_not_utf8_is_named_and_the_others_still_load(tmp_path):
    (tmp_path / "latin1.yaml").write_bytes("id: latin1\ntitle: Caf\xe9\npages: [drive]\n".encode("latin-1"))
    (tmp_path / "graded-score.yaml").write_text((EXERCISES / "graded-score.yaml").read_text())
    with pytest.raises(ExerciseError, match=r"^latin1.yaml: not UTF-8 text \(byte 21\)"):
        load_file(tmp_path / "latin1.yaml")
    found, errors = load_all(tmp_path)
    assert set(found) == {"graded-score"}
    assert errors == ["latin1.yaml: not UTF-8 text (byte 21); save the file as UTF-8"]


def test_external_credentials_are_only_for_external_accounts(lti_app):
    from dashboard.api import Conflict, Forbidden, Invalid, external_account, external_credential

    app, _ = lti_app
    with app.app_context():
        with pytest.raises(Forbidden):
            external_credential("admin", 60)  # a password account: never minted by a package
        with pytest.raises(Conflict):
            external_account("admin", "viewer")  # another system cannot take over a local account
        learner = external_account("lti-abc", "viewer", "A learner")
        assert learner["role"] == "viewer" and "password_hash" not in learner
        with pytest.raises(Invalid):
            external_credential("lti-abc", 13 * 3600)
        secret = external_credential("lti-abc", 60)
    resp = app.test_client().get("/api/core/me", headers=_bearer(secret))
    assert resp.status_code == 200 and resp.get_json()["name"] == "lti-abc"


def test_an_exercise_grant_is_what_it_declares_within_the_learner_role_and_stays_so(lti_app):
    from dashboard.api import admin
    from lti.exercises import Exercise
    from lti.grants import ensure, role_name

    app, _ = lti_app
    with app.app_context():
        platform = {"id": 7, "issuer": "https://lms.example.org", "learner_role": "developer"}
        exercise = Exercise(id="code-only", title="Code only", pages=["code"])
        grant = ensure(platform, exercise)
        assert grant.role == role_name(7, "code-only") and len(grant.role) <= 32
        assert grant.permissions == {"ide.view", "ide.code", "lti.learn"} and grant.withheld == frozenset()
        admin.accounts.set_role_permissions(None, grant.role, ["ide.view", "ide.code", "lti.learn", "core.view"])
        assert ensure(platform, exercise).permissions == {"ide.view", "ide.code", "lti.learn"}
        assert set(admin.accounts.get_role(grant.role)["permissions"]) == {"ide.view", "ide.code", "lti.learn"}
        driving = ensure({**platform, "learner_role": "viewer"}, Exercise(id="drive", title="D", pages=["drive"]))
        assert driving.permissions == {"camera.view", "teleop.view", "lti.learn"}
        assert driving.withheld == {"teleop.drive"}


def test_the_exercise_desktop_is_granted_only_when_the_dashboard_allows_learners_the_host_desktop(lti_app):
    """The exercise desktop runs as the dashboard's own user (not isolated per learner): a
    desktop exercise's grant has no ide.desktop unless the package's learner_desktop setting is on,
    so the learner's credential cannot start it either."""
    from dashboard.api import external_account, external_credential
    from lti.exercises import Exercise
    from lti.grants import ensure

    app, _ = lti_app
    with app.app_context():
        platform = {"id": 8, "issuer": "https://lms.example.org", "learner_role": "developer"}
        exercise = Exercise(id="desk", title="Desk", pages=["desktop"])
        grant = ensure(platform, exercise)
        assert "ide.desktop" not in grant.permissions and grant.turned_off == {"ide.desktop"}
        external_account("lti-desk", grant.role)
        secret = external_credential("lti-desk", 60)
    started = app.test_client().post("/api/ide/services/exercise-desktop/start", headers=_bearer(secret))
    assert started.status_code == 403, started.get_json()
    with app.app_context():
        allowed = ensure(platform, exercise, learner_desktop=True)
    assert "ide.desktop" in allowed.permissions and allowed.turned_off == frozenset()
