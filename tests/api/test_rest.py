"""REST conventions: JSON errors, bad input, OpenAPI completeness, health, headers."""

import re

import pytest
from helpers import PASSWORD
from openapi_spec_validator import validate

from dashboard.auth import users
from dashboard.web.rest import ApiBlueprint


def bearer(accounts, role="admin"):
    return {"Authorization": f"Bearer {accounts[role]}"}


def test_healthz_without_auth(app):
    resp = app.test_client().get("/healthz")
    assert resp.status_code == 200
    assert resp.json["status"] == "ok" and resp.json["database"] == "ok"


def test_version_endpoint(app, accounts):
    from dashboard import __version__

    resp = app.test_client().get("/api/core/version", headers=bearer(accounts, "viewer"))
    assert resp.json["version"] == __version__


@pytest.mark.parametrize("kwargs,status,code", [
    ({"data": "{not json", "content_type": "application/json"}, 400, "malformed_json"),
    ({"data": "name=x", "content_type": "application/x-www-form-urlencoded"}, 415, "unsupported_media_type"),
    ({"json": {"name": 5, "password": PASSWORD, "role": "viewer"}}, 422, "invalid_body"),
    ({"json": {"name": "x", "password": PASSWORD, "role": "viewer", "admin": True}}, 422, "invalid_body"),
    ({"json": {"password": PASSWORD, "role": "viewer"}}, 422, "invalid_body"),
    ({"json": ["a", "list"]}, 422, "invalid_body"),
    ({"json": {"name": "<b>x</b>", "password": PASSWORD, "role": "viewer"}}, 422, "invalid_user"),
    ({"json": {"name": "ok", "password": "short", "role": "viewer"}}, 422, "invalid_user"),
    ({"json": {"name": "ok", "password": PASSWORD, "role": "emperor"}}, 422, "invalid_user"),
])
def test_bad_bodies_get_clear_errors_and_change_nothing(app, st, accounts, kwargs, status, code):
    before = len(users.list_users(st.db))
    resp = app.test_client().post("/api/core/users", headers=bearer(accounts), **kwargs)
    assert resp.status_code == status, resp.json
    assert resp.json["error"]["code"] == code and resp.json["error"]["status"] == status
    assert resp.json["error"]["message"]
    assert len(users.list_users(st.db)) == before


def test_oversized_body_is_refused(app, accounts):
    resp = app.test_client().post("/api/core/users", headers=bearer(accounts),
                                  data="x" * 2_000_000, content_type="application/json")
    assert resp.status_code == 413 and resp.json["error"]["code"] == "request_entity_too_large"


def test_json_errors_for_unknown_routes_and_methods(app, accounts):
    client = app.test_client()
    missing = client.get("/api/core/nothing-here", headers=bearer(accounts))
    assert missing.status_code == 404 and missing.json["error"]["code"] == "not_found"
    wrong_method = client.delete("/api/core/version", headers=bearer(accounts))
    assert wrong_method.status_code == 405 and wrong_method.json["error"]["status"] == 405
    user404 = client.patch("/api/core/users/ghost", json={"role": "viewer"}, headers=bearer(accounts))
    assert user404.status_code == 404 and "ghost" in user404.json["error"]["message"]
    bad_query = client.get("/api/core/audit?limit=-3", headers=bearer(accounts))
    assert bad_query.status_code == 422 and bad_query.json["error"]["code"] == "invalid_query"


def test_html_errors_for_pages(app, logged_in):
    anonymous = app.test_client().get("/core/users", headers={"Accept": "text/html"})
    assert anonymous.status_code == 302 and "/login?next=%2Fcore%2Fusers" in anonymous.headers["Location"]
    client, _ = logged_in("viewer")
    missing = client.get("/core/no-such-page", headers={"Accept": "text/html"})
    assert missing.status_code == 404 and missing.mimetype == "text/html"
    assert "no page core/no-such-page" in missing.get_data(as_text=True)
    forbidden = client.get("/core/users", headers={"Accept": "text/html"})
    assert forbidden.status_code == 403 and 'data-code="forbidden"' in forbidden.get_data(as_text=True)


def test_openapi_documents_every_api_route_and_is_valid(app):
    doc = app.test_client().get("/api/openapi.json").json
    validate(doc)  # a real OpenAPI 3.1 validator
    assert doc["openapi"].startswith("3.1")
    documented = {(path, method) for path, ops in doc["paths"].items() for method in ops}
    missing = []
    for rule in app.url_map.iter_rules():
        if not (rule.rule.startswith("/api/") or rule.rule == "/healthz"):
            continue
        if rule.endpoint == "shell.api_docs":
            continue  # the browsable reference (an HTML page over this document), not an operation
        path = re.sub(r"<(?:[^:<>]+:)?(\w+)>", r"{\1}", rule.rule)  # <int:job_id> too
        for method in rule.methods - {"HEAD", "OPTIONS"}:
            if (path, method.lower()) not in documented:
                missing.append((method, rule.rule))
    assert missing == []
    users_post = doc["paths"]["/api/core/users"]["post"]
    assert users_post["x-permission"] == "core.manage_users"
    assert "requestBody" in users_post and "422" in users_post["responses"]
    assert "/api/hello/greeting" in doc["paths"]  # packages are documented too


def test_api_route_must_declare_permission_or_public():
    api = ApiBlueprint("x", __name__)
    with pytest.raises(ValueError):
        api.get("/nothing", summary="no permission")


def test_security_headers_everywhere(app, accounts):
    client = app.test_client()
    page = client.get("/login")
    csp = page.headers["Content-Security-Policy"]
    assert "script-src 'self'" in csp and "frame-ancestors 'self'" in csp and "unsafe-inline" not in csp
    assert page.headers["X-Frame-Options"] == "SAMEORIGIN"
    assert page.headers["X-Content-Type-Options"] == "nosniff"
    assert client.get("/api/core/me", headers=bearer(accounts)).headers["Cache-Control"] == "no-store"


def test_html_in_names_is_escaped(app, st, accounts):
    users.create_user(st.db, "mallory", PASSWORD, "viewer", display_name='<script>alert("x")</script>')
    html = app.test_client().get("/core/users", headers=bearer(accounts)).get_data(as_text=True)
    assert '<script>alert("x")</script>' not in html
    assert "&lt;script&gt;alert(&#34;x&#34;)&lt;/script&gt;" in html


@pytest.mark.parametrize("path", [
    "/static/pkg/hello/../hooks.py", "/static/pkg/hello/..%2fhooks.py", "/static/pkg/hello/%2e%2e/hooks.py",
    "/static/pkg/hello//etc/passwd", "/static/../dashboard/app.py", "/static/pkg/nope/x.js",
    "/static/pkg/core/../../../../etc/passwd",
])
def test_path_traversal_is_refused(app, path):
    resp = app.test_client().get(path)
    assert resp.status_code in (400, 404)
    assert b"hookimpl" not in resp.data and b"root:" not in resp.data


def test_proxy_fix_builds_urls_under_a_sub_path(make_app, accounts_for):
    app = make_app(proxy_fix={"x_for": 1, "x_proto": 1, "x_host": 1, "x_prefix": 1})
    client = app.test_client()
    headers = {"X-Forwarded-Prefix": "/robot7", "X-Forwarded-Proto": "https", "X-Forwarded-Host": "lab.example.org"}
    resp = client.get("/", headers=headers)
    assert resp.status_code == 302 and resp.headers["Location"].startswith("/robot7/login")
    login_page = client.get("/login", headers=headers).get_data(as_text=True)
    assert 'action="/robot7/login"' in login_page and "/robot7/static/shell.css" in login_page


def test_without_proxy_fix_forwarded_headers_are_ignored(app):
    resp = app.test_client().get("/login", headers={"X-Forwarded-Prefix": "/evil"})
    assert "/evil" not in resp.get_data(as_text=True)
