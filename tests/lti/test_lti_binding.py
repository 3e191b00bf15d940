"""A launch is accepted only in the browser that started its login (login CSRF), and only for
this tool's own URLs (target_link_uri). The browser side of the client-side storage is in
test_lti_course_browser.py; here the protocol, with plain HTTP requests."""

from __future__ import annotations

import re

import requests
from lti_platform import STORAGE_FRAME

LTI = "https://purl.imsglobal.org/spec/lti/claim/"


def _attr(page: str, name: str) -> str:
    return re.search(rf'{name}="([^"]*)"', page).group(1).replace("&amp;", "&")


def test_a_launch_without_its_state_cookie_offers_a_new_window_and_makes_no_account(lti):
    fields = lti.authenticate(lti.start_login(user="nina", exercise="graded-score"))
    resp = lti.launch(fields, cookies=False)  # a frame where the browser blocks cookies
    assert resp.status_code == 400
    assert "This exercise needs a new window" in resp.text and "A graded exercise" not in resp.text
    assert lti.accounts() == []
    relogin = _attr(resp.text, 'id="lti-relogin" href')
    # the new window: top-level, the login starts again and its cookie is first-party
    again = requests.get(lti.server.url + relogin, allow_redirects=False, timeout=10)
    assert again.status_code == 302 and again.headers["Location"].startswith(f"{lti.platform.url}/auth?")
    cookie = again.headers["Set-Cookie"]
    assert "SameSite=None" in cookie and "Secure" in cookie and "HttpOnly" in cookie and "Path=/lti/launch" in cookie
    lti.cookies.update(again.cookies.get_dict())
    opened = lti.launch(lti.authenticate(again))
    assert opened.status_code == 200 and "A graded exercise (test)" in opened.text
    assert len(lti.accounts()) == 1
    assert requests.get(lti.server.url + relogin, allow_redirects=False, timeout=10).status_code == 400  # once


def test_someone_elses_launch_form_is_not_accepted_in_another_browser(lti):
    """Login CSRF: the attacker completes a login of their own and has the victim's browser post
    its form; the victim's browser holds a state cookie, but of its own login."""
    attacker = lti.authenticate(lti.start_login(user="mallory", exercise="graded-score"))
    lti.cookies.clear()
    lti.authenticate(lti.start_login(user="victim", exercise="graded-score"))  # the victim's own cookie
    resp = lti.launch(attacker)
    assert resp.status_code == 400 and "This exercise needs a new window" in resp.text
    assert lti.accounts() == []


def test_a_login_for_a_target_that_is_not_this_tool_is_refused(lti):
    for target in ("https://evil.example/lti/exercise/graded-score",
                   lti.server.url + "/lti/exercise/graded-score/../../admin",
                   lti.server.url + "/core/users", "not a URL"):
        resp = requests.get(lti.platform.login_start_url(user="x", target=target), timeout=10,
                            allow_redirects=False)
        assert resp.status_code == 400, target
        assert "is not a launch URL of this tool" in resp.text
    assert lti.accounts() == []


def test_a_launch_whose_target_is_not_this_tool_is_refused(lti):
    lti.platform.overrides = {LTI + "target_link_uri": "https://evil.example/phish"}
    resp = lti.launch(lti.authenticate(lti.start_login(user="oscar", exercise="graded-score")))
    assert resp.status_code == 400 and "https://evil.example/phish is not a launch URL of this tool" in resp.text
    lti.platform.overrides = {LTI + "target_link_uri": lti.platform.tool_launch_url.replace(
        "/lti/launch", "/lti/exercise/drive-a-square"), LTI + "custom": {"exercise": "graded-score"}}
    resp = lti.launch(lti.authenticate(lti.start_login(user="oscar", exercise="graded-score")))
    assert resp.status_code == 400 and "names exercise &#39;drive-a-square&#39; and its custom" in resp.text
    assert lti.accounts() == []
    # the launch URL itself with the custom parameter (a deep-linked item) is fine
    lti.platform.overrides = {LTI + "target_link_uri": lti.platform.tool_launch_url,
                              LTI + "custom": {"exercise": "graded-score"}}
    resp = lti.launch(lti.authenticate(lti.start_login(user="oscar", exercise="graded-score")))
    assert resp.status_code == 200 and "A graded exercise (test)" in resp.text


def test_with_the_platforms_storage_the_state_is_checked_by_the_page(lti):
    start = requests.get(lti.platform.login_start_url(user="petra", exercise="graded-score",
                                                      storage_target=STORAGE_FRAME), timeout=10)
    assert start.status_code == 200 and "rd_lti_" not in start.headers.get("Set-Cookie", "")  # the storage instead
    assert _attr(start.text, "data-mode") == "put" and _attr(start.text, "data-target") == STORAGE_FRAME
    assert _attr(start.text, "data-origin") == lti.platform.url
    state = _attr(start.text, "data-value")
    assert _attr(start.text, "data-key") == f"state_{state}"
    auth = requests.get(_attr(start.text, "data-next"), timeout=10).text  # the page goes on to the platform
    fields = dict(re.findall(r'name="(id_token|state)" value="([^"]+)"', auth))
    page = lti.launch(fields, cookies=False)
    assert page.status_code == 200 and _attr(page.text, "data-mode") == "get"
    assert lti.accounts() == []  # nothing yet: the page asks the storage first
    confirm_url = lti.server.url + _attr(page.text, 'method="post" action')
    code = _attr(page.text, 'name="code" value')
    same_origin = {"Origin": lti.server.url, "Sec-Fetch-Site": "same-origin"}
    # another site cannot post the confirmation (it would be login CSRF again)
    cross = requests.post(confirm_url, data={"code": code, "state": state}, timeout=10,
                          headers={"Origin": lti.platform.url, "Sec-Fetch-Site": "cross-site"})
    assert cross.status_code == 403
    wrong = requests.post(confirm_url, data={"code": code, "state": "not-the-state"}, headers=same_origin, timeout=10)
    assert wrong.status_code == 400 and "not started in this browser" in wrong.text
    assert lti.accounts() == []
    # the code is used up by a wrong answer: a new launch
    start = requests.get(lti.platform.login_start_url(user="petra", exercise="graded-score",
                                                      storage_target=STORAGE_FRAME), timeout=10)
    state = _attr(start.text, "data-value")
    auth = requests.get(_attr(start.text, "data-next"), timeout=10).text
    page = lti.launch(dict(re.findall(r'name="(id_token|state)" value="([^"]+)"', auth)), cookies=False)
    done = requests.post(confirm_url, data={"code": _attr(page.text, 'name="code" value'), "state": state},
                         headers=same_origin, timeout=10)
    assert done.status_code == 200 and "A graded exercise (test)" in done.text
    assert len(lti.accounts()) == 1
