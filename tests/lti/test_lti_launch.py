"""LTI 1.3 launches against a real platform of ours (tests/lti/lti_platform.py) and a real
dashboard process: what succeeds, what is refused (with a page that says why, and no account),
and grades that reach the platform by AGS."""

from __future__ import annotations

import base64
import json
import re
import time

import jwt
import requests
from cryptography.hazmat.primitives.asymmetric import rsa

LTI = "https://purl.imsglobal.org/spec/lti/claim/"


def _grant_and_check_url(page: str) -> tuple[str, str]:
    grant = re.search(r'data-grant="([^"]+)"', page).group(1)
    check_url = re.search(r'data-check-url="([^"]+)"', page).group(1)
    return grant, check_url


def test_a_launch_creates_the_learner_and_shows_the_exercise(lti):
    fields = lti.authenticate(lti.start_login(user="alice", exercise="graded-score"))
    resp = lti.launch(fields)
    assert resp.status_code == 200, resp.text
    assert "A graded exercise (test)" in resp.text and "Run the check" in resp.text
    assert "Open in a new window" in resp.text
    # framable by the course's origin, and no cookie carries the learner's credential
    assert f"frame-ancestors 'self' {lti.platform.url}" in resp.headers["Content-Security-Policy"]
    assert "rdt_" not in resp.headers.get("Set-Cookie", "")
    assert len(lti.accounts()) == 1
    grant, _ = _grant_and_check_url(resp.text)
    works = requests.get(f"{lti.server.url}/api/lti/exercises", headers={"Authorization": f"Bearer {grant}"},
                         timeout=10)
    assert works.status_code == 200, works.text
    # a second launch of the same person is the same account
    lti.launch(lti.authenticate(lti.start_login(user="alice", exercise="graded-score")))
    assert len(lti.accounts()) == 1


def test_the_tab_credential_holds_what_the_exercise_declares_within_the_platforms_role(lti):
    """graded-score names the drive and code pages; the platform's learners are viewers: they get
    the camera view, the drive page and the check, and not driving or the IDE (the page says so),
    nor anything a viewer may do that the exercise does not name (diagnostics, the Autolab)."""
    resp = lti.launch(lti.authenticate(lti.start_login(user="hana", exercise="graded-score")))
    grant, _ = _grant_and_check_url(resp.text)
    bearer = {"Authorization": f"Bearer {grant}"}
    assert re.search(r'data-permissions="([^"]*)"', resp.text).group(1) == "camera.view lti.learn teleop.view"
    assert "does not include ide.code, ide.view, teleop.drive" in resp.text
    for path in ("/api/lti/exercises", "/api/camera/cameras"):
        assert requests.get(lti.server.url + path, headers=bearer, timeout=10).status_code == 200, path
    for path in ("/api/diagnostics/checks", "/api/autolab/lab", "/api/core/me", "/api/ide/services"):
        assert requests.get(lti.server.url + path, headers=bearer, timeout=10).status_code == 403, path
    # another exercise of the same person is another account, with that exercise's grant
    other = lti.launch(lti.authenticate(lti.start_login(user="hana", exercise="drive-a-square")))
    assert other.status_code == 200 and len(lti.accounts()) == 2
    assert len({a.rsplit("-", 1)[0] for a in lti.accounts()}) == 1  # one person


def test_a_drive_exercise_without_a_linked_robot_says_so(lti):
    """This dashboard links no robot: the Camera and driving section has no Drive frame, it says why."""
    resp = lti.launch(lti.authenticate(lti.start_login(user="ivan", exercise="graded-score")))
    assert resp.status_code == 200
    assert "Camera and driving" in resp.text and "No robot is connected to this dashboard yet" in resp.text
    assert "lti-drive-frame" not in resp.text


def test_the_learner_account_cannot_log_in_with_a_password(lti):
    lti.launch(lti.authenticate(lti.start_login(user="bob")))
    name = lti.accounts()[0]
    s = requests.Session()
    page = s.get(f"{lti.server.url}/login", timeout=10).text
    csrf = re.search(r'name="csrf_token" value="([^"]+)"', page).group(1)
    for password in ("", "!", "correct horse battery"):
        resp = s.post(f"{lti.server.url}/login", data={"username": name, "password": password, "csrf_token": csrf},
                      allow_redirects=False, timeout=10)
        assert resp.status_code != 302


def test_a_grade_reaches_the_platform_by_ags(lti):
    resp = lti.launch(lti.authenticate(lti.start_login(user="carol", exercise="graded-score")))
    grant, check_url = _grant_and_check_url(resp.text)
    result = requests.post(lti.server.url + check_url, headers={"Authorization": f"Bearer {grant}"}, timeout=60)
    assert result.status_code == 200, result.text
    body = result.json()
    assert body["score"] == 0.75 and body["grade_sent"] is True, body
    assert len(lti.platform.scores) == 1
    score = lti.platform.scores[0]
    assert score["lineitem"] == "graded-score" and score["userId"] == "user-carol"
    assert (score["scoreGiven"], score["scoreMaximum"]) == (0.75, 1.0)
    assert score["activityProgress"] == "Completed" and score["gradingProgress"] == "FullyGraded"



def test_a_grade_the_course_cannot_take_is_shown_to_the_learner(lti):
    lti.platform.overrides = {"https://purl.imsglobal.org/spec/lti-ags/claim/endpoint": None}
    resp = lti.launch(lti.authenticate(lti.start_login(user="gus", exercise="graded-score")))
    grant, check_url = _grant_and_check_url(resp.text)
    body = requests.post(lti.server.url + check_url, headers={"Authorization": f"Bearer {grant}"}, timeout=60).json()
    assert body["score"] == 0.75 and body["grade_sent"] is False
    assert body["grade_error"] == "this launch has no grade line item: the score stays here"
    # the platform refuses the tool's client assertion (it checks it against other keys)
    lti.platform.overrides = {}
    tool_jwks, lti.platform.tool_jwks_url = lti.platform.tool_jwks_url, f"{lti.platform.url}/jwks.json"
    try:
        resp = lti.launch(lti.authenticate(lti.start_login(user="gus", exercise="graded-score")))
        grant, check_url = _grant_and_check_url(resp.text)
        body = requests.post(lti.server.url + check_url, headers={"Authorization": f"Bearer {grant}"}, timeout=60).json()
    finally:
        lti.platform.tool_jwks_url = tool_jwks
    assert body["grade_sent"] is False and "/token answered 401" in body["grade_error"]
    assert lti.platform.scores == []

def test_another_learner_cannot_run_the_check_of_a_launch(lti):
    first = lti.launch(lti.authenticate(lti.start_login(user="dave", exercise="graded-score")))
    _, check_url = _grant_and_check_url(first.text)
    other = lti.launch(lti.authenticate(lti.start_login(user="erin", exercise="graded-score")))
    other_grant, _ = _grant_and_check_url(other.text)
    resp = requests.post(lti.server.url + check_url, headers={"Authorization": f"Bearer {other_grant}"}, timeout=30)
    assert resp.status_code == 404
    assert lti.platform.scores == []


def test_open_in_a_new_window_works_once(lti):
    resp = lti.launch(lti.authenticate(lti.start_login(user="fay", exercise="graded-score")))
    window = re.search(r'id="lti-open-window" href="([^"]+)"', resp.text).group(1)
    opened = requests.get(lti.server.url + window, timeout=10)
    assert opened.status_code == 200 and "A graded exercise (test)" in opened.text
    grant, _ = _grant_and_check_url(opened.text)
    assert grant != _grant_and_check_url(resp.text)[0]  # each tab its own credential
    again = requests.get(lti.server.url + window, timeout=10)
    assert again.status_code == 400 and "already used or has expired" in again.text


# -- refused launches: a page that says why, and no account ------------------------------------

def _refused(lti, resp, reason: str):
    assert resp.status_code in (400, 403, 404), resp.status_code
    assert "This exercise could not be opened" in resp.text
    assert reason in resp.text, resp.text
    assert lti.accounts() == []


def test_a_tampered_launch_is_refused(lti):
    fields = lti.authenticate(lti.start_login(user="mallory"))
    header, payload, signature = fields["id_token"].split(".")
    claims = json.loads(base64.urlsafe_b64decode(payload + "=" * (-len(payload) % 4)))
    claims["sub"] = "user-admin"
    forged = base64.urlsafe_b64encode(json.dumps(claims).encode()).rstrip(b"=").decode()
    _refused(lti, lti.launch({**fields, "id_token": f"{header}.{forged}.{signature}"}), "signature is not valid")


def test_a_launch_signed_by_another_key_is_refused(lti):
    lti.platform.sign_key = rsa.generate_private_key(public_exponent=65537, key_size=2048)
    _refused(lti, lti.launch(lti.authenticate(lti.start_login(user="mallory"))), "signature is not valid")


def test_an_expired_launch_is_refused(lti):
    t = int(time.time())
    lti.platform.overrides = {"iat": t - 3600, "exp": t - 600}
    _refused(lti, lti.launch(lti.authenticate(lti.start_login(user="mallory"))), "the launch has expired")


def test_a_replayed_launch_is_refused(lti):
    fields = lti.authenticate(lti.start_login(user="ivan"))
    assert lti.launch(fields).status_code == 200
    accounts = lti.accounts()
    replay = lti.launch(fields)
    assert replay.status_code == 400 and "already used or has expired" in replay.text
    assert lti.accounts() == accounts


def test_a_launch_for_another_audience_is_refused(lti):
    lti.platform.overrides = {"aud": "some-other-tool"}
    _refused(lti, lti.launch(lti.authenticate(lti.start_login(user="mallory"))), "wrong audience")


def test_an_unknown_deployment_is_refused(lti):
    lti.platform.overrides = {LTI + "deployment_id": "dep-unknown"}
    _refused(lti, lti.launch(lti.authenticate(lti.start_login(user="mallory"))),
             "deployment &#39;dep-unknown&#39; is not registered")


def test_a_reused_nonce_is_refused(lti):
    first = lti.authenticate(lti.start_login(user="mallory"))
    old_nonce = jwt.decode(first["id_token"], options={"verify_signature": False})["nonce"]
    lti.platform.overrides = {"nonce": old_nonce}  # a fresh login, answered with the old nonce
    _refused(lti, lti.launch(lti.authenticate(lti.start_login(user="mallory"))), "nonce does not belong to this login")


def test_a_wrong_message_type_or_version_is_refused(lti):
    lti.platform.overrides = {LTI + "version": "1.1"}
    _refused(lti, lti.launch(lti.authenticate(lti.start_login(user="mallory"))), "LTI version")
    lti.platform.overrides = {LTI + "message_type": "LtiSubmissionReviewRequest"}
    _refused(lti, lti.launch(lti.authenticate(lti.start_login(user="mallory"))), "message type")


def test_a_login_from_an_unregistered_platform_is_refused(lti):
    resp = requests.get(lti.platform.tool_login_url, params={
        "iss": "https://evil.example", "login_hint": "x",
        "target_link_uri": lti.platform.tool_launch_url}, timeout=10)
    _refused(lti, resp, "is not registered here")


# -- deep linking ---------------------------------------------------------------------------------

def test_deep_linking_returns_a_signed_pick(lti):
    fields = lti.authenticate(lti.start_login(user="teacher", message_hint="deep_link"))
    picker = lti.launch(fields)
    assert picker.status_code == 200, picker.text
    assert "Pick an exercise" in picker.text and "A graded exercise (test)" in picker.text
    assert "An invalid definition" not in picker.text
    code = re.search(r'name="code" value="([^"]+)"', picker.text).group(1)
    pick_url = re.search(r'<form method="post" action="([^"]+)"', picker.text).group(1)
    back = requests.post(lti.server.url + pick_url, data={"code": code, "exercise": "graded-score"}, timeout=10,
                         headers={"Origin": lti.server.url})
    assert back.status_code == 200, back.text
    assert f"form-action {lti.platform.url}" in back.headers["Content-Security-Policy"]
    action = re.search(r'<form method="post" action="([^"]+)"', back.text).group(1)
    token = re.search(r'name="JWT" value="([^"]+)"', back.text).group(1)
    returned = requests.post(action, data={"JWT": token}, timeout=10)
    assert returned.status_code == 200, returned.text  # the platform verified it with the tool's JWKS
    claims = lti.platform.deep_link_responses[0]
    assert claims[LTI + "message_type"] == "LtiDeepLinkingResponse"
    assert claims["https://purl.imsglobal.org/spec/lti-dl/claim/data"] == "opaque-123"
    item = claims["https://purl.imsglobal.org/spec/lti-dl/claim/content_items"][0]
    assert item["url"] == lti.platform.tool_launch_url.replace("/lti/launch", "/lti/exercise/graded-score")
    assert item["lineItem"]["scoreMaximum"] == 1.0
    again = requests.post(lti.server.url + pick_url, data={"code": code, "exercise": "graded-score"}, timeout=10)
    assert again.status_code == 400


def test_a_learner_cannot_deep_link(lti):
    lti.platform.overrides = {LTI + "roles": ["http://purl.imsglobal.org/vocab/lis/v2/membership#Learner"]}
    fields = lti.authenticate(lti.start_login(user="mallory", message_hint="deep_link"))
    _refused(lti, lti.launch(fields), "only a course&#39;s instructors")
