"""CSRF is decided by the credential that authenticated a request, on every unsafe method; a
JSON body nested deeper than the decoder goes is a 400, on every JSON endpoint."""

import re

import pytest

from dashboard.state import EXTENSION
from dashboard.web.rest import Operation

NESTED = "[" * 100_000 + "]" * 100_000  # 200 KB


def users_named(app, name):
    from dashboard.auth import users

    return users.get_user(app.extensions[EXTENSION].db, name)


def test_a_cookie_session_with_a_garbage_bearer_header_still_needs_the_csrf_token(app, logged_in):
    client, _csrf = logged_in("admin")
    resp = client.post("/api/core/users", json={"name": "mallory", "password": "x" * 20, "role": "viewer"},
                       headers={"Authorization": "Bearer garbage"})
    assert resp.status_code == 400 and resp.json["error"]["code"] == "csrf_failed"
    assert users_named(app, "mallory") is None


def test_a_cookie_session_with_another_users_valid_token_needs_the_csrf_token(app, accounts, logged_in):
    client, _csrf = logged_in("viewer")
    resp = client.post("/api/core/users", json={"name": "mallory", "password": "x" * 20, "role": "viewer"},
                       headers={"Authorization": f"Bearer {accounts['admin']}"})
    assert resp.status_code == 400 and resp.json["error"]["code"] == "csrf_failed"
    assert users_named(app, "mallory") is None


@pytest.mark.parametrize("method, url, body", [
    ("POST", "/api/core/roles", {"name": "intruders"}),
    ("PUT", "/api/core/roles/operator/permissions", {"permissions": []}),
    ("PATCH", "/api/core/users/viewer", {"display_name": "changed"}),
    ("DELETE", "/api/core/users/viewer", None),
])
def test_every_unsafe_method_from_a_cookie_session_needs_the_csrf_token(app, accounts, logged_in, method, url, body):
    client, csrf = logged_in("admin")
    before = users_named(app, "viewer")
    refused = client.open(url, method=method, json=body)
    assert refused.status_code == 400 and refused.json["error"]["code"] == "csrf_failed"
    assert users_named(app, "viewer") == before  # nothing changed
    assert "intruders" not in [r["name"] for r in client.get("/api/core/roles").json]
    # the same request with the token is not refused by CSRF (it may need a recent login: 401)
    allowed = client.open(url, method=method, json=body, headers={"X-CSRFToken": csrf})
    assert allowed.status_code != 400, allowed.json


def test_a_valid_bearer_token_needs_no_csrf_token(app, accounts):
    client = app.test_client()
    resp = client.delete("/api/core/users/viewer", headers={"Authorization": f"Bearer {accounts['admin']}"})
    assert resp.status_code == 204
    assert users_named(app, "viewer") is None


def json_routes(app):
    for rule in app.url_map.iter_rules():
        op: Operation | None = getattr(app.view_functions.get(rule.endpoint), "_operation", None)
        if op is not None and op.body is not None:
            ints = set(re.findall(r"<int:(\w+)>", rule.rule))
            args = {name: 1 if name in ints else "x" for name in rule.arguments}
            yield op.method, rule, args


def test_deeply_nested_json_is_a_400_on_every_json_endpoint(app, accounts):
    client = app.test_client()
    headers = {"Authorization": f"Bearer {accounts['admin']}", "Content-Type": "application/json"}
    routes = list(json_routes(app))
    assert len(routes) >= 10  # core's, hello's and the bundled packages' bodies
    failures = []
    with app.test_request_context():
        from flask import url_for

        for method, rule, args in routes:
            url = url_for(rule.endpoint, **args)
            resp = client.open(url, method=method, data=NESTED, headers=headers)
            if resp.status_code != 400 or resp.json["error"]["code"] != "malformed_json":
                failures.append((method, url, resp.status_code))
    assert failures == []


def test_openapi_names_the_session_cookie_the_dashboard_sets(app, accounts):
    doc = app.test_client().get("/api/openapi.json").json
    cookie = doc["components"]["securitySchemes"]["session"]
    assert cookie == {**cookie, "in": "cookie", "name": "rd_session"}
    assert app.config["SESSION_COOKIE_NAME"] == "rd_session"
