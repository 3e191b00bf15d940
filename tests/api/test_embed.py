"""Embedding: CSP frame-ancestors, embeddable pages only, signed short-lived narrow grants."""

from urllib.parse import parse_qs, urlparse

from helpers import HELLO
from sqlalchemy import update

from dashboard.storage.database import now
from dashboard.storage.schema import embed_links

COURSE = "https://course.example.org"


def admin(accounts):
    return {"Authorization": f"Bearer {accounts['admin']}"}


def make_link(client, accounts, **body):
    resp = client.post("/api/core/embed-links", headers=admin(accounts),
                       json={"package": "hello", "page": "greeting", "role": "viewer", **body})
    assert resp.status_code == 201, resp.json
    return resp.json


def test_embed_headers_and_grant(app, st, accounts):
    client = app.test_client()
    assert client.put("/api/core/settings/core", headers=admin(accounts),
                      json={"embed_origins": [COURSE]}).status_code == 200
    link = make_link(client, accounts)
    grant = parse_qs(urlparse(link["url"]).query)["grant"][0]
    assert link["grant"] == grant and grant.startswith("rde_")
    anon = app.test_client()
    page = anon.get(f"/embed/hello/greeting?grant={grant}")
    assert page.status_code == 200 and "Hello from a package" in page.get_data(as_text=True)
    assert f"frame-ancestors 'self' {COURSE}" in page.headers["Content-Security-Policy"]
    assert "X-Frame-Options" not in page.headers
    assert f'data-grant="{grant}"' in page.get_data(as_text=True)  # the page's own requests use it
    # the grant works for the package's API as a bearer credential ...
    greet = anon.post("/api/hello/greeting", json={"name": "Ada"}, headers={"Authorization": f"Bearer {grant}"})
    assert greet.status_code == 200
    # ... but is narrow: not other pages, not other packages, not the shell
    assert anon.get(f"/hello/greeting?grant={grant}").status_code == 403
    assert anon.get(f"/api/core/me?grant={grant}").status_code == 403
    assert anon.get("/api/core/users", headers={"Authorization": f"Bearer {grant}"}).status_code == 403


def test_non_embeddable_pages_are_not_framable(app, accounts):
    client = app.test_client()
    resp = client.get("/embed/core/about", headers=admin(accounts))
    assert resp.status_code == 404
    assert "frame-ancestors 'self'" in resp.headers["Content-Security-Policy"]
    normal = client.get("/hello/greeting", headers=admin(accounts))
    assert "frame-ancestors 'self';" in normal.headers["Content-Security-Policy"] + ";"
    bad = client.post("/api/core/embed-links", headers=admin(accounts),
                      json={"package": "core", "page": "about", "role": "viewer"})
    assert bad.status_code == 422 and bad.json["error"]["code"] == "not_embeddable"
    as_admin = client.post("/api/core/embed-links", headers=admin(accounts),
                           json={"package": "hello", "page": "greeting", "role": "admin"})
    assert as_admin.status_code == 422


def test_expired_revoked_and_forged_grants_are_refused(app, st, accounts):
    client = app.test_client()
    link = make_link(client, accounts, ttl_minutes=5)
    grant = link["grant"]
    assert client.get(f"/embed/hello/greeting?grant={grant}").status_code == 200
    forged = grant[:-3] + ("aaa" if not grant.endswith("aaa") else "bbb")
    assert client.get(f"/embed/hello/greeting?grant={forged}").status_code == 302  # to login
    with st.db.transaction() as conn:
        conn.execute(update(embed_links).values(expires_at=now() - 1))
    expired = app.test_client().get(f"/embed/hello/greeting?grant={grant}", headers={"Accept": "application/json"})
    assert expired.status_code == 401
    fresh = make_link(client, accounts)
    assert client.delete(f"/api/core/embed-links/{fresh['link']['id']}", headers=admin(accounts)).status_code == 204
    revoked = app.test_client().get(f"/embed/hello/greeting?grant={fresh['grant']}", headers={"Accept": "application/json"})
    assert revoked.status_code == 401


def test_embed_origins_are_validated(app, accounts):
    client = app.test_client()
    for bad in (["*"], ["javascript:alert(1)"], ["https://x.org/path"]):
        resp = client.put("/api/core/settings/core", headers=admin(accounts), json={"embed_origins": bad})
        assert resp.status_code == 422, bad


def test_partitioned_cookie_over_https(make_app, accounts_for):
    app = make_app(packages=[HELLO], proxy_fix={"x_proto": 1})
    accounts = accounts_for(app)
    client = app.test_client()
    link = make_link(client, accounts)
    resp = client.get(f"/embed/hello/greeting?grant={link['grant']}", headers={"X-Forwarded-Proto": "https"})
    cookie = resp.headers["Set-Cookie"]
    assert "rd_embed=" in cookie and "Secure" in cookie and "SameSite=None" in cookie and "Partitioned" in cookie
    plain = client.get(f"/embed/hello/greeting?grant={link['grant']}")
    assert "rd_embed" not in plain.headers.get("Set-Cookie", "")


def test_an_embedded_page_s_grant_covers_the_packages_it_requires(app, accounts):
    """The Drive page shows the camera's view (teleop requires camera): its grant reads cameras,
    and still nothing of the packages it does not require, nor anything dangerous."""
    client = app.test_client()
    link = client.post("/api/core/embed-links", headers=admin(accounts),
                       json={"package": "teleop", "page": "drive", "role": "operator"}).json
    bearer = {"Authorization": f"Bearer {link['grant']}"}
    anon = app.test_client()
    assert anon.get("/api/camera/cameras", headers=bearer).status_code == 200
    assert anon.get("/api/diagnostics/checks", headers=bearer).status_code == 403
    hello = client.post("/api/core/embed-links", headers=admin(accounts),
                        json={"package": "hello", "page": "greeting", "role": "operator"}).json
    assert anon.get("/api/camera/cameras", headers={"Authorization": f"Bearer {hello['grant']}"}).status_code == 403


def test_an_embedded_page_opened_with_a_tab_credential_passes_it_to_its_own_requests(app, accounts):
    """A course's tab credential (an API token) in an embedded page's URL: the page's own API and
    Socket.IO requests carry it (no cookie in a third-party frame); a full page never echoes one."""
    anon = app.test_client()
    token = accounts["operator"]
    embedded = anon.get(f"/embed/teleop/drive?grant={token}")
    assert embedded.status_code == 200
    assert f'data-grant="{token}"' in embedded.get_data(as_text=True)
    full = anon.get(f"/teleop/drive?grant={token}")
    assert full.status_code == 200 and token not in full.get_data(as_text=True)
