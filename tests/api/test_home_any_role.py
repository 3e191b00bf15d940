"""The home page is where every login lands: an account whose role holds only a package's
permission (no core.view), or none at all, sees it with the pages it may open and nothing else,
and can log out and re-authenticate; everything else stays denied. Real app, real sessions
(the login form), roles made through the REST API as the roles page makes them."""

from urllib.parse import urlparse

import pytest
from helpers import PASSWORD, csrf_from, login

from dashboard.auth import tokens, users
from dashboard.state import EXTENSION


@pytest.fixture
def make_role(app, accounts):
    admin = {"Authorization": f"Bearer {accounts['admin']}"}
    client = app.test_client()

    def _make(name: str, permissions: list[str]):
        assert client.post("/api/core/roles", json={"name": name}, headers=admin).status_code == 201
        put = client.put(f"/api/core/roles/{name}/permissions", json={"permissions": permissions}, headers=admin)
        assert put.status_code == 200 and put.json["permissions"] == sorted(permissions), put.json
        users.create_user(app.extensions[EXTENSION].db, name, PASSWORD, name)
        session = app.test_client()
        landed = login(session, name)
        assert landed.status_code == 302 and urlparse(landed.location).path == "/", landed.location
        return session

    return _make


def nav_links(html: str) -> set[str]:
    nav = html[html.index('<nav id="nav"'):html.index("</nav>")]
    return {part.split('"', 1)[0] for part in nav.split('href="')[1:]}


def test_a_role_of_one_package_permission_lands_on_home_with_its_pages_only(app, make_role):
    session = make_role("watcher", ["camera.view"])
    home = session.get("/")
    assert home.status_code == 200, home.get_data(as_text=True)[:500]
    html = home.get_data(as_text=True)
    assert nav_links(html) == {"/camera/live"}  # not the example's page, no admin page
    assert 'href="/camera/live"' in html[html.index('<main'):]  # the home page's own list
    assert "/core/account" not in html and "/core/about" not in html  # core.view's pages
    assert session.get("/camera/live").status_code == 200

    # default deny for everything the role does not hold, core.view's own routes included
    for url in ("/core/about", "/core/account", "/core/users", "/hello/greeting", "/api/docs"):
        assert session.get(url).status_code == 403, url
    for url in ("/api/core/me", "/api/robots", "/api/alerts"):
        assert session.get(url, headers={"Accept": "application/json"}).status_code == 403, url

    assert session.get("/reauth").status_code == 200  # a dangerous package permission sends it here
    logout = session.post("/logout", data={"csrf_token": csrf_from(html)})
    assert logout.status_code == 302 and urlparse(logout.location).path == "/login"
    after = session.get("/")
    assert after.status_code == 302 and urlparse(after.location).path == "/login"


def test_the_shell_s_ping_answers_such_a_role_and_whoami_does_not(app, make_role):
    """The camera page measures the clock offset of frame ages with the shell's ping."""
    make_role("watcher", ["camera.view"])
    st = app.extensions[EXTENSION]
    secret, _ = tokens.create(st.db, users.get_user(st.db, "watcher")["id"], "watcher", "test")
    client = st.socketio.test_client(app, namespace="/", auth={"token": secret})
    assert client.is_connected("/")
    try:
        pong = client.emit("ping", 7, namespace="/", callback=True)
        assert pong["ok"] and pong["echo"] == 7, pong
        who = client.emit("whoami", namespace="/", callback=True)
        assert who["ok"] is False and who["error"]["code"] == "forbidden", who
    finally:
        client.disconnect(namespace="/")


def test_a_role_without_any_permission_sees_home_and_nothing_else(app, make_role):
    session = make_role("newcomer", [])
    home = session.get("/")
    assert home.status_code == 200
    html = home.get_data(as_text=True)
    assert nav_links(html) == set() and "Your role has no pages yet" in html
    assert session.get("/camera/live").status_code == 403
    assert session.get("/api/core/me", headers={"Accept": "application/json"}).status_code == 403


def test_home_is_refused_to_anonymous_and_to_an_embed_grant(app, accounts):
    anonymous = app.test_client().get("/")
    assert anonymous.status_code == 302 and urlparse(anonymous.location).path == "/login"
    client = app.test_client()
    link = client.post("/api/core/embed-links", json={"package": "hello", "page": "greeting"},
                       headers={"Authorization": f"Bearer {accounts['admin']}"})
    assert link.status_code == 201, link.json
    grant = link.json["grant"]
    assert client.get(f"/embed/hello/greeting?grant={grant}").status_code == 200
    refused = client.get(f"/?grant={grant}", headers={"Accept": "application/json"})
    assert refused.status_code == 403 and refused.json["error"]["code"] == "forbidden"

