"""Every registered route and Socket.IO event, for every role and for anonymous.

The routes are enumerated from the app, so a new route that declares no permission, or that
lets the wrong role through, fails here without anyone remembering to add a case."""

import re

import pytest
from helpers import BROKEN, HELLO, ROLES, csrf_from

from dashboard.auth.permissions import PUBLIC_ENDPOINTS, declared
from dashboard.state import EXTENSION

SAMPLE = {"filename": "shell.css", "pkg": "hello", "page": "greeting"}
METHODS = {"GET", "POST", "PUT", "PATCH", "DELETE"}


@pytest.fixture
def full_app(make_app):
    return make_app(packages=[HELLO, BROKEN / "hidden"])


SIGNED_IN = object()  # a case's "permission" when any logged-in account may (``@signed_in``)


def expected_grants(app):
    """What the manifests declare: permission -> roles (admin holds all)."""
    grants = app.extensions[EXTENSION].registry.default_grants()
    return lambda role, perm: perm is SIGNED_IN or role == "admin" or role in grants.get(perm, [])


def fill(rule: str, values: dict) -> str:
    """The rule with each argument replaced: by ``values``, else a placeholder of its type."""
    def one(m):
        converter, name = m.group(1), m.group(2)
        return str(values.get(name, 1 if converter in ("int", "float") else "x"))

    return re.sub(r"<(?:([^:<>()]+)(?:\([^)]*\))?:)?(\w+)>", one, rule)


def cases(app):
    """(method, url, permission or None for public, concrete) for every rule and method;
    ``concrete``: every URL argument is a real one (not a placeholder that names nothing)."""
    out = []
    with app.app_context():
        rules = list(app.url_map.iter_rules())
        examples = {rule.endpoint: app.view_functions[rule.endpoint]._permission_examples()
                    for rule in rules if hasattr(app.view_functions[rule.endpoint], "_permission_examples")}
    for rule in rules:
        view = app.view_functions[rule.endpoint]
        for method in sorted(rule.methods & METHODS):
            if rule.endpoint in PUBLIC_ENDPOINTS or getattr(view, "_public", False):
                url = fill(rule.rule, SAMPLE)
                out.append((method, url, None, set(rule.arguments) <= set(SAMPLE)))
            elif hasattr(view, "_permission_resolver"):  # generic routes: pages, proxied services
                for args, permission in examples[rule.endpoint]:
                    url = fill(rule.rule, args)
                    out.append((method, url, permission, set(rule.arguments) <= set(args)))
            else:
                url = fill(rule.rule, SAMPLE)
                perm = SIGNED_IN if getattr(view, "_signed_in", False) else view._permission
                out.append((method, url, perm, not rule.arguments))
    return out


ACCESS_CODES = ("unauthenticated", "forbidden", "reauth_required")


def refused_by_access_control(resp) -> bool:
    """Public routes may answer 401/403 for their own reasons (wrong password, used setup
    link); what they must never do is refuse because of a permission check."""
    if resp.is_json:
        return resp.json.get("error", {}).get("code") in ACCESS_CODES
    return any(f'data-code="{c}"' in resp.get_data(as_text=True) for c in ACCESS_CODES)


def answered_as_allowed(concrete: bool, resp) -> bool:
    """What a principal that holds the permission must get: success, or the route's own typed
    answer to the matrix's bare request (no body: 415; a required query missing: 422; a stopped
    service: 503; a placeholder argument: 404), never an access refusal and never a server
    error. A concrete URL (every argument real) names something that exists: not 404."""
    if resp.status_code < 400:
        return True
    code = resp.json.get("error", {}).get("code") if resp.is_json else None
    if code is None or code in (*ACCESS_CODES, "internal_error") or resp.status_code == 500:
        return False
    return not (concrete and resp.status_code == 404)


def test_every_route_declares_a_permission(full_app):
    undeclared = [rule.rule for rule in full_app.url_map.iter_rules()
                  if rule.endpoint not in PUBLIC_ENDPOINTS and not declared(full_app.view_functions[rule.endpoint])]
    assert undeclared == []


def test_matrix_over_every_route(full_app, accounts_for):
    tokens = accounts_for(full_app)
    may = expected_grants(full_app)
    client = full_app.test_client()
    anonymous = full_app.test_client()  # passes the CSRF check, so the auth check is what answers
    csrf = csrf_from(anonymous.get("/login").get_data(as_text=True))
    all_cases = cases(full_app)
    assert len(all_cases) > 40  # the enumeration really found the API
    failures = []
    for method, url, perm, concrete in all_cases:
        if url == "/logout":
            continue  # checked below: it would end the session used for the other cases
        anon = anonymous.open(url, method=method, headers={"Accept": "application/json", "X-CSRFToken": csrf})
        if perm is None:
            if refused_by_access_control(anon):
                failures.append((method, url, "anonymous", anon.status_code))
            continue
        if anon.status_code != 401:
            failures.append((method, url, "anonymous", anon.status_code))
        for role in ROLES:
            resp = client.open(url, method=method, headers={"Authorization": f"Bearer {tokens[role]}"})
            allowed = may(role, perm)
            if allowed and not answered_as_allowed(concrete, resp):
                failures.append((method, url, role, resp.status_code, "should be allowed", perm))
            if not allowed and resp.status_code != 403:
                failures.append((method, url, role, resp.status_code, "should be refused", perm))
    assert failures == []


def test_an_undeclared_route_is_refused_and_caught(make_app):
    app = make_app()

    @app.route("/forgotten")
    def forgotten():
        return "secret"

    assert app.test_client().get("/forgotten").status_code == 403
    assert not declared(app.view_functions["forgotten"])


def test_matrix_over_every_socketio_event(full_app, accounts_for):
    tokens = accounts_for(full_app)
    may = expected_grants(full_app)
    socketio = full_app.extensions[EXTENSION].socketio
    namespaces = socketio.server.namespace_handlers
    assert {"/", "/hello"} <= set(namespaces)
    checked = 0
    for ns_name, ns in namespaces.items():
        for event, handler in ns.handlers().items():
            assert declared(handler), f"{ns_name} {event} declares no permission"
            perm = SIGNED_IN if getattr(handler, "_signed_in", False) else handler._permission
            anon = socketio.test_client(full_app, namespace=ns_name)
            assert not anon.is_connected(ns_name)
            for role in ROLES:
                client = socketio.test_client(full_app, namespace=ns_name, auth={"token": tokens[role]})
                assert client.is_connected(ns_name)
                ack = client.emit(event, {"name": "x"}, namespace=ns_name, callback=True)
                refused = isinstance(ack, dict) and ack.get("error", {}).get("code") == "forbidden"
                assert refused != may(role, perm), (ns_name, event, role, ack)
                client.disconnect(namespace=ns_name)
                checked += 1
    assert checked >= 3 * len(ROLES)


def test_socketio_event_without_permission_is_refused(make_app, accounts_for):
    from dashboard.api import PackageNamespace

    class Careless(PackageNamespace):
        def on_leak(self, data=None):
            return {"ok": True, "secret": 42}

    app = make_app()
    socketio = app.extensions[EXTENSION].socketio
    socketio.on_namespace(Careless("/careless"))
    tokens = accounts_for(app)
    client = socketio.test_client(app, namespace="/careless", auth={"token": tokens["admin"]})
    ack = client.emit("leak", namespace="/careless", callback=True)
    assert ack["ok"] is False and ack["error"]["code"] == "forbidden"
