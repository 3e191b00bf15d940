"""Accounts, sessions, tokens, CSRF, rate limiting, setup link, re-authentication, audit."""

import time

from helpers import PASSWORD, csrf_from, login

from dashboard.auth import audit, setup_link, tokens, users
from dashboard.storage.database import now
from sqlalchemy import select, text, update
from dashboard.storage.schema import api_tokens, sessions as sessions_table


def test_passwords_are_argon2_hashed(st):
    users.create_user(st.db, "ada", PASSWORD, "viewer")
    with st.db.transaction() as conn:
        stored = conn.execute(text("SELECT password_hash FROM users WHERE name='ada'")).scalar_one()
    assert stored.startswith("$argon2id$") and PASSWORD not in stored
    assert users.authenticate(st.db, "ada", PASSWORD)["name"] == "ada"
    assert users.authenticate(st.db, "ada", "wrong password") is None
    assert users.authenticate(st.db, "nobody", PASSWORD) is None


def test_login_logout_and_session_ends_server_side(app, accounts):
    client = app.test_client()
    assert login(client, "viewer", "wrong-password").status_code == 401
    assert login(client, "viewer").status_code == 302
    home = client.get("/")
    assert home.status_code == 200
    cookie = client.get_cookie("rd_session")
    resp = client.post("/logout", data={"csrf_token": csrf_from(home.get_data(as_text=True))})
    assert resp.status_code == 302 and resp.headers["Location"].endswith("/login")
    # replaying the old cookie does not bring the session back
    replay = app.test_client()
    replay.set_cookie("rd_session", cookie.value)
    assert replay.get("/api/core/me").status_code == 401


def test_session_expiry_and_password_change_end_sessions(app, st, accounts):
    client = app.test_client()
    login(client, "operator")
    assert client.get("/api/core/me").status_code == 200
    users.set_password(st.db, "operator", "another long password")
    assert client.get("/api/core/me").status_code == 401
    login(client, "operator", "another long password")
    assert client.get("/api/core/me").status_code == 200
    with st.db.transaction() as conn:
        conn.execute(update(sessions_table).values(expires_at=now() - 1))
    assert client.get("/api/core/me").status_code == 401


def test_login_rate_limited_per_client_and_per_user(app, accounts):
    client = app.test_client()
    codes = [login(client, "admin", "wrong password").status_code for _ in range(6)]
    assert codes[:5] == [401] * 5 and codes[5] == 429
    # the right password is refused too while limited (no oracle for brute force)
    assert login(client, "admin").status_code == 429
    assert audit.recent(app.extensions["robot_dashboard"].db, action="login")[0]["ok"] is False


def test_csrf_required_for_cookie_sessions_not_for_bearer(app, accounts, logged_in):
    client, csrf = logged_in("admin")
    body = {"name": "newbie", "password": PASSWORD, "role": "viewer"}
    refused = client.post("/api/core/users", json=body)
    assert refused.status_code == 400 and refused.json["error"]["code"] == "csrf_failed"
    assert client.post("/api/core/users", json=body, headers={"X-CSRFToken": "forged"}).status_code == 400
    assert users.get_user(app.extensions["robot_dashboard"].db, "newbie") is None
    ok = client.post("/api/core/users", json=body, headers={"X-CSRFToken": csrf})
    assert ok.status_code == 201
    bearer = app.test_client().post("/api/core/users", json={**body, "name": "other"},
                                    headers={"Authorization": f"Bearer {accounts['admin']}"})
    assert bearer.status_code == 201


def test_setup_link_creates_first_admin_once(app, st):
    token = setup_link.issue(st.db)
    client = app.test_client()
    assert client.get("/setup?token=wrong").status_code == 403
    form = client.get(f"/setup?token={token}")
    assert form.status_code == 200
    csrf = csrf_from(form.get_data(as_text=True))
    data = {"token": token, "username": "root", "password": PASSWORD, "confirm": PASSWORD, "csrf_token": csrf}
    mismatch = client.post("/setup", data={**data, "confirm": "different"})
    assert mismatch.status_code == 400 and users.count_admins(st.db) == 0
    resp = client.post("/setup", data=data)
    assert resp.status_code == 302
    assert users.get_user(st.db, "root")["role"] == "admin"
    assert client.get("/api/core/me").json["name"] == "root"  # logged in
    again = app.test_client()
    assert again.get(f"/setup?token={token}").status_code == 403
    csrf2 = csrf_from(again.get("/login").get_data(as_text=True))
    assert again.post("/setup", data={**data, "username": "evil", "csrf_token": csrf2}).status_code == 403
    assert users.get_user(st.db, "evil") is None
    assert setup_link.issue(st.db) is None  # no new link once an admin exists


def test_dangerous_permission_needs_recent_login(app, st, logged_in):
    client, csrf = logged_in("admin")
    with st.db.transaction() as conn:
        conn.execute(update(sessions_table).values(auth_at=time.time() - 3600))
    body = {"name": "late", "password": PASSWORD, "role": "viewer"}
    resp = client.post("/api/core/users", json=body, headers={"X-CSRFToken": csrf})
    assert resp.status_code == 401 and resp.json["error"]["code"] == "reauth_required"
    assert client.get("/api/core/users").status_code == 200  # viewing is not dangerous
    page = client.get("/reauth")
    bad = client.post("/reauth", data={"password": "nope", "csrf_token": csrf})
    assert page.status_code == 200 and bad.status_code == 401
    assert client.post("/reauth", data={"password": PASSWORD, "csrf_token": csrf, "next": "/core/users"}).status_code == 302
    assert client.post("/api/core/users", json=body, headers={"X-CSRFToken": csrf}).status_code == 201


def test_api_tokens_hashed_scoped_expiring_revocable(app, st, accounts):
    client = app.test_client()
    dev = users.get_user(st.db, "developer")
    secret, info = tokens.create(st.db, dev["id"], "viewer", "narrow")
    with st.db.transaction() as conn:
        stored = conn.execute(select(api_tokens.c.secret_hash).where(api_tokens.c.id == info["id"])).scalar_one()
    assert secret.split("_", 2)[2] not in stored
    headers = {"Authorization": f"Bearer {secret}"}
    me = client.get("/api/core/me", headers=headers).json
    assert me["role"] == "viewer" and "core.own_tokens" not in me["permissions"]
    # a token can never exceed its owner's current role
    viewer = users.get_user(st.db, "viewer")
    wide, _ = tokens.create(st.db, viewer["id"], "admin", "too wide")
    assert client.get("/api/core/users", headers={"Authorization": f"Bearer {wide}"}).status_code == 403
    tokens.revoke(st.db, info["id"])
    assert client.get("/api/core/me", headers=headers).status_code == 401
    short, short_info = tokens.create(st.db, dev["id"], "developer", "short", ttl_s=60)
    with st.db.transaction() as conn:
        conn.execute(update(api_tokens).where(api_tokens.c.id == short_info["id"]).values(expires_at=now() - 1))
    assert client.get("/api/core/me", headers={"Authorization": f"Bearer {short}"}).status_code == 401
    for bad in ["", "rdt_", "rdt_x_y", "nonsense", "rdt_" + "a" * 500]:
        resp = client.get("/api/core/me", headers={"Authorization": f"Bearer {bad}"})
        assert resp.status_code == 401 and resp.json["error"]["code"] == "unauthenticated"


def test_tokens_over_rest_shown_once_and_owner_rules(app, st, accounts):
    client = app.test_client()
    op = {"Authorization": f"Bearer {accounts['operator']}"}
    created = client.post("/api/core/tokens", json={"name": "script"}, headers=op)
    assert created.status_code == 201
    token = created.json["token"]
    assert client.get("/api/core/me", headers={"Authorization": f"Bearer {token}"}).json["name"] == "operator"
    listed = client.get("/api/core/tokens", headers=op).json
    assert all("token" not in t and "secret_hash" not in t for t in listed)
    other = client.post("/api/core/tokens", json={"user": "viewer"}, headers=op)
    assert other.status_code == 403
    assert client.get("/api/core/tokens?all=true", headers=op).status_code == 403
    admin_token = next(t for t in tokens.list_tokens(st.db) if t["user"] == "admin")
    assert client.delete(f"/api/core/tokens/{admin_token['id']}", headers=op).status_code == 403


def test_role_editing_changes_access_and_is_audited(app, st, accounts):
    client = app.test_client()
    admin = {"Authorization": f"Bearer {accounts['admin']}"}
    viewer = {"Authorization": f"Bearer {accounts['viewer']}"}
    assert client.get("/hello/greeting", headers=viewer).status_code == 200
    resp = client.put("/api/core/roles/viewer/permissions", json={"permissions": ["core.view"]}, headers=admin)
    assert resp.status_code == 200 and resp.json["permissions"] == ["core.view"]
    assert client.get("/hello/greeting", headers=viewer).status_code == 403
    assert client.put("/api/core/roles/viewer/permissions", json={"permissions": ["made.up"]}, headers=admin).status_code == 422
    assert client.put("/api/core/roles/admin/permissions", json={"permissions": []}, headers=admin).status_code == 422
    client.patch("/api/core/users/viewer", json={"role": "operator"}, headers=admin)
    actions = [e["action"] for e in audit.recent(st.db)]
    assert "role_permissions" in actions and "role_change" in actions
    log = client.get("/api/core/audit", headers=admin).json
    assert any(e["action"] == "role_change" and e["target"] == "viewer" for e in log)


def test_last_admin_cannot_be_removed_or_demoted(app, accounts):
    client = app.test_client()
    admin = {"Authorization": f"Bearer {accounts['admin']}"}
    assert client.delete("/api/core/users/admin", headers=admin).status_code == 409
    assert client.patch("/api/core/users/admin", json={"role": "viewer"}, headers=admin).status_code == 422
