"""What an adversarial run broke on the web side (issue 20): tokens minted past the
re-authentication window, the setup link raced and guessed, weak passwords, CSRF tokens that
outlive a login."""

from __future__ import annotations

import sqlite3
import threading
import time

import pytest
import requests
from sqlalchemy import update

from dashboard.auth import passwords, tokens, users
from dashboard.storage.schema import sessions as sessions_table

from helpers import PASSWORD, csrf_from, login


def _age_logins(st, seconds: float) -> None:
    with st.db.transaction() as conn:
        conn.execute(update(sessions_table).values(auth_at=time.time() - seconds))


def test_creating_a_token_needs_a_recent_login(app, st, logged_in):
    client, csrf = logged_in("admin")
    _age_logins(st, 3600)
    before = len(tokens.list_tokens(st.db))
    resp = client.post("/api/core/tokens", json={"name": "late", "role": "admin"}, headers={"X-CSRFToken": csrf})
    assert resp.status_code == 401 and resp.json["error"]["code"] == "reauth_required"
    assert len(tokens.list_tokens(st.db)) == before  # nothing was minted
    assert client.post("/reauth", data={"password": PASSWORD, "csrf_token": csrf}).status_code == 302
    made = client.post("/api/core/tokens", json={"name": "fresh", "role": "admin"}, headers={"X-CSRFToken": csrf})
    assert made.status_code == 201
    # ... and the token made then can do what the recent login could, no more
    bearer = {"Authorization": f"Bearer {made.json['token']}"}
    assert app.test_client().get("/api/core/users", headers=bearer).status_code == 200


def test_a_token_never_carries_more_than_its_creator(app, st, accounts):
    client = app.test_client()
    admin = users.get_user(st.db, "admin")
    narrow, _ = tokens.create(st.db, admin["id"], "operator", "narrow")  # an admin's operator-role token
    minted = client.post("/api/core/tokens", json={"role": "admin"}, headers={"Authorization": f"Bearer {narrow}"})
    assert minted.status_code == 403 and "cannot carry more" in minted.json["error"]["message"]
    op = {"Authorization": f"Bearer {accounts['operator']}"}
    for role in ("admin", "developer"):
        wider = client.post("/api/core/tokens", json={"name": "wider", "role": role}, headers=op)
        assert wider.status_code == 403 and "cannot carry more" in wider.json["error"]["message"]
    assert client.post("/api/core/tokens", json={"name": "same", "role": "operator"}, headers=op).status_code == 201
    assert {t["role"] for t in tokens.list_tokens(st.db) if t["user"] == "operator"} == {"operator"}
    assert not any(t["role"] == "admin" and t["name"] != "test" for t in tokens.list_tokens(st.db))


def test_logging_in_rotates_the_csrf_token(app, accounts):
    client = app.test_client()
    before = csrf_from(client.get("/login").get_data(as_text=True))
    assert login(client, "admin").status_code == 302
    after = csrf_from(client.get("/").get_data(as_text=True))
    assert after != before
    body = {"name": "fixated", "password": PASSWORD, "role": "viewer"}
    stale = client.post("/api/core/users", json=body, headers={"X-CSRFToken": before})
    assert stale.status_code == 400 and stale.json["error"]["code"] == "csrf_failed"
    assert client.post("/api/core/users", json=body, headers={"X-CSRFToken": after}).status_code == 201


@pytest.mark.parametrize("weak", ["password", " " * 8, "12345678", "abcdefgh", "87654321", "abcabcabc",
                                  "Password1!", "qwertyuiop", "iloveyou", "robot-dashboard", "dashboard2026",
                                  "newbie2026"])
def test_common_and_trivial_passwords_are_refused(app, accounts, weak):
    client = app.test_client()
    admin = {"Authorization": f"Bearer {accounts['admin']}"}
    resp = client.post("/api/core/users", json={"name": "newbie", "password": weak, "role": "viewer"}, headers=admin)
    assert resp.status_code == 422, resp.json
    assert "password" in resp.json["error"]["message"]


def test_long_uncommon_passwords_are_accepted_without_composition_rules():
    for fine in [PASSWORD, "all lowercase words here", "Tr0ub4dor&3x", "zq8 rn2 vk5"]:
        passwords.check_policy(fine, ("newbie",))
    assert "password" in passwords.blocklist() and len(passwords.blocklist()) > 100


def _admins(server) -> int:
    with sqlite3.connect(server.data_dir / "dashboard.db") as db:
        return db.execute("SELECT count(*) FROM users WHERE role = 'admin'").fetchone()[0]


def test_the_setup_link_makes_one_admin_under_concurrent_use(live_server):
    server = live_server()
    link = server.setup_url
    racers = 6
    forms = []
    for i in range(racers):  # each racer has its own browser session and CSRF token
        s = requests.Session()
        forms.append((s, csrf_from(s.get(link, timeout=10).text)))
    token = link.split("token=", 1)[1]
    start = threading.Barrier(racers)
    codes: list[int] = []

    def race(i):
        s, csrf = forms[i]
        data = {"token": token, "username": f"root{i}", "password": PASSWORD, "confirm": PASSWORD,
                "csrf_token": csrf}
        start.wait()
        codes.append(s.post(server.url + "/setup", data=data, allow_redirects=False, timeout=30).status_code)

    threads = [threading.Thread(target=race, args=(i,)) for i in range(racers)]
    for t in threads:
        t.start()
    for t in threads:
        t.join(60)
    assert sorted(codes) == [302] + [403] * (racers - 1), codes
    assert _admins(server) == 1


def test_guessing_the_setup_token_is_rate_limited(live_server):
    server = live_server()
    codes = [requests.get(f"{server.url}/setup?token=guess{i}", timeout=10).status_code for i in range(8)]
    assert codes[:5] == [403] * 5 and set(codes[5:]) == {429}, codes
    # while limited, even the right token waits: guessing it is no faster than the limit
    assert requests.get(server.setup_url, timeout=10).status_code == 429
    assert _admins(server) == 0


def test_rest_is_rate_limited_per_user(app, st, accounts):
    client = app.test_client()
    admin = {"Authorization": f"Bearer {accounts['admin']}"}
    assert client.put("/api/core/settings/core", headers=admin,
                      json={"api_requests_per_minute": 10}).status_code == 200
    viewer = users.get_user(st.db, "viewer")
    second, _ = tokens.create(st.db, viewer["id"], "viewer", "second")  # the same user's other token
    codes = [client.get("/api/core/me", headers={"Authorization": f"Bearer {accounts['viewer']}"}).status_code
             for _ in range(6)]
    codes += [client.get("/api/core/me", headers={"Authorization": f"Bearer {second}"}).status_code
              for _ in range(6)]
    assert codes == [200] * 10 + [429] * 2, codes
    limited = client.get("/api/core/me", headers={"Authorization": f"Bearer {second}"})
    assert limited.json["error"]["code"] == "rate_limited" and "Retry-After" in limited.headers
    # another user is not slowed down by the first one's flood
    op = {"Authorization": f"Bearer {accounts['operator']}"}
    assert client.get("/api/core/me", headers=op).status_code == 200


def test_embed_urls_use_the_configured_public_url(make_app, accounts_for):
    from helpers import HELLO

    app = make_app(packages=[HELLO], public_url="https://dash.example.org/robots/")
    accounts = accounts_for(app)
    resp = app.test_client().post(
        "/api/core/embed-links", headers={"Authorization": f"Bearer {accounts['admin']}", "Host": "evil.example"},
        json={"package": "hello", "page": "greeting", "role": "viewer"})
    assert resp.status_code == 201
    assert resp.json["url"].startswith("https://dash.example.org/robots/embed/hello/greeting?grant=rde_"), resp.json


def test_a_newline_in_a_path_cannot_forge_a_log_line(live_server):
    server = live_server()
    forged = "2026-01-01 00:00:00,000 ERROR dashboard: FORGED-LINE"
    resp = requests.get(f"{server.url}/api/core/settings/x%0a{forged.replace(' ', '%20')}",
                        headers={"Accept": "application/json"}, timeout=10)
    assert resp.status_code == 401
    time.sleep(0.3)  # the server's output is read by a thread
    lines = list(server.lines)
    assert not any(line.startswith("2026-01-01") for line in lines)
    assert any("x\\n2026-01-01 00:00:00,000 ERROR dashboard: FORGED-LINE" in line for line in lines), lines[-5:]


def test_socketio_http_responses_carry_the_security_headers(app):
    resp = app.test_client().get("/socket.io/?EIO=4&transport=polling")
    assert resp.status_code == 200 and resp.get_data(as_text=True).startswith("0{")  # an Engine.IO open packet
    assert resp.headers["X-Content-Type-Options"] == "nosniff"
    assert "frame-ancestors 'none'" in resp.headers["Content-Security-Policy"]
    assert resp.headers["X-Frame-Options"] == "DENY" and resp.headers["Cache-Control"] == "no-store"
    assert resp.headers["Referrer-Policy"] == "same-origin"


def test_trace_is_refused_with_the_allowed_methods(app):
    resp = app.test_client().open("/healthz", method="TRACE")
    assert resp.status_code == 405
    assert "GET" in {m.strip() for m in resp.headers["Allow"].split(",")} and "TRACE" not in resp.headers["Allow"]


def test_openapi_keeps_each_model_and_documents_the_error_statuses(app, accounts):
    doc = app.test_client().get("/api/openapi.json").json
    schemas = doc["components"]["schemas"]
    healthz = doc["paths"]["/healthz"]["get"]["responses"]["200"]["content"]["application/json"]["schema"]
    assert healthz == {"$ref": "#/components/schemas/Health"}
    assert {"status", "version", "database", "packages_active", "packages_failed"} <= set(schemas["Health"]["properties"])
    assert "DiagnosticsHealth" in schemas  # the diagnostics package's own model, under its own name
    add_user = doc["paths"]["/api/core/users"]["post"]["responses"]
    assert {"201", "400", "401", "403", "415", "422", "429", "default"} <= set(add_user)
    remove_user = doc["paths"]["/api/core/users/{name}"]["delete"]["responses"]
    assert {"204", "404", "default"} <= set(remove_user)
    ide_start = doc["paths"]["/api/ide/services/{service}/start"]["post"]["responses"]
    assert {"202", "404", "409", "429", "503"} <= set(ide_start)  # what the route itself declares
    # the statuses a client meets are in the document, with the error body
    admin = {"Authorization": f"Bearer {accounts['admin']}"}
    client = app.test_client()
    assert client.post("/api/core/users", data="x", headers={**admin, "Content-Type": "text/plain"}).status_code == 415
    assert client.delete("/api/core/users/nobody", headers=admin).status_code == 404
    assert add_user["415"]["content"]["application/json"]["schema"] == {"$ref": "#/components/schemas/ErrorResponse"}
